"""Where clip and result bytes live: files under a folder (the default; a shared volume works for
several machines) or rows of the metadata database (LOCOMOTION_STORAGE=database).

A blob store has six operations on keys such as "sessions/<sid>/clips/<cid>.bvh". `put` is
atomic (a reader sees the old bytes or the new, never half) and replaces what was there, so a job
that runs twice leaves one whole result. An S3 store is one more class with the same six methods
(put_object, get_object, delete_object, list_objects_v2 + delete_objects, list_objects_v2's
LastModified for `older_keys`, and a local path of None).
"""
from __future__ import annotations

import os
import secrets
import shutil
import time
from pathlib import Path
from typing import Protocol

from sqlalchemy import delete, select
from sqlalchemy.engine import Engine

from .db import blobs, is_sqlite


class BlobMissing(LookupError):
    """No blob under this key."""


class BlobStore(Protocol):
    def put(self, key: str, data: bytes) -> None:
        """Store `data` under `key`, replacing any blob there, atomically."""

    def get(self, key: str) -> bytes:
        """The blob's bytes; BlobMissing when there is none."""

    def delete(self, key: str) -> None:
        """Remove the blob if it is there."""

    def delete_prefix(self, prefix: str) -> None:
        """Remove every blob whose key starts with `prefix` (a folder: ends with '/')."""

    def local_path(self, key: str) -> Path | None:
        """A file holding the blob, to stream big downloads from, or None when the store has no files."""

    def older_keys(self, prefix: str, before: float) -> list[str]:
        """Keys under `prefix` whose blob was written before the time `before` (what a sweep may look at;
        for files, also what a killed write left under a temporary name)."""


def _check_key(key: str) -> str:
    if not key or key.startswith("/") or ".." in key.split("/"):
        raise ValueError(f"not a blob key: {key!r}")
    return key


def _like_prefix(prefix: str) -> str:
    """A LIKE pattern (escape character backslash) for the keys starting with `prefix`."""
    return prefix.replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_") + "%"


class FileStore:
    """Blobs as files under `root` (written to a temporary name and renamed into place)."""

    def __init__(self, root: Path):
        self.root = Path(root)

    def path(self, key: str) -> Path:
        return self.root / _check_key(key)

    def put(self, key: str, data: bytes) -> None:
        path = self.path(key)
        path.parent.mkdir(parents=True, exist_ok=True)
        temporary = path.with_name(f"{path.name}.tmp-{secrets.token_hex(4)}")
        try:
            temporary.write_bytes(data)
            os.replace(temporary, path)
        except BaseException:
            temporary.unlink(missing_ok=True)
            raise

    def get(self, key: str) -> bytes:
        try:
            return self.path(key).read_bytes()
        except (FileNotFoundError, IsADirectoryError):
            raise BlobMissing(key) from None

    def delete(self, key: str) -> None:
        self.path(key).unlink(missing_ok=True)

    def delete_prefix(self, prefix: str) -> None:
        target = self.root / _check_key(prefix.rstrip("/"))
        if target.is_dir():
            shutil.rmtree(target, ignore_errors=True)
        else:
            target.unlink(missing_ok=True)

    def local_path(self, key: str) -> Path | None:
        path = self.path(key)
        return path if path.is_file() else None

    def older_keys(self, prefix: str, before: float) -> list[str]:
        folder = self.root / _check_key(prefix.rstrip("/"))
        keys = []
        for path in folder.rglob("*") if folder.is_dir() else []:
            try:
                if path.is_file() and path.stat().st_mtime < before:
                    keys.append(path.relative_to(self.root).as_posix())
            except OSError:  # deleted meanwhile
                pass
        return keys


class DatabaseStore:
    """Blobs as rows of the `blobs` table of the metadata database (bytea on PostgreSQL)."""

    def __init__(self, engine: Engine):
        self.engine = engine

    def _insert(self):
        if is_sqlite(self.engine):
            from sqlalchemy.dialects.sqlite import insert  # the dialect's INSERT (ON CONFLICT DO UPDATE)
        else:
            from sqlalchemy.dialects.postgresql import insert  # the dialect's INSERT (ON CONFLICT DO UPDATE)
        return insert(blobs)

    def put(self, key: str, data: bytes) -> None:
        statement = self._insert().values(key=_check_key(key), data=bytes(data), size=len(data),
                                          created_at=time.time())
        statement = statement.on_conflict_do_update(
            index_elements=[blobs.c.key],
            set_={"data": statement.excluded.data, "size": statement.excluded.size,
                  "created_at": statement.excluded.created_at})
        with self.engine.begin() as connection:
            connection.execute(statement)

    def get(self, key: str) -> bytes:
        with self.engine.connect() as connection:
            data = connection.execute(select(blobs.c.data).where(blobs.c.key == key)).scalar_one_or_none()
        if data is None:
            raise BlobMissing(key)
        return bytes(data)

    def delete(self, key: str) -> None:
        with self.engine.begin() as connection:
            connection.execute(delete(blobs).where(blobs.c.key == key))

    def delete_prefix(self, prefix: str) -> None:
        with self.engine.begin() as connection:
            connection.execute(delete(blobs).where(blobs.c.key.like(_like_prefix(prefix), escape="\\")))

    def local_path(self, key: str) -> Path | None:
        return None

    def older_keys(self, prefix: str, before: float) -> list[str]:
        with self.engine.connect() as connection:
            return list(connection.execute(select(blobs.c.key).where(
                blobs.c.key.like(_like_prefix(prefix), escape="\\"), blobs.c.created_at < before)).scalars())


def make_blob_store(storage: str, root: Path, engine: Engine) -> BlobStore:
    """The store LOCOMOTION_STORAGE names: "files" (under `root`) or "database"."""
    if storage == "files":
        return FileStore(root)
    if storage == "database":
        return DatabaseStore(engine)
    raise ValueError(f"LOCOMOTION_STORAGE must be 'files' or 'database', got {storage!r}")
