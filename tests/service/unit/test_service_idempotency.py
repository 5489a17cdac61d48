"""Idempotency-Key bookkeeping (locomotion_service/http/idempotency.py) on a real store (SQLite, and
PostgreSQL when it is there): replay, reuse, in flight."""
from __future__ import annotations

import secrets

import pytest
from sqlalchemy import func, select, text, update
from starlette.responses import Response

from locomotion_service.config import Settings
from locomotion_service.storage.db import idempotency_keys
from locomotion_service.http.idempotency import ABANDONED_SECONDS, fingerprint, idempotent
from locomotion_service.http.problems import ApiError
from locomotion_service.storage.store import Store


@pytest.fixture(params=["sqlite", "postgresql"])
def store(request, tmp_path):
    schema = ""
    if request.param == "sqlite":
        settings = Settings.from_env(data_dir=tmp_path, database_url="")
    else:
        schema = f"locomotion_idempotency_{secrets.token_hex(3)}"
        settings = Settings.from_env(data_dir=tmp_path, database_url=request.getfixturevalue("services")[0],
                                     database_schema=schema)
    store = Store(settings)
    store.initialise()
    yield store
    if schema:
        with store.engine.begin() as connection:
            connection.execute(text(f'DROP SCHEMA "{schema}" CASCADE'))
    store.close()


def test_fingerprints_name_what_a_request_means():
    assert fingerprint({"a": 1, "b": [1, 2]}) == fingerprint({"b": [1, 2], "a": 1})
    assert fingerprint("upload", "walk", None, b"data") != fingerprint("upload", "walk", None, b"other")
    assert fingerprint(b"x") != fingerprint("x")


def test_a_key_replays_rejects_and_is_busy_while_in_flight(store):
    session, _ = store.create_session(3600)
    sid = session["id"]
    with idempotent(store, sid, "jobs", "k", "print-1") as slot:
        assert slot.replay is None
        with pytest.raises(ApiError) as busy:  # a retry while the first request is still running
            with idempotent(store, sid, "jobs", "k", "print-1"):
                pass
        assert busy.value.slug == "idempotency-key-in-use" and busy.value.status == 409
        slot.keep(Response(b'{"id":"j_1"}', status_code=202, headers={"Location": "/v1/x"},
                           media_type="application/json"))
    with idempotent(store, sid, "jobs", "k", "print-1") as again:
        assert again.replay.status_code == 202 and again.replay.body == b'{"id":"j_1"}'
        assert again.replay.headers["location"] == "/v1/x" and again.replay.headers["idempotent-replayed"] == "true"
    with pytest.raises(ApiError) as reused:
        with idempotent(store, sid, "jobs", "k", "print-2"):
            pass
    assert reused.value.slug == "idempotency-key-reused" and reused.value.status == 422
    with idempotent(store, sid, "clips", "k", "print-2") as other_scope:  # keys are per route
        assert other_scope.replay is None


def test_a_failed_request_frees_its_key_and_an_abandoned_claim_is_taken_over(store):
    session, _ = store.create_session(3600)
    sid = session["id"]
    with pytest.raises(ApiError):
        with idempotent(store, sid, "jobs", "k", "print-1"):
            raise ApiError("not-found", "no clip")
    with idempotent(store, sid, "jobs", "k", "print-2") as slot:  # free again, even for another request
        assert slot.replay is None
        store.run(update(idempotency_keys).values(created_at=idempotency_keys.c.created_at - (ABANDONED_SECONDS + 1)))
        with idempotent(store, sid, "jobs", "k", "print-3") as taken_over:  # the first claim looks abandoned
            assert taken_over.replay is None


def test_keys_go_with_their_session(store):
    session, _ = store.create_session(3600)
    with idempotent(store, session["id"], "jobs", "k", "p") as slot:
        slot.keep(Response(b"{}", status_code=202))
    store.delete_session(session["id"])
    assert store.scalar(select(func.count()).select_from(idempotency_keys)) == 0
