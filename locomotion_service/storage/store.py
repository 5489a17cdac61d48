"""The service's store: metadata rows (storage.repository, SQLite or PostgreSQL) and clip/result
bytes (storage.blobs, files under the data directory or rows of the database).

Embedded (the default): SQLite in WAL mode and files under `data_dir/sessions/<sid>/`, one server
per data directory. With LOCOMOTION_DATABASE_URL=postgresql://..., every API process and job
worker opens the same store; files then need a volume every machine mounts, or
LOCOMOTION_STORAGE=database.
"""
from __future__ import annotations

import os
import shutil
import time
from pathlib import Path

from sqlalchemy import update

from .blobs import BlobMissing, BlobStore, FileStore, make_blob_store
from ..config import Settings
from .db import jobs, make_engine, upgrade
from .repository import FINISHED, IN_FLIGHT, LimitReached, Repository, SessionGone, hash_token, new_id, new_token

__all__ = ["Store", "BlobMissing", "LimitReached", "SessionGone", "IN_FLIGHT", "FINISHED", "new_id", "new_token",
           "hash_token"]


class Store(Repository):
    """Sessions, clips and jobs (the Repository's queries) and their bytes (`blobs`)."""

    def __init__(self, settings: Settings, pool_size: int = 5):
        super().__init__(make_engine(settings.metadata_url, settings.database_schema, pool_size=pool_size))
        self.settings = settings
        self.data_dir = Path(settings.data_dir)
        self.sessions_dir = settings.sessions_dir
        self.blobs: BlobStore = make_blob_store(settings.storage, self.data_dir, self.engine)

    def initialise(self) -> None:
        """Create or upgrade the schema (Alembic) and the data directory."""
        self.data_dir.mkdir(parents=True, exist_ok=True)
        if isinstance(self.blobs, FileStore):
            self.sessions_dir.mkdir(parents=True, exist_ok=True)
        upgrade(self.engine)

    def close(self) -> None:
        self.engine.dispose()

    # --- bytes ----------------------------------------------------------------------------
    @staticmethod
    def clip_key(session_id: str, clip_id: str) -> str:
        return f"sessions/{session_id}/clips/{clip_id}.bvh"

    @staticmethod
    def analysis_key(session_id: str, clip_id: str) -> str:
        """The clip's analysis made at upload (library.analysed_clip), which its jobs read."""
        return f"sessions/{session_id}/analyses/{clip_id}.pickle"

    @staticmethod
    def result_key(session_id: str, job_id: str) -> str:
        return f"sessions/{session_id}/results/{job_id}.bvh"

    def local_file(self, key: str) -> Path | None:
        """The file of a blob when the store keeps files (big downloads stream from it)."""
        return self.blobs.local_path(key)

    def file_for(self, key: str) -> Path:
        """A local file with the blob's bytes, for code that reads files (plots, layout conversion): the
        file itself with files storage; with database storage a copy under data_dir/blob-cache, written
        once (blobs under a key never change: ids are not reused). The path may not exist when the
        blob does not."""
        if isinstance(self.blobs, FileStore):
            return self.blobs.path(key)
        cached = FileStore(self.data_dir / "blob-cache")
        path = cached.path(key)
        if not path.is_file():
            try:
                cached.put(key, self.blobs.get(key))
            except BlobMissing:
                pass
        return path

    def session_dir(self, session_id: str) -> Path:
        """This machine's folder of a session (its files with files storage; derived plots and layouts)."""
        return self.sessions_dir / session_id

    def clip_path(self, session_id: str, clip_id: str) -> Path:
        return self.file_for(self.clip_key(session_id, clip_id))

    def result_path(self, session_id: str, job_id: str) -> Path:
        return self.file_for(self.result_key(session_id, job_id))

    def put_example(self, source: Path, key: str) -> None:
        """An example clip into a session: a hard link when the blobs are files beside the library."""
        if isinstance(self.blobs, FileStore):
            target = self.blobs.path(key)
            target.parent.mkdir(parents=True, exist_ok=True)
            try:
                os.link(source, target)
                return
            except OSError:
                pass
        self.blobs.put(key, Path(source).read_bytes())

    # --- rows and bytes together ----------------------------------------------------------
    def delete_session(self, session_id: str) -> list[str]:
        """Delete the session's rows and bytes; returns the ids of its jobs that were in flight."""
        in_flight = super().delete_session(session_id)
        self.blobs.delete_prefix(f"sessions/{session_id}/")
        if not isinstance(self.blobs, FileStore):
            FileStore(self.data_dir / "blob-cache").delete_prefix(f"sessions/{session_id}/")
            shutil.rmtree(self.session_dir(session_id), ignore_errors=True)   # derived plots and layouts
        return in_flight

    def delete_clip(self, session_id: str, clip_id: str) -> bool:
        deleted = super().delete_clip(session_id, clip_id)
        self.delete_clip_blobs(session_id, clip_id)
        return deleted

    def delete_clip_blobs(self, session_id: str, clip_id: str) -> None:
        """The clip's BVH bytes and its stored analysis."""
        self.blobs.delete(self.clip_key(session_id, clip_id))
        self.blobs.delete(self.analysis_key(session_id, clip_id))

    def discard_result(self, session_id: str, job_id: str) -> None:
        """Remove a job's result and whatever a killed write of it left (a temporary file beside it)."""
        key = self.result_key(session_id, job_id)
        self.blobs.delete(key)
        if isinstance(self.blobs, FileStore):
            path = self.blobs.path(key)
            for partial in path.parent.glob(f"{path.name}.tmp-*"):
                partial.unlink(missing_ok=True)

    def requeue(self, job_id: str, from_statuses: tuple[str, ...] = ("running",)) -> bool:
        """Back to queued (its worker died; it runs again)."""
        return self.run(update(jobs).where(jobs.c.id == job_id, jobs.c.status.in_(from_statuses)).values(
            status="queued", progress=0, message="")) > 0

    # --- bytes no row stands for ------------------------------------------------------------
    def orphan_blobs(self, min_age: float, kept: tuple[str, ...] = ("succeeded", *IN_FLIGHT)) -> list[str]:
        """Clip and result blobs no row stands for, written at least `min_age` seconds ago: a clip's bytes
        without its clip row (an upload that failed after its bytes were written), a result of a job that
        did not succeed or is gone (cancelled or killed after it wrote, its session deleted), and what a
        killed write left under a temporary name. Safe beside running API processes and workers: bytes are
        written a moment before their row (`min_age` is far longer), keys are listed before the rows are
        read, and a result is only an orphan once its job is finished without success (it cannot become
        succeeded any more) or gone (ids are not reused); `kept`: the job statuses whose results stay. Other
        files of a live session (derived plots) are not looked at."""
        keys = self.blobs.older_keys("sessions/", time.time() - min_age)
        clips, kept_results = self.clip_keys(), self.job_keys(kept)
        orphans = []
        for key in keys:
            parts = key.split("/")
            if len(parts) != 4 or parts[2] not in ("clips", "results", "analyses"):
                continue
            session_id, kind, name = parts[1], parts[2], parts[3]
            known = kept_results if kind == "results" else clips
            suffix = ".pickle" if kind == "analyses" else ".bvh"   # a clip's stored analysis goes with its row
            if not name.endswith(suffix) or (session_id, name[:-len(suffix)]) not in known:
                orphans.append(key)
        return orphans

    def local_session_dirs(self) -> list[Path]:
        """This machine's folders per session: its files (files storage), derived plots and layouts, and
        the local copies of database blobs."""
        roots = [self.sessions_dir, self.data_dir / "blob-cache" / "sessions"]
        return [folder for root in roots if root.is_dir() for folder in root.iterdir()]

    def orphan_session_dirs(self, min_age: float = 60.0) -> list[Path]:
        """Session folders of this machine without a session row (left by a crash between the two
        deletes, or, with database storage, by another machine deleting the session).

        Folders are listed before the rows are read: a session's row is written before its
        folder, so a session being created now is never taken for an orphan.
        """
        now = time.time()

        def old_enough(folder: Path) -> bool:
            try:
                return folder.is_dir() and now - folder.stat().st_mtime >= min_age
            except OSError:  # deleted meanwhile
                return False

        folders = [p for p in self.local_session_dirs() if old_enough(p)]
        known = self.session_ids()
        return [p for p in folders if p.name not in known]

    def orphan_files(self) -> list[Path]:
        """Files no row stands for (any age): clip files without a clip row, results of jobs that did not
        succeed (or are gone), and temporary files a killed write left. Only safe while no upload
        or job is in flight, as at start-up of the only server (a file is written before its row)."""
        if not isinstance(self.blobs, FileStore):
            return []
        return [self.blobs.path(key) for key in self.orphan_blobs(0.0, kept=("succeeded",))]
