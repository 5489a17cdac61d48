"""Service internals without a server: settings, storage, the job worker's bookkeeping."""
from __future__ import annotations

import json
import secrets
import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest

from locomotion import pipeline as real_pipeline
from locomotion.errors import LocomotionError
from locomotion.io.bvh import read_bvh, write_bvh
from locomotion.core.skeleton import Motion, Skeleton
from locomotion_service.jobs import execute
from locomotion_service.library import jsonable
from locomotion_service.routes.clips import clean_name, parse_roles
from locomotion_service.storage.blobs import BlobMissing, DatabaseStore, FileStore
from locomotion_service.config import Settings
from locomotion_service.storage.db import jobs, sessions
from locomotion_service.storage.store import LimitReached, Store, hash_token
from sqlalchemy import select, text, update


def tiny_motion(frames: int = 10) -> Motion:
    skeleton = Skeleton(("Hips", "Leg"), np.array([-1, 0]), np.array([[0, 0, 0], [0, -1, 0]]),
                        (("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation"),
                         ("Zrotation", "Xrotation", "Yrotation")), ((1, np.array([0, -1, 0])),))
    channels = np.zeros((frames, 9))
    channels[:, 2] = np.arange(frames)
    return Motion(skeleton, 1 / 30, channels, name="tiny")


@pytest.fixture(params=["sqlite+files", "postgresql+database"])
def store(request, tmp_path) -> Store:
    """The embedded store, and the distributed one (PostgreSQL, bytes in the database: skips without it)."""
    if request.param == "sqlite+files":
        settings = Settings.from_env(data_dir=tmp_path, database_url="", storage="files")
    else:
        database_url, _ = request.getfixturevalue("services")
        settings = Settings.from_env(data_dir=tmp_path, database_url=database_url, storage="database",
                                     database_schema=f"locomotion_units_{secrets.token_hex(3)}")
    store = Store(settings)
    store.initialise()
    yield store
    if settings.database_schema:
        with store.engine.begin() as connection:
            connection.execute(text(f'DROP SCHEMA "{settings.database_schema}" CASCADE'))
    store.close()


def add_job(store: Store, kind: str = "cycle") -> tuple[str, str]:
    session, _ = store.create_session(3600)
    clip_id = "c_0000000000000001"
    bvh = write_bvh(tiny_motion())
    store.blobs.put(store.clip_key(session["id"], clip_id), bvh.encode())
    store.add_clip(10, clip_id=clip_id, session_id=session["id"], name="tiny", origin="upload",
                   size=len(bvh), info={}, analysis={}, roles={"pelvis": "Hips"})
    store.add_job(8, job_id="j_0000000000000001", session_id=session["id"], kind=kind,
                  params={"request": {}, "run": {"input": clip_id, "options": {"repeat": 2}}})
    return session["id"], "j_0000000000000001"


def set_status(store: Store, job_id: str, status: str) -> None:
    store.run(update(jobs).where(jobs.c.id == job_id).values(status=status, error=None))


def has_result(store: Store, session_id: str, job_id: str) -> bool:
    try:
        store.blobs.get(store.result_key(session_id, job_id))
    except BlobMissing:
        return False
    return True


def fake_pipeline(run_cycle) -> SimpleNamespace:
    return SimpleNamespace(run_cycle=run_cycle)


def test_settings_from_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("LOCOMOTION_DATA_DIR", str(tmp_path / "env"))
    monkeypatch.setenv("LOCOMOTION_MAX_JOBS_IN_FLIGHT", "3")
    monkeypatch.setenv("LOCOMOTION_EXAMPLES", "false")
    settings = Settings.from_env()
    assert settings.data_dir == (tmp_path / "env").resolve()
    assert settings.max_jobs_in_flight == 3 and settings.examples is False
    assert settings.max_upload_bytes == 32 * 1024 * 1024 and settings.max_clips_per_session == 1000
    assert Settings.from_env(data_dir=tmp_path / "arg").data_dir == (tmp_path / "arg").resolve()
    monkeypatch.delenv("LOCOMOTION_DATA_DIR")
    assert Settings.from_env().data_dir.name == "var"
    monkeypatch.setenv("LOCOMOTION_MAX_CLIPS_PER_SESSION", "many")
    with pytest.raises(ValueError, match="LOCOMOTION_MAX_CLIPS_PER_SESSION"):
        Settings.from_env()


def test_store_uses_wal_and_keeps_only_token_hashes(store, tmp_path):
    if store.engine.dialect.name == "sqlite":
        with store.engine.connect() as connection:
            assert connection.exec_driver_sql("PRAGMA journal_mode").scalar() == "wal"
    session, token = store.create_session(3600)
    assert len(token) >= 43  # 256 random bits, url-safe base64
    rows = [tuple(r.values()) for r in store.all(select(sessions.c.token_hash))]
    assert rows == [(hash_token(token),)] and token not in rows[0][0]
    assert store.session_for_token(token)["id"] == session["id"]
    assert store.session_for_token(token + "x") is None
    expired, expired_token = store.create_session(-1)
    assert store.session_for_token(expired_token) is None
    assert store.expired_sessions() == [expired["id"]]


def test_progress_is_monotonic_clamped_and_stops_a_cancelled_job(store):
    _, job_id = add_job(store)
    attempt = store.claim_job(job_id, "test", 30.0)
    progress = execute.Progress(store, job_id, attempt, interval=0.0)
    progress(0.4, "halfway")
    assert tuple(store.get_job_any(job_id)[k] for k in ("progress", "message")) == (0.4, "halfway")
    progress(0.2)
    progress(float("nan"))
    assert progress.fraction == 0.4
    progress(7.0)
    assert store.get_job_any(job_id)["progress"] == 1.0
    store.finish_job(job_id, "cancelled")
    with pytest.raises(execute.JobCancelled):
        progress(1.0, "more")


def test_run_job_writes_result_report_and_progress(store, monkeypatch):
    session_id, job_id = add_job(store)
    seen = {}

    def run_cycle(motion, params, progress):
        seen.update(params=params, meta=motion.meta, name=motion.name)
        progress(0.5, "working")
        seen["progress"] = store.get_job_any(job_id)["progress"]
        return motion.with_channels(np.vstack([motion.channels] * params["repeat"])), {"frames": np.int64(20)}

    monkeypatch.setattr(execute, "pipeline", lambda: fake_pipeline(run_cycle))
    assert execute.run_job(store, job_id, {}) == "succeeded"
    row = store.get_job_any(job_id)
    assert row["status"] == "succeeded" and row["progress"] == 1.0 and row["error"] is None
    assert json.loads(row["report"]) == {"frames": 20}
    assert seen["progress"] == 0.5 and seen["name"] == "tiny"
    assert seen["params"] == {"repeat": 2} and seen["meta"]["roles"] == {"pelvis": "Hips"}
    assert read_bvh(store.blobs.get(store.result_key(session_id, job_id))).frame_count == 20
    assert row["attempt"] == 1 and row["worker"]


def test_run_job_failures_give_reasons_without_internals(store, monkeypatch):
    session_id, job_id = add_job(store)

    def refuse(motion, params, progress):
        raise LocomotionError("no loop cycle: only one stance of the left foot")

    monkeypatch.setattr(execute, "pipeline", lambda: fake_pipeline(refuse))
    assert execute.run_job(store, job_id, {}) == "failed"
    assert store.get_job_any(job_id)["error"] == "no loop cycle: only one stance of the left foot"

    set_status(store, job_id, "queued")

    def crash(motion, params, progress):
        raise KeyError("secret internal detail")

    monkeypatch.setattr(execute, "pipeline", lambda: fake_pipeline(crash))
    assert execute.run_job(store, job_id, {}) == "failed"
    error = store.get_job_any(job_id)["error"]
    assert "KeyError" in error and "secret" not in error
    assert not has_result(store, session_id, job_id)


def test_run_job_honours_a_cancel(store, monkeypatch):
    session_id, job_id = add_job(store)

    def cancelled_midway(motion, params, progress):
        store.finish_job(job_id, "cancelled")  # what DELETE .../jobs/{jid} does meanwhile
        time.sleep(0.01)
        progress(0.9, "still going")
        raise AssertionError("progress should have stopped the job")

    monkeypatch.setattr(execute, "pipeline", lambda: fake_pipeline(cancelled_midway))
    assert execute.run_job(store, job_id, {}) == "cancelled"
    assert store.get_job_any(job_id)["status"] == "cancelled"
    # A job cancelled before a worker took it is not started at all.
    assert execute.run_job(store, job_id, {}) == "skipped"

    def finishes(motion, params, progress):
        store.finish_job(job_id, "cancelled")
        return motion, {}

    set_status(store, job_id, "queued")
    monkeypatch.setattr(execute, "pipeline", lambda: fake_pipeline(finishes))
    assert execute.run_job(store, job_id, {}) == "cancelled"
    assert not has_result(store, session_id, job_id)


def test_a_job_runs_in_one_attempt_at_a_time_and_a_dead_one_is_taken_over(store):
    _, job_id = add_job(store)
    first = store.claim_job(job_id, "worker-a", lease_seconds=30.0)
    assert first == 1 and store.claim_job(job_id, "worker-b", lease_seconds=30.0) is None  # alive elsewhere
    assert store.heartbeat(job_id, first)
    store.run(update(jobs).where(jobs.c.id == job_id).values(heartbeat_at=time.time() - 60))  # worker-a died
    second = store.claim_job(job_id, "worker-b", lease_seconds=30.0)
    assert second == 2 and store.get_job_any(job_id)["worker"] == "worker-b"
    # The first attempt, should it still be computing somewhere, can no longer write anything.
    assert not store.record_progress(job_id, first, 0.5, "late")
    assert not store.complete_job(job_id, first, {})
    assert store.complete_job(job_id, second, {"ok": True})
    assert store.get_job_any(job_id)["status"] == "succeeded"


def test_stale_jobs_are_queued_again_once_then_failed(store):
    _, job_id = add_job(store)
    for attempt in (1, 2):
        assert store.claim_job(job_id, "w", lease_seconds=30.0) == attempt
        store.run(update(jobs).where(jobs.c.id == job_id).values(heartbeat_at=time.time() - 60))
        again, failed = store.requeue_stale(30.0, max_attempts=2, reason="lost twice")
        assert (again, failed) == (([job_id], []) if attempt == 1 else ([], [job_id]))
    row = store.get_job_any(job_id)
    assert row["status"] == "failed" and row["error"] == "lost twice"


def test_the_in_flight_limit_holds_under_concurrent_inserts(store):
    session, _ = store.create_session(3600)
    outcomes: list[str] = []

    def insert(n: int) -> None:
        try:
            store.add_job(8, job_id=f"j_{n:016d}", session_id=session["id"], kind="cycle", params={"run": {}})
            outcomes.append("queued")
        except LimitReached:
            outcomes.append("refused")

    threads = [threading.Thread(target=insert, args=(n,)) for n in range(16)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert sorted(outcomes) == ["queued"] * 8 + ["refused"] * 8
    assert len(store.list_jobs(session["id"])) == 8


@pytest.mark.parametrize("kind", ["files", "database"])
def test_blob_stores_replace_whole_blobs_and_delete_by_prefix(kind, tmp_path):
    if kind == "files":
        blobs = FileStore(tmp_path)
    else:
        engine_store = Store(Settings.from_env(data_dir=tmp_path, database_url=""))
        engine_store.initialise()
        blobs = DatabaseStore(engine_store.engine)
    blobs.put("sessions/s_1/clips/c_1.bvh", b"first")
    blobs.put("sessions/s_1/clips/c_1.bvh", b"second, longer")
    blobs.put("sessions/s_1_other/clips/c_2.bvh", b"other session")
    assert blobs.get("sessions/s_1/clips/c_1.bvh") == b"second, longer"
    assert (blobs.local_path("sessions/s_1/clips/c_1.bvh") is not None) == (kind == "files")
    blobs.delete_prefix("sessions/s_1/")
    with pytest.raises(BlobMissing):
        blobs.get("sessions/s_1/clips/c_1.bvh")
    assert blobs.get("sessions/s_1_other/clips/c_2.bvh") == b"other session"  # a prefix is a folder
    with pytest.raises(ValueError):
        blobs.put("../outside", b"x")
    if kind == "files":
        assert not list(tmp_path.rglob("*.tmp-*"))


def test_clip_names_and_roles():
    assert clean_name("C:\\clips\\Walk Tired.BVH") == "Walk Tired"
    assert clean_name("../../etc/passwd") == "passwd"
    assert clean_name("a\x00b\nc.bvh") == "abc"
    assert clean_name("", fallback="upload") == "upload"
    assert len(clean_name("x" * 500)) == 200
    assert parse_roles('{"left_ankle": "LeftFoot"}') == {"left_ankle": "LeftFoot"}
    assert parse_roles(None) is None
    for bad in ("[1, 2]", '{"left_ankle": 3}', "{"):
        with pytest.raises(Exception) as info:
            parse_roles(bad)
        assert "roles" in str(info.value.errors())


def test_jsonable_turns_numpy_into_plain_json():
    value = jsonable({"a": np.float32(1.5), "b": np.arange(3), "c": (np.int64(2), float("nan")), 4: np.bool_(True)})
    assert value == {"a": 1.5, "b": [0, 1, 2], "c": [2, None], "4": True}
    json.dumps(value, allow_nan=False)


def test_session_tokens_never_start_with_a_dash():
    """A token starting with '-' would be read as an option by `remote transfer --token T` (1 in 64 did)."""
    from locomotion_service.storage.repository import new_token
    tokens = [new_token() for _ in range(3000)]
    assert not [token for token in tokens if token.startswith("-")]
    assert len(set(tokens)) == len(tokens) and all(len(token) == 43 for token in tokens)


def test_files_for_code_that_reads_paths_in_both_storages(store):
    session, _ = store.create_session(3600)
    key = store.clip_key(session["id"], "c_1")
    store.blobs.put(key, b"HIERARCHY bytes")
    path = store.clip_path(session["id"], "c_1")
    assert path.read_bytes() == b"HIERARCHY bytes" and path == store.file_for(key)
    assert not store.result_path(session["id"], "j_missing").exists()
    store.delete_session(session["id"])
    assert not path.exists()


def test_orphan_blobs_are_the_old_bytes_no_row_stands_for(store):
    """The distributed sweep's rules, for files and database blobs: only old bytes, never a live clip's,
    never a result of a job that is in flight or succeeded, never a session's other files."""
    session_id, job_id = add_job(store)             # a live clip, and a queued job
    for other, status in (("j_done", "succeeded"), ("j_failed", "failed"), ("j_cancelled", "cancelled")):
        store.add_job(8, job_id=other, session_id=session_id, kind="cycle", params={})
        store.finish_job(other, status)
    live = {store.clip_key(session_id, "c_0000000000000001"), store.result_key(session_id, job_id),
            store.result_key(session_id, "j_done")}
    dead = {store.clip_key(session_id, "c_upload_failed"), store.result_key(session_id, "j_failed"),
            store.result_key(session_id, "j_cancelled"), store.result_key(session_id, "j_no_row"),
            store.result_key("s_deleted", "j_of_it"), store.clip_key("s_deleted", "c_of_it")}
    for key in (live | dead) - {store.clip_key(session_id, "c_0000000000000001")}:
        store.blobs.put(key, b"HIERARCHY")
    if isinstance(store.blobs, FileStore):
        half = store.blobs.path(store.result_key(session_id, "j_failed")).with_name("j_killed.bvh.tmp-0a1b2c3d")
        half.write_bytes(b"HIER")
        dead.add(half.relative_to(store.data_dir).as_posix())
        derived = store.session_dir(session_id) / "derived" / "c_0000000000000001" / "gait.png"
        derived.parent.mkdir(parents=True)
        derived.write_bytes(b"png")
    assert store.orphan_blobs(min_age=3600) == []   # all written just now: an upload or a job may be on its way
    assert set(store.orphan_blobs(min_age=0)) == dead
    set_status(store, job_id, "running")            # a running job's result is its own (it is about to say so)
    assert store.result_key(session_id, job_id) not in store.orphan_blobs(min_age=0)
    set_status(store, job_id, "cancelled")
    assert store.result_key(session_id, job_id) in store.orphan_blobs(min_age=0)


def test_the_sweep_lock_is_held_by_one_process_of_an_installation(store):
    other = Store(store.settings, pool_size=1)
    try:
        with store.installation_lock("sweep") as first:
            with other.installation_lock("sweep") as second:
                assert first
                assert second == (store.engine.dialect.name == "sqlite")  # SQLite: one server anyway
            with other.installation_lock("another") as unrelated:
                assert unrelated
        with other.installation_lock("sweep") as after:
            assert after
    finally:
        other.close()


def test_the_upload_analysis_serves_the_clips_jobs_while_it_fits():
    """The Analysis packed at upload is what a job reads: for the clip's roles and key times, by this
    library's code; anything else (other overrides, unreadable bytes) makes the job analyse the BVH."""
    from locomotion import Analysis, transfer
    from locomotion.samples.synth import synth_walk
    from locomotion_service.library import BvhLimits, analysed_clip, load_clip, stored_analysis
    text = write_bvh(synth_walk("basic", cycles=4, fps=30, noise=0.0).motion).encode()
    info, document, packed = analysed_clip(text, "basic", None, None, BvhLimits())
    assert info["name"] == "basic" and document["cycle"] is not None
    stored = stored_analysis(packed, None, None)
    assert isinstance(stored, Analysis) and len(stored.cycles) >= 1
    assert stored_analysis(packed, {"pelvis": "Hips"}, None) is None
    assert stored_analysis(packed, None, [{"foot": "left", "ss": 0, "ff": 1, "ms": 2, "ho": 3, "es": 4}]) is None
    assert stored_analysis(packed[:100], None, None) is None
    loaded = load_clip(text, BvhLimits(), "basic", None, None)
    assert write_bvh(transfer(stored, [(stored, 1.0)])[0]) == write_bvh(transfer(loaded, [(loaded, 1.0)])[0])
