"""Metadata in SQLite (WAL mode) and BVH files under the data directory.

One connection per thread (FastAPI runs sync routes in a thread pool); job worker
processes open their own. Writes are short transactions, so WAL lets readers go on
while a worker records progress.
"""
from __future__ import annotations

import hashlib
import json
import os
import secrets
import shutil
import sqlite3
import threading
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

SCHEMA = """
CREATE TABLE IF NOT EXISTS sessions (
    id TEXT PRIMARY KEY,
    token_hash TEXT NOT NULL UNIQUE,
    created_at REAL NOT NULL,
    expires_at REAL NOT NULL
);
CREATE TABLE IF NOT EXISTS clips (
    id TEXT PRIMARY KEY,
    session_id TEXT NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
    name TEXT NOT NULL,
    origin TEXT NOT NULL,
    created_at REAL NOT NULL,
    size INTEGER NOT NULL,
    source_job TEXT,
    roles TEXT,
    stances TEXT,
    info TEXT NOT NULL,
    analysis TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS clips_by_session ON clips(session_id, created_at);
CREATE TABLE IF NOT EXISTS jobs (
    id TEXT PRIMARY KEY,
    session_id TEXT NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
    kind TEXT NOT NULL,
    params TEXT NOT NULL,
    status TEXT NOT NULL,
    progress REAL NOT NULL DEFAULT 0,
    message TEXT NOT NULL DEFAULT '',
    error TEXT,
    created_at REAL NOT NULL,
    started_at REAL,
    finished_at REAL,
    result_name TEXT,
    report TEXT
);
CREATE INDEX IF NOT EXISTS jobs_by_session ON jobs(session_id, status);
CREATE TABLE IF NOT EXISTS idempotency_keys (
    session_id TEXT NOT NULL REFERENCES sessions(id) ON DELETE CASCADE,
    scope TEXT NOT NULL,
    key TEXT NOT NULL,
    fingerprint TEXT NOT NULL,
    status INTEGER,
    headers TEXT,
    body BLOB,
    created_at REAL NOT NULL,
    PRIMARY KEY (session_id, scope, key)
);
"""

IN_FLIGHT = ("queued", "running")
FINISHED = ("succeeded", "failed", "cancelled")


def new_id(prefix: str) -> str:
    """A random object id such as "c_3f9a01b2c4d5e6f7" (ids are not secrets; tokens are)."""
    return f"{prefix}_{secrets.token_hex(8)}"


def hash_token(token: str) -> str:
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


def connect(db_path: Path) -> sqlite3.Connection:
    """A connection in WAL mode that waits for locks instead of failing at once."""
    connection = sqlite3.connect(db_path, timeout=30.0, isolation_level=None, check_same_thread=False)
    connection.row_factory = sqlite3.Row
    connection.execute("PRAGMA journal_mode=WAL")
    # NORMAL is durable against a killed process (kill -9), which is what the service promises.
    connection.execute("PRAGMA synchronous=NORMAL")
    connection.execute("PRAGMA foreign_keys=ON")
    connection.execute("PRAGMA busy_timeout=30000")
    return connection


class Store:
    """Sessions, clips and jobs: rows in SQLite, BVH in files under `data_dir/sessions/<sid>/`."""

    def __init__(self, db_path: Path, sessions_dir: Path):
        self.db_path = Path(db_path)
        self.sessions_dir = Path(sessions_dir)
        self._local = threading.local()

    # --- plumbing -------------------------------------------------------------------------
    def initialise(self) -> None:
        self.db_path.parent.mkdir(parents=True, exist_ok=True)
        self.sessions_dir.mkdir(parents=True, exist_ok=True)
        self.db.executescript(SCHEMA)

    @property
    def db(self) -> sqlite3.Connection:
        connection = getattr(self._local, "connection", None)
        if connection is None:
            connection = connect(self.db_path)
            self._local.connection = connection
        return connection

    @contextmanager
    def transaction(self) -> Iterator[sqlite3.Connection]:
        """BEGIN IMMEDIATE: count-then-insert checks (limits) cannot race each other."""
        db = self.db
        db.execute("BEGIN IMMEDIATE")
        try:
            yield db
        except BaseException:
            db.execute("ROLLBACK")
            raise
        db.execute("COMMIT")

    # --- files ----------------------------------------------------------------------------
    def session_dir(self, session_id: str) -> Path:
        return self.sessions_dir / session_id

    def clip_path(self, session_id: str, clip_id: str) -> Path:
        return self.session_dir(session_id) / "clips" / f"{clip_id}.bvh"

    def result_path(self, session_id: str, job_id: str) -> Path:
        return self.session_dir(session_id) / "results" / f"{job_id}.bvh"

    @staticmethod
    def write_file(path: Path, data: bytes) -> None:
        """Write via a temporary file and rename, so a killed server never leaves half a file."""
        path.parent.mkdir(parents=True, exist_ok=True)
        temporary = path.with_suffix(f".tmp-{secrets.token_hex(4)}")
        temporary.write_bytes(data)
        os.replace(temporary, path)

    @staticmethod
    def link_or_copy(source: Path, target: Path) -> None:
        target.parent.mkdir(parents=True, exist_ok=True)
        try:
            os.link(source, target)
        except OSError:
            shutil.copyfile(source, target)

    # --- sessions -------------------------------------------------------------------------
    def create_session(self, ttl_seconds: float) -> tuple[sqlite3.Row, str]:
        """A new session and its bearer token (256 random bits, only its hash is stored)."""
        token = secrets.token_urlsafe(32)
        session_id = new_id("s")
        now = time.time()
        self.db.execute("INSERT INTO sessions (id, token_hash, created_at, expires_at) VALUES (?, ?, ?, ?)",
                        (session_id, hash_token(token), now, now + ttl_seconds))
        self.session_dir(session_id).mkdir(parents=True, exist_ok=True)
        return self.get_session(session_id), token

    def get_session(self, session_id: str) -> sqlite3.Row | None:
        return self.db.execute("SELECT * FROM sessions WHERE id = ?", (session_id,)).fetchone()

    def session_for_token(self, token: str) -> sqlite3.Row | None:
        """The live (unexpired) session the token belongs to."""
        row = self.db.execute("SELECT * FROM sessions WHERE token_hash = ?", (hash_token(token),)).fetchone()
        if row is None or row["expires_at"] <= time.time():
            return None
        return row

    def session_counts(self, session_id: str) -> tuple[int, int]:
        clips = self.db.execute("SELECT COUNT(*) FROM clips WHERE session_id = ?", (session_id,)).fetchone()[0]
        jobs = self.db.execute("SELECT COUNT(*) FROM jobs WHERE session_id = ?", (session_id,)).fetchone()[0]
        return int(clips), int(jobs)

    def delete_session(self, session_id: str) -> list[str]:
        """Delete the session's rows and files; returns the ids of its jobs that were in flight."""
        with self.transaction() as db:
            in_flight = [r["id"] for r in db.execute(
                "SELECT id FROM jobs WHERE session_id = ? AND status IN ('queued', 'running')", (session_id,))]
            db.execute("DELETE FROM sessions WHERE id = ?", (session_id,))
        shutil.rmtree(self.session_dir(session_id), ignore_errors=True)
        return in_flight

    def expired_sessions(self, now: float | None = None) -> list[str]:
        now = time.time() if now is None else now
        return [r["id"] for r in self.db.execute("SELECT id FROM sessions WHERE expires_at <= ?", (now,))]

    def orphan_session_dirs(self, min_age: float = 60.0) -> list[Path]:
        """Session folders without a session row (left by a crash between the two deletes).

        Folders are listed before the rows are read: a session's row is written before its
        folder, so a session being created now is never taken for an orphan.
        """
        if not self.sessions_dir.is_dir():
            return []
        now = time.time()

        def old_enough(folder: Path) -> bool:
            try:
                return folder.is_dir() and now - folder.stat().st_mtime >= min_age
            except OSError:  # deleted meanwhile
                return False

        folders = [p for p in self.sessions_dir.iterdir() if old_enough(p)]
        known = {r["id"] for r in self.db.execute("SELECT id FROM sessions")}
        return [p for p in folders if p.name not in known]

    def orphan_files(self) -> list[Path]:
        """Files no row stands for: clip files without a clip row, results of jobs that did not
        succeed (or are gone), and temporary files a killed write left. Only safe while no upload
        or job is in flight, as at start-up (a file is written before its row)."""
        if not self.sessions_dir.is_dir():
            return []
        clips = {(r["session_id"], r["id"]) for r in self.db.execute("SELECT id, session_id FROM clips")}
        results = {(r["session_id"], r["id"]) for r in self.db.execute(
            "SELECT id, session_id FROM jobs WHERE status = 'succeeded'")}
        orphans = []
        for kind, known in (("clips", clips), ("results", results)):
            for path in self.sessions_dir.glob(f"*/{kind}/*"):
                session_id = path.parent.parent.name
                if not path.is_file():
                    continue
                if path.suffix != ".bvh" or (session_id, path.stem) not in known:
                    orphans.append(path)
        return orphans

    # --- clips ----------------------------------------------------------------------------
    def count_clips(self, session_id: str) -> int:
        return int(self.db.execute("SELECT COUNT(*) FROM clips WHERE session_id = ?", (session_id,)).fetchone()[0])

    def insert_clip(self, db: sqlite3.Connection, *, clip_id: str, session_id: str, name: str, origin: str,
                    size: int, info: dict, analysis: dict, roles: dict | None = None,
                    source_job: str | None = None, created_at: float | None = None) -> None:
        db.execute(
            "INSERT INTO clips (id, session_id, name, origin, created_at, size, source_job, roles, stances, info,"
            " analysis) VALUES (?, ?, ?, ?, ?, ?, ?, ?, NULL, ?, ?)",
            (clip_id, session_id, name, origin, time.time() if created_at is None else created_at, size,
             source_job, json.dumps(roles) if roles else None, json.dumps(info), json.dumps(analysis)))

    def get_clip(self, session_id: str, clip_id: str) -> sqlite3.Row | None:
        return self.db.execute("SELECT * FROM clips WHERE id = ? AND session_id = ?",
                               (clip_id, session_id)).fetchone()

    def list_clips(self, session_id: str, limit: int = -1, offset: int = 0) -> list[sqlite3.Row]:
        """The session's clips, oldest first; `limit` rows from `offset` (-1: all)."""
        return self.db.execute(
            "SELECT id, session_id, name, origin, created_at, size, source_job, stances IS NOT NULL AS overridden,"
            " info FROM clips WHERE session_id = ? ORDER BY created_at, rowid LIMIT ? OFFSET ?",
            (session_id, limit, offset)).fetchall()

    def update_clip_analysis(self, session_id: str, clip_id: str, analysis: dict, stances: list | None) -> None:
        self.db.execute("UPDATE clips SET analysis = ?, stances = ? WHERE id = ? AND session_id = ?",
                        (json.dumps(analysis), json.dumps(stances) if stances is not None else None,
                         clip_id, session_id))

    def delete_clip(self, session_id: str, clip_id: str) -> bool:
        deleted = self.db.execute("DELETE FROM clips WHERE id = ? AND session_id = ?",
                                  (clip_id, session_id)).rowcount
        self.clip_path(session_id, clip_id).unlink(missing_ok=True)
        return deleted > 0

    # --- jobs -----------------------------------------------------------------------------
    def count_in_flight(self, db: sqlite3.Connection, session_id: str) -> int:
        return int(db.execute("SELECT COUNT(*) FROM jobs WHERE session_id = ? AND status IN ('queued', 'running')",
                              (session_id,)).fetchone()[0])

    def insert_job(self, db: sqlite3.Connection, *, job_id: str, session_id: str, kind: str, params: dict) -> None:
        db.execute("INSERT INTO jobs (id, session_id, kind, params, status, progress, message, created_at)"
                   " VALUES (?, ?, ?, ?, 'queued', 0, '', ?)",
                   (job_id, session_id, kind, json.dumps(params), time.time()))

    def get_job(self, session_id: str, job_id: str) -> sqlite3.Row | None:
        return self.db.execute("SELECT * FROM jobs WHERE id = ? AND session_id = ?", (job_id, session_id)).fetchone()

    def get_job_any(self, job_id: str) -> sqlite3.Row | None:
        return self.db.execute("SELECT * FROM jobs WHERE id = ?", (job_id,)).fetchone()

    def list_jobs(self, session_id: str, limit: int = -1, offset: int = 0) -> list[sqlite3.Row]:
        """The session's jobs, oldest first; `limit` rows from `offset` (-1: all)."""
        return self.db.execute("SELECT * FROM jobs WHERE session_id = ? ORDER BY created_at, rowid LIMIT ? OFFSET ?",
                               (session_id, limit, offset)).fetchall()

    def jobs_with_status(self, statuses: tuple[str, ...]) -> list[sqlite3.Row]:
        marks = ", ".join("?" for _ in statuses)
        return self.db.execute(f"SELECT * FROM jobs WHERE status IN ({marks}) ORDER BY created_at, rowid",
                               statuses).fetchall()

    def finish_job(self, job_id: str, status: str, error: str | None = None,
                   from_statuses: tuple[str, ...] = IN_FLIGHT) -> bool:
        """Move a job to a final status unless it already left `from_statuses` (first writer wins)."""
        marks = ", ".join("?" for _ in from_statuses)
        changed = self.db.execute(
            f"UPDATE jobs SET status = ?, error = ?, finished_at = ? WHERE id = ? AND status IN ({marks})",
            (status, error, time.time(), job_id, *from_statuses)).rowcount
        return changed > 0
