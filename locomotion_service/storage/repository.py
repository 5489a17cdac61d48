"""Sessions, clips and jobs as rows: every query of the service, in SQLAlchemy Core, for SQLite and PostgreSQL.

Limits are checked in the same write transaction as the insert they guard, with the session row
locked (FOR UPDATE on PostgreSQL, BEGIN IMMEDIATE on SQLite), so they hold across any number of API
processes. Rows come back as read-only mappings (row["id"], row.keys()).
"""
from __future__ import annotations

import hashlib
import json
import zlib
import secrets
import time
from contextlib import contextmanager
from typing import Any, Iterator, Mapping

from sqlalchemy import and_, delete, func, insert, or_, select, text, update
from sqlalchemy.engine import Connection, Engine

from .db import clips, jobs, sessions

Row = Mapping[str, Any]
IN_FLIGHT = ("queued", "running")
FINISHED = ("succeeded", "failed", "cancelled")
CLIP_SUMMARY = [clips.c.id, clips.c.session_id, clips.c.name, clips.c.origin, clips.c.created_at, clips.c.size,
                clips.c.source_job, clips.c.stances.is_not(None).label("overridden"), clips.c.info]


def new_token() -> str:
    """256 random bits, URL-safe; never starting with '-', which command lines would read as an option."""
    while (token := secrets.token_urlsafe(32)).startswith("-"):
        pass
    return token


def new_id(prefix: str) -> str:
    """A random object id such as "c_3f9a01b2c4d5e6f7" (ids are not secrets; tokens are)."""
    return f"{prefix}_{secrets.token_hex(8)}"


def hash_token(token: str) -> str:
    return hashlib.sha256(token.encode("utf-8")).hexdigest()


class LimitReached(Exception):
    """A per-session limit would be passed; `count` is what the session holds now."""

    def __init__(self, count: int, limit: int):
        super().__init__(f"{count} of at most {limit}")
        self.count, self.limit = count, limit


class SessionGone(LookupError):
    """The session was deleted (or expired) meanwhile."""


def _one(connection: Connection, statement) -> Row | None:
    row = connection.execute(statement).first()
    return None if row is None else row._mapping


def _all(connection: Connection, statement) -> list[Row]:
    return [row._mapping for row in connection.execute(statement)]


def _window(statement, limit: int, offset: int):
    if offset:
        statement = statement.offset(offset)
    return statement.limit(limit) if limit is not None and limit >= 0 else statement


class Repository:
    """The metadata of sessions, clips and jobs in the database behind `engine`."""

    def __init__(self, engine: Engine):
        self.engine = engine
        # Reads on PostgreSQL run in autocommit: one round trip each instead of BEGIN, SELECT, ROLLBACK
        # (a read is one statement; SQLite's reads are in-process and keep their snapshot transaction).
        self._reader = engine if engine.dialect.name == "sqlite" else engine.execution_options(
            isolation_level="AUTOCOMMIT")

    # --- plumbing -------------------------------------------------------------------------
    @contextmanager
    def transaction(self) -> Iterator[Connection]:
        """A write transaction (BEGIN IMMEDIATE on SQLite), committed at the end unless it raised."""
        with self.engine.connect().execution_options(write=True) as connection:
            with connection.begin():
                yield connection

    @contextmanager
    def reading(self) -> Iterator[Connection]:
        with self._reader.connect() as connection:
            yield connection

    def one(self, statement) -> Row | None:
        with self.reading() as connection:
            return _one(connection, statement)

    def all(self, statement) -> list[Row]:
        with self.reading() as connection:
            return _all(connection, statement)

    def scalar(self, statement) -> Any:
        with self.reading() as connection:
            return connection.execute(statement).scalar()

    def run(self, statement) -> int:
        """Execute one write; returns the number of rows it changed."""
        with self.transaction() as connection:
            return connection.execute(statement).rowcount

    @contextmanager
    def installation_lock(self, name: str) -> Iterator[bool]:
        """Whether this process holds the installation-wide lock `name` for the block, not waiting for it
        (a PostgreSQL advisory lock, per schema: installations sharing a database do not exclude each
        other); with SQLite always (one server per data directory)."""
        if self.engine.dialect.name == "sqlite":
            yield True
            return
        with self.engine.connect() as connection:
            schema = connection.execute(text("SELECT current_schema()")).scalar() or ""
            keys = {"a": zlib.crc32(name.encode()) - 2**31, "b": zlib.crc32(schema.encode()) - 2**31}
            held = bool(connection.execute(text("SELECT pg_try_advisory_lock(:a, :b)"), keys).scalar())
            connection.commit()
            try:
                yield held
            finally:
                if held:
                    connection.execute(text("SELECT pg_advisory_unlock(:a, :b)"), keys)
                    connection.commit()

    @staticmethod
    def lock_session(connection: Connection, session_id: str) -> None:
        """Hold the session row for this transaction; SessionGone when it is not there."""
        found = connection.execute(select(sessions.c.id).where(sessions.c.id == session_id).with_for_update()).first()
        if found is None:
            raise SessionGone(session_id)

    # --- sessions -------------------------------------------------------------------------
    def create_session(self, ttl_seconds: float) -> tuple[Row, str]:
        """A new session and its bearer token (256 random bits, only its hash is stored)."""
        token = new_token()
        session_id = new_id("s")
        now = time.time()
        self.run(insert(sessions).values(id=session_id, token_hash=hash_token(token), created_at=now,
                                         expires_at=now + ttl_seconds))
        return self.get_session(session_id), token

    def get_session(self, session_id: str) -> Row | None:
        return self.one(select(sessions).where(sessions.c.id == session_id))

    def session_for_token(self, token: str, now: float | None = None) -> Row | None:
        """The live (unexpired) session the token belongs to."""
        now = time.time() if now is None else now
        return self.one(select(sessions).where(sessions.c.token_hash == hash_token(token),
                                               sessions.c.expires_at > now))

    def session_counts(self, session_id: str) -> tuple[int, int]:
        with self.reading() as connection:
            clip_count = connection.execute(select(func.count()).select_from(clips)
                                            .where(clips.c.session_id == session_id)).scalar()
            job_count = connection.execute(select(func.count()).select_from(jobs)
                                           .where(jobs.c.session_id == session_id)).scalar()
        return int(clip_count), int(job_count)

    def delete_session(self, session_id: str) -> list[str]:
        """Delete the session's rows (clips and jobs go with it); returns its jobs that were in flight."""
        with self.transaction() as connection:
            in_flight = [r["id"] for r in _all(connection, select(jobs.c.id).where(
                jobs.c.session_id == session_id, jobs.c.status.in_(IN_FLIGHT)))]
            connection.execute(delete(jobs).where(jobs.c.session_id == session_id))
            connection.execute(delete(clips).where(clips.c.session_id == session_id))
            connection.execute(delete(sessions).where(sessions.c.id == session_id))
        return in_flight

    def expired_sessions(self, now: float | None = None) -> list[str]:
        now = time.time() if now is None else now
        return [r["id"] for r in self.all(select(sessions.c.id).where(sessions.c.expires_at <= now))]

    def session_ids(self) -> set[str]:
        return {r["id"] for r in self.all(select(sessions.c.id))}

    # --- clips ----------------------------------------------------------------------------
    def count_clips(self, session_id: str, connection: Connection | None = None) -> int:
        statement = select(func.count()).select_from(clips).where(clips.c.session_id == session_id)
        if connection is not None:
            return int(connection.execute(statement).scalar())
        return int(self.scalar(statement))

    @staticmethod
    def insert_clip(connection: Connection, *, clip_id: str, session_id: str, name: str, origin: str, size: int,
                    info: dict, analysis: dict, roles: dict | None = None, source_job: str | None = None,
                    created_at: float | None = None, seq: int = 0) -> None:
        connection.execute(insert(clips).values(
            id=clip_id, session_id=session_id, name=name, origin=origin,
            created_at=time.time() if created_at is None else created_at, size=size, source_job=source_job,
            roles=json.dumps(roles) if roles else None, stances=None, info=json.dumps(info),
            analysis=json.dumps(analysis), seq=seq))

    def add_clip(self, limit: int, **fields) -> None:
        """Insert a clip unless the session is gone (SessionGone) or holds `limit` clips (LimitReached)."""
        with self.transaction() as connection:
            self.lock_session(connection, fields["session_id"])
            count = self.count_clips(fields["session_id"], connection)
            if count >= limit:
                raise LimitReached(count, limit)
            self.insert_clip(connection, **fields)

    def get_clip(self, session_id: str, clip_id: str) -> Row | None:
        return self.one(select(clips).where(clips.c.id == clip_id, clips.c.session_id == session_id))

    def list_clips(self, session_id: str, limit: int = -1, offset: int = 0) -> list[Row]:
        """The session's clips, oldest first; `limit` rows from `offset` (-1: all)."""
        statement = (select(*CLIP_SUMMARY).where(clips.c.session_id == session_id)
                     .order_by(clips.c.created_at, clips.c.seq, clips.c.id))
        return self.all(_window(statement, limit, offset))

    def update_clip_analysis(self, session_id: str, clip_id: str, analysis: dict, stances: list | None) -> None:
        self.run(update(clips).where(clips.c.id == clip_id, clips.c.session_id == session_id).values(
            analysis=json.dumps(analysis), stances=json.dumps(stances) if stances is not None else None))

    def delete_clip(self, session_id: str, clip_id: str) -> bool:
        return self.run(delete(clips).where(clips.c.id == clip_id, clips.c.session_id == session_id)) > 0

    def clip_keys(self) -> set[tuple[str, str]]:
        return {(r["session_id"], r["id"]) for r in self.all(select(clips.c.session_id, clips.c.id))}

    # --- jobs -----------------------------------------------------------------------------
    @staticmethod
    def count_in_flight(connection: Connection, session_id: str) -> int:
        return int(connection.execute(select(func.count()).select_from(jobs).where(
            jobs.c.session_id == session_id, jobs.c.status.in_(IN_FLIGHT))).scalar())

    def add_job(self, limit: int, *, job_id: str, session_id: str, kind: str, params: dict,
                result_name: str | None = None) -> None:
        """Queue a job unless the session is gone (SessionGone) or has `limit` jobs in flight (LimitReached)."""
        with self.transaction() as connection:
            self.lock_session(connection, session_id)
            count = self.count_in_flight(connection, session_id)
            if count >= limit:
                raise LimitReached(count, limit)
            connection.execute(insert(jobs).values(
                id=job_id, session_id=session_id, kind=kind, params=json.dumps(params), status="queued",
                progress=0, message="", created_at=time.time(), result_name=result_name))

    def get_job(self, session_id: str, job_id: str) -> Row | None:
        return self.one(select(jobs).where(jobs.c.id == job_id, jobs.c.session_id == session_id))

    def get_job_any(self, job_id: str) -> Row | None:
        return self.one(select(jobs).where(jobs.c.id == job_id))

    def list_jobs(self, session_id: str, limit: int = -1, offset: int = 0) -> list[Row]:
        """The session's jobs, oldest first; `limit` rows from `offset` (-1: all)."""
        statement = (select(jobs).where(jobs.c.session_id == session_id)
                     .order_by(jobs.c.created_at, jobs.c.seq, jobs.c.id))
        return self.all(_window(statement, limit, offset))

    def jobs_with_status(self, statuses: tuple[str, ...]) -> list[Row]:
        return self.all(select(jobs).where(jobs.c.status.in_(statuses))
                        .order_by(jobs.c.created_at, jobs.c.seq, jobs.c.id))

    def mark_sent(self, job_id: str) -> None:
        """The job's queue message is out (the sweeper leaves it alone)."""
        self.run(update(jobs).where(jobs.c.id == job_id, jobs.c.sent_at.is_(None)).values(sent_at=time.time()))

    def send_unsent(self, older_than: float, send, limit: int = 100) -> list[str]:
        """Call `send(job_id)` for queued jobs whose message was never sent (their API process died between
        the row and the message, or the broker was away) and that are `older_than` seconds old; returns
        their ids. The rows stay locked until their sent_at is written (FOR UPDATE SKIP LOCKED): any number
        of processes may sweep at once, each row goes to one of them. A process that dies after `send`
        leaves the row unsent, so it is sent again: the claim by attempt makes a double delivery harmless."""
        unsent = and_(jobs.c.status == "queued", jobs.c.sent_at.is_(None), jobs.c.created_at < time.time() - older_than)
        with self.transaction() as connection:
            ids = [r["id"] for r in _all(connection, select(jobs.c.id).where(unsent).order_by(jobs.c.created_at)
                                         .limit(limit).with_for_update(skip_locked=True))]
            for job_id in ids:
                send(job_id)
            if ids:
                connection.execute(update(jobs).where(jobs.c.id.in_(ids)).values(sent_at=time.time()))
        return ids

    def count_running(self) -> int:
        return int(self.scalar(select(func.count()).select_from(jobs).where(jobs.c.status == "running")))

    def job_keys(self, statuses: tuple[str, ...]) -> set[tuple[str, str]]:
        """(session id, job id) of the jobs in these statuses."""
        return {(r["session_id"], r["id"]) for r in self.all(
            select(jobs.c.session_id, jobs.c.id).where(jobs.c.status.in_(statuses)))}

    def finish_job(self, job_id: str, status: str, error: str | None = None,
                   from_statuses: tuple[str, ...] = IN_FLIGHT, attempt: int | None = None) -> bool:
        """Move a job to a final status unless it already left `from_statuses` (first writer wins);
        with `attempt`, only while that attempt still owns the row."""
        condition = and_(jobs.c.id == job_id, jobs.c.status.in_(from_statuses))
        if attempt is not None:
            condition = and_(condition, jobs.c.attempt == attempt)
        return self.run(update(jobs).where(condition).values(status=status, error=error,
                                                             finished_at=time.time())) > 0

    # --- one attempt at a job (a worker's side) -------------------------------------------
    def claim_job(self, job_id: str, worker: str, lease_seconds: float) -> int | None:
        """Start an attempt: a queued job, or a running one whose worker stopped beating (it died).
        Returns the attempt number that now owns the row, or None (cancelled, finished, or alive elsewhere)."""
        now = time.time()
        with self.transaction() as connection:
            claimed = connection.execute(update(jobs).where(
                jobs.c.id == job_id,
                or_(jobs.c.status == "queued",
                    and_(jobs.c.status == "running", jobs.c.heartbeat_at < now - lease_seconds))
            ).values(status="running", started_at=now, progress=0, message="", attempt=jobs.c.attempt + 1,
                     worker=worker, heartbeat_at=now)).rowcount
            if not claimed:
                return None
            return int(connection.execute(select(jobs.c.attempt).where(jobs.c.id == job_id)).scalar())

    def _owned(self, job_id: str, attempt: int):
        return and_(jobs.c.id == job_id, jobs.c.attempt == attempt, jobs.c.status == "running")

    def heartbeat(self, job_id: str, attempt: int) -> bool:
        """Renew the attempt's lease; False once the attempt no longer owns a running job."""
        return self.run(update(jobs).where(self._owned(job_id, attempt)).values(heartbeat_at=time.time())) > 0

    def renew_leases(self, job_ids: list[str]) -> int:
        """Renew the lease of these running jobs (whatever attempt runs them): their worker is alive."""
        return self.run(update(jobs).where(jobs.c.id.in_(job_ids), jobs.c.status == "running")
                        .values(heartbeat_at=time.time()))

    def job_states(self, job_ids: list[str]) -> dict[str, tuple[str, str]]:
        """job id -> (status, session id) of those of these jobs that still have a row."""
        rows = self.all(select(jobs.c.id, jobs.c.status, jobs.c.session_id).where(jobs.c.id.in_(job_ids)))
        return {r["id"]: (r["status"], r["session_id"]) for r in rows}

    def record_progress(self, job_id: str, attempt: int, fraction: float, message: str) -> bool:
        return self.run(update(jobs).where(self._owned(job_id, attempt)).values(
            progress=fraction, message=message, heartbeat_at=time.time())) > 0

    def complete_job(self, job_id: str, attempt: int, report: Any, message: str = "") -> bool:
        """running -> succeeded for the owning attempt (its result is stored before this); `message` is
        what the job document shows of the report (its warnings)."""
        return self.run(update(jobs).where(self._owned(job_id, attempt)).values(
            status="succeeded", progress=1, message=message, report=json.dumps(report),
            finished_at=time.time())) > 0

    def requeue_stale(self, lease_seconds: float, max_attempts: int, reason: str) -> tuple[list[str], list[str]]:
        """Jobs whose worker stopped beating: back to queued (to be sent again) while they have attempts
        left, else failed with `reason`. Returns (requeued ids, failed ids)."""
        now = time.time()
        stale = and_(jobs.c.status == "running", jobs.c.heartbeat_at < now - lease_seconds)
        with self.transaction() as connection:
            rows = _all(connection, select(jobs.c.id, jobs.c.attempt).where(stale).with_for_update())
            again = [r["id"] for r in rows if r["attempt"] < max_attempts]
            failed = [r["id"] for r in rows if r["attempt"] >= max_attempts]
            if again:  # (sent_at emptied: a sweeper sends it should this process die before it does)
                connection.execute(update(jobs).where(stale, jobs.c.id.in_(again)).values(
                    status="queued", progress=0, message="", sent_at=None))
            if failed:
                connection.execute(update(jobs).where(stale, jobs.c.id.in_(failed)).values(
                    status="failed", error=reason, finished_at=now))
        return again, failed
