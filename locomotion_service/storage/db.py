"""The metadata schema (SQLAlchemy 2 Core) and the engine for SQLite or PostgreSQL.

One schema and one set of queries serve both databases: SQLite (WAL) in the data directory is the
embedded default; `LOCOMOTION_DATABASE_URL=postgresql://...` (psycopg 3) lets any number of API
processes and job workers share the metadata. The schema is created and upgraded by the Alembic
migrations in locomotion_service/storage/migrations (`upgrade(engine)`), never by `metadata.create_all`, so a
database made by an older release is upgraded in place.
"""
from __future__ import annotations

import re
from pathlib import Path

from sqlalchemy import (Column, Double, ForeignKey, Index, Integer, LargeBinary, MetaData, Table, Text, create_engine,
                        event, inspect, text)
from sqlalchemy.engine import Connection, Engine

from ..config import DISTRIBUTED_EXTRA, MissingExtra

MIGRATIONS = Path(__file__).resolve().parent / "migrations"
HEAD = "0003"          # the newest migration; `upgrade` brings a database here
PREVIOUS_RELEASE = "0001"  # the schema the first release's service/store.py created before migrations existed

metadata = MetaData()

sessions = Table(
    "sessions", metadata,
    Column("id", Text, primary_key=True),
    Column("token_hash", Text, nullable=False, unique=True),
    Column("created_at", Double, nullable=False),
    Column("expires_at", Double, nullable=False),
)

clips = Table(
    "clips", metadata,
    Column("id", Text, primary_key=True),
    Column("session_id", Text, ForeignKey("sessions.id", ondelete="CASCADE"), nullable=False),
    Column("name", Text, nullable=False),
    Column("origin", Text, nullable=False),
    Column("created_at", Double, nullable=False),
    Column("size", Integer, nullable=False),
    Column("source_job", Text),
    Column("roles", Text),
    Column("stances", Text),
    Column("info", Text, nullable=False),
    Column("analysis", Text, nullable=False),
    # Insertion order within one created_at (SQLite's rowid did this before; PostgreSQL has none).
    Column("seq", Integer, nullable=False, server_default="0"),
    Index("clips_by_session", "session_id", "created_at"),
)

jobs = Table(
    "jobs", metadata,
    Column("id", Text, primary_key=True),
    Column("session_id", Text, ForeignKey("sessions.id", ondelete="CASCADE"), nullable=False),
    Column("kind", Text, nullable=False),
    Column("params", Text, nullable=False),
    Column("status", Text, nullable=False),
    Column("progress", Double, nullable=False, server_default="0"),
    Column("message", Text, nullable=False, server_default=""),
    Column("error", Text),
    Column("created_at", Double, nullable=False),
    Column("started_at", Double),
    Column("finished_at", Double),
    Column("result_name", Text),
    Column("report", Text),
    # Which run of the job owns the row: a worker may only write while its attempt is the row's.
    Column("attempt", Integer, nullable=False, server_default="0"),
    Column("worker", Text),
    Column("heartbeat_at", Double),
    Column("seq", Integer, nullable=False, server_default="0"),
    # When its queue message was published (distributed mode); empty: not yet, or it must go again.
    Column("sent_at", Double),
    Index("jobs_by_session", "session_id", "status"),
)

# Idempotency-Key answers (locomotion_service/http/idempotency.py); a row without status is a claim in progress.
idempotency_keys = Table(
    "idempotency_keys", metadata,
    Column("session_id", Text, ForeignKey("sessions.id", ondelete="CASCADE"), primary_key=True),
    Column("scope", Text, primary_key=True),
    Column("key", Text, primary_key=True),
    Column("fingerprint", Text, nullable=False),
    Column("status", Integer),
    Column("headers", Text),
    Column("body", LargeBinary),
    Column("created_at", Double, nullable=False),
)

# Clip and result bytes when LOCOMOTION_STORAGE=database (storage/blobs.py); empty otherwise.
blobs = Table(
    "blobs", metadata,
    Column("key", Text, primary_key=True),
    Column("data", LargeBinary, nullable=False),
    Column("size", Integer, nullable=False),
    Column("created_at", Double, nullable=False),
)

_SCHEMA_NAME = re.compile(r"^[a-z_][a-z0-9_]{0,62}$")


def is_sqlite(engine: Engine | Connection) -> bool:
    return engine.dialect.name == "sqlite"


def database_url(url: str) -> str:
    """`postgresql://` means psycopg 3 here (SQLAlchemy's default driver for it is psycopg2)."""
    for prefix in ("postgresql://", "postgres://"):
        if url.startswith(prefix):
            return "postgresql+psycopg://" + url[len(prefix):]
    return url


def make_engine(url: str, schema: str = "", pool_size: int = 5) -> Engine:
    """An engine for `url` (sqlite:///path or postgresql://...); `schema` puts every table of a
    PostgreSQL database in that schema (one database can then hold several installations or test runs)."""
    url = database_url(url)
    if url.startswith("sqlite"):
        engine = create_engine(url, connect_args={"timeout": 30.0, "check_same_thread": False})
        _sqlite_events(engine)
        return engine
    if schema and not _SCHEMA_NAME.match(schema):
        raise ValueError(f"LOCOMOTION_DATABASE_SCHEMA must be a lower-case identifier, got {schema!r}")
    # No pre-ping: it would double the round trips of every read; a connection PostgreSQL closed (a
    # restart) fails one request and is replaced (pool_recycle bounds a connection's age).
    try:
        engine = create_engine(url, pool_size=pool_size, max_overflow=pool_size, pool_recycle=1800)
    except ModuleNotFoundError as error:  # the driver (psycopg) is the distributed extra's
        raise MissingExtra(f"LOCOMOTION_DATABASE_URL names a PostgreSQL database, but its driver is not installed "
                           f"({error.name} is missing): {DISTRIBUTED_EXTRA}") from None
    if schema:
        @event.listens_for(engine, "connect")
        def set_search_path(dbapi_connection, _record) -> None:
            import psycopg  # the driver, of the distributed extra: PostgreSQL only

            try:
                with dbapi_connection.cursor() as cursor:
                    cursor.execute(f'CREATE SCHEMA IF NOT EXISTS "{schema}"')
                dbapi_connection.commit()
            except psycopg.errors.UniqueViolation:  # another process created it at the same moment
                dbapi_connection.rollback()
            with dbapi_connection.cursor() as cursor:
                cursor.execute(f'SET search_path TO "{schema}"')
            dbapi_connection.commit()
    return engine


def _sqlite_events(engine: Engine) -> None:
    """WAL, foreign keys, and transactions that SQLAlchemy begins itself: a write transaction
    (execution option `write=True`) begins IMMEDIATE, so count-then-insert checks cannot race."""

    @event.listens_for(engine, "connect")
    def on_connect(dbapi_connection, _record) -> None:
        dbapi_connection.isolation_level = None  # pysqlite must not begin transactions on its own
        for pragma in ("journal_mode=WAL", "synchronous=NORMAL", "foreign_keys=ON", "busy_timeout=30000"):
            # NORMAL is durable against a killed process (kill -9), which is what the service promises.
            dbapi_connection.execute(f"PRAGMA {pragma}")

    @event.listens_for(engine, "begin")
    def on_begin(connection: Connection) -> None:
        immediate = connection.get_execution_options().get("write", False)
        connection.exec_driver_sql("BEGIN IMMEDIATE" if immediate else "BEGIN")


def revision(engine: Engine) -> str | None:
    """The schema revision of the database: None when empty, PREVIOUS_RELEASE for a database
    made before migrations (tables but no alembic_version), else the stamped revision."""
    with engine.connect() as connection:
        tables = set(inspect(connection).get_table_names())
        if "alembic_version" in tables:
            from alembic.migration import MigrationContext  # Alembic loads when a schema is read or migrated
            return MigrationContext.configure(connection).get_current_revision()
        return PREVIOUS_RELEASE if "sessions" in tables else None


def alembic_config(engine: Engine):
    from alembic.config import Config  # Alembic loads when a schema is read or migrated

    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS))
    config.attributes["engine"] = engine
    return config


MIGRATION_LOCK = 0x6C6F636F  # PostgreSQL advisory lock key: one process migrates at a time


def upgrade(engine: Engine) -> None:
    """Bring the database to HEAD: create it when empty, upgrade an older one in place. On PostgreSQL
    an advisory lock makes API processes and workers that start together migrate one after another."""
    from alembic import command  # Alembic loads when a schema is read or migrated

    config = alembic_config(engine)
    with engine.connect() as lock:
        if not is_sqlite(engine):
            lock.execute(text("SELECT pg_advisory_lock(:key)"), {"key": MIGRATION_LOCK})
        try:
            if revision(engine) == PREVIOUS_RELEASE:
                command.stamp(config, PREVIOUS_RELEASE)
            command.upgrade(config, "head")
        finally:
            if not is_sqlite(engine):
                lock.execute(text("SELECT pg_advisory_unlock(:key)"), {"key": MIGRATION_LOCK})
                lock.commit()
