"""Migrations: a database made by the previous release (its CREATE TABLE statements, no Alembic)
upgrades in place, keeping its rows, on SQLite and on PostgreSQL."""
from __future__ import annotations

import json
import secrets
import sqlite3

import pytest
from sqlalchemy import inspect, text

from locomotion_service.storage.db import HEAD, PREVIOUS_RELEASE, make_engine, revision, upgrade
from locomotion_service.storage.repository import Repository

# service/store.py's SCHEMA in the first release, the release before migrations (verbatim).
PREVIOUS_SCHEMA = """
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
"""

OLD_ROWS = [
    "INSERT INTO sessions VALUES ('s_old', 'hash-of-token', 100.0, 1e12)",
    # Two clips made in the same instant (the example library): their order was the rowid's.
    "INSERT INTO clips VALUES ('c_zz', 's_old', 'walk', 'example', 200.0, 10, NULL, NULL, NULL, '{\"frames\": 5}', '{}')",
    "INSERT INTO clips VALUES ('c_aa', 's_old', 'run', 'example', 200.0, 12, NULL, NULL, NULL, '{\"frames\": 6}', '{}')",
    "INSERT INTO jobs (id, session_id, kind, params, status, progress, message, created_at, result_name, report, "
    "finished_at) VALUES ('j_done', 's_old', 'cycle', '{\"run\": {}}', 'succeeded', 1, '', 300.0, 'walk_cycle', "
    "'{\"repeat\": 2}', 310.0)",
    "INSERT INTO jobs (id, session_id, kind, params, status, progress, message, created_at) VALUES "
    "('j_waiting', 's_old', 'cycle', '{\"run\": {}}', 'queued', 0, '', 320.0)",
]


def check_upgraded(engine, rowid_order: bool = True) -> None:
    assert revision(engine) == PREVIOUS_RELEASE
    upgrade(engine)
    assert revision(engine) == HEAD
    columns = {c["name"] for c in inspect(engine).get_columns("jobs")}
    assert {"attempt", "worker", "heartbeat_at", "seq"} <= columns
    assert {"blobs", "idempotency_keys"} <= set(inspect(engine).get_table_names())
    repository = Repository(engine)
    assert repository.get_session("s_old")["expires_at"] == 1e12
    order = [r["id"] for r in repository.list_clips("s_old")]
    assert order == (["c_zz", "c_aa"] if rowid_order else ["c_aa", "c_zz"])  # SQLite keeps its rowid order
    done = repository.get_job("s_old", "j_done")
    assert done["status"] == "succeeded" and json.loads(done["report"]) == {"repeat": 2} and done["attempt"] == 0
    assert repository.claim_job("j_waiting", "w", 10.0) == 1  # an old queued job runs after the upgrade
    upgrade(engine)  # a second start changes nothing
    assert revision(engine) == HEAD and len(repository.list_jobs("s_old")) == 2


def test_a_previous_release_sqlite_database_upgrades_in_place(tmp_path):
    path = tmp_path / "locomotion.sqlite3"
    with sqlite3.connect(path) as old:
        old.executescript(PREVIOUS_SCHEMA)
        for statement in OLD_ROWS:
            old.execute(statement)
    engine = make_engine(f"sqlite:///{path}")
    try:
        check_upgraded(engine)
    finally:
        engine.dispose()


def test_a_new_database_is_created_at_head(tmp_path):
    engine = make_engine(f"sqlite:///{tmp_path / 'new.sqlite3'}")
    try:
        assert revision(engine) is None
        upgrade(engine)
        assert revision(engine) == HEAD
    finally:
        engine.dispose()


def test_the_previous_schema_on_postgresql_upgrades_in_place(services):
    schema = f"locomotion_migration_{secrets.token_hex(3)}"
    engine = make_engine(services[0], schema)
    try:
        with engine.begin() as connection:
            for statement in PREVIOUS_SCHEMA.replace(" REAL", " DOUBLE PRECISION").split(";"):
                if statement.strip():
                    connection.execute(text(statement))
            for statement in OLD_ROWS:
                connection.execute(text(statement))
        check_upgraded(engine, rowid_order=False)
    finally:
        with engine.begin() as connection:
            connection.execute(text(f'DROP SCHEMA "{schema}" CASCADE'))
        engine.dispose()
