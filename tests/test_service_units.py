"""Service internals without a server: settings, storage, the job worker's bookkeeping."""
from __future__ import annotations

import json
import sqlite3
import time
from types import SimpleNamespace

import numpy as np
import pytest

from locomotion import pipeline as real_pipeline
from locomotion.bvh import read_bvh, write_bvh
from locomotion.skeleton import Motion, Skeleton
from service import worker
from service.analysis import jsonable
from service.app import clean_name, parse_roles
from service.config import Settings
from service.store import Store, hash_token


def tiny_motion(frames: int = 10) -> Motion:
    skeleton = Skeleton(("Hips", "Leg"), np.array([-1, 0]), np.array([[0, 0, 0], [0, -1, 0]]),
                        (("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation"),
                         ("Zrotation", "Xrotation", "Yrotation")), ((1, np.array([0, -1, 0])),))
    channels = np.zeros((frames, 9))
    channels[:, 2] = np.arange(frames)
    return Motion(skeleton, 1 / 30, channels, name="tiny")


@pytest.fixture
def store(tmp_path) -> Store:
    store = Store(tmp_path / "db.sqlite3", tmp_path / "sessions")
    store.initialise()
    return store


def add_job(store: Store, kind: str = "cycle") -> tuple[str, str]:
    session, _ = store.create_session(3600)
    clip_id = "c_0000000000000001"
    path = store.clip_path(session["id"], clip_id)
    text = write_bvh(tiny_motion())
    store.write_file(path, text.encode())
    with store.transaction() as db:
        store.insert_clip(db, clip_id=clip_id, session_id=session["id"], name="tiny", origin="upload",
                          size=len(text), info={}, analysis={}, roles={"pelvis": "Hips"})
        store.insert_job(db, job_id="j_0000000000000001", session_id=session["id"], kind=kind,
                         params={"request": {}, "run": {"input": clip_id, "options": {"repeat": 2}}})
    return session["id"], "j_0000000000000001"


def fake_pipeline(run_cycle) -> SimpleNamespace:
    return SimpleNamespace(run_cycle=run_cycle, PipelineError=real_pipeline.PipelineError)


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
    assert store.db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    session, token = store.create_session(3600)
    assert len(token) >= 43  # 256 random bits, url-safe base64
    rows = sqlite3.connect(store.db_path).execute("SELECT token_hash FROM sessions").fetchall()
    assert rows == [(hash_token(token),)] and token not in rows[0][0]
    assert store.session_for_token(token)["id"] == session["id"]
    assert store.session_for_token(token + "x") is None
    expired, expired_token = store.create_session(-1)
    assert store.session_for_token(expired_token) is None
    assert store.expired_sessions() == [expired["id"]]


def test_progress_is_monotonic_clamped_and_stops_a_cancelled_job(store):
    _, job_id = add_job(store)
    store.db.execute("UPDATE jobs SET status = 'running' WHERE id = ?", (job_id,))
    progress = worker.Progress(store, job_id, interval=0.0)
    progress(0.4, "halfway")
    assert tuple(store.get_job_any(job_id)[k] for k in ("progress", "message")) == (0.4, "halfway")
    progress(0.2)
    progress(float("nan"))
    assert progress.fraction == 0.4
    progress(7.0)
    assert store.get_job_any(job_id)["progress"] == 1.0
    store.finish_job(job_id, "cancelled")
    with pytest.raises(worker.JobCancelled):
        progress(1.0, "more")


def test_run_job_writes_result_report_and_progress(store, monkeypatch):
    session_id, job_id = add_job(store)
    seen = {}

    def run_cycle(motion, params, progress):
        seen.update(params=params, meta=motion.meta, name=motion.name)
        progress(0.5, "working")
        seen["progress"] = store.get_job_any(job_id)["progress"]
        return motion.with_channels(np.vstack([motion.channels] * params["repeat"])), {"frames": np.int64(20)}

    monkeypatch.setattr(worker, "pipeline", lambda: fake_pipeline(run_cycle))
    assert worker.run_job(str(store.db_path), str(store.sessions_dir), job_id, {}) == "succeeded"
    row = store.get_job_any(job_id)
    assert row["status"] == "succeeded" and row["progress"] == 1.0 and row["error"] is None
    assert json.loads(row["report"]) == {"frames": 20}
    assert seen["progress"] == 0.5 and seen["name"] == "tiny"
    assert seen["params"] == {"repeat": 2} and seen["meta"]["roles"] == {"pelvis": "Hips"}
    assert read_bvh(store.result_path(session_id, job_id)).frame_count == 20


def test_run_job_failures_give_reasons_without_internals(store, monkeypatch):
    session_id, job_id = add_job(store)

    def refuse(motion, params, progress):
        raise real_pipeline.PipelineError("no loop cycle: only one stance of the left foot")

    monkeypatch.setattr(worker, "pipeline", lambda: fake_pipeline(refuse))
    assert worker.run_job(str(store.db_path), str(store.sessions_dir), job_id, {}) == "failed"
    assert store.get_job_any(job_id)["error"] == "no loop cycle: only one stance of the left foot"

    store.db.execute("UPDATE jobs SET status = 'queued', error = NULL WHERE id = ?", (job_id,))

    def crash(motion, params, progress):
        raise KeyError("secret internal detail")

    monkeypatch.setattr(worker, "pipeline", lambda: fake_pipeline(crash))
    assert worker.run_job(str(store.db_path), str(store.sessions_dir), job_id, {}) == "failed"
    error = store.get_job_any(job_id)["error"]
    assert "KeyError" in error and "secret" not in error
    assert not store.result_path(session_id, job_id).exists()


def test_run_job_honours_a_cancel(store, monkeypatch):
    session_id, job_id = add_job(store)

    def cancelled_midway(motion, params, progress):
        store.finish_job(job_id, "cancelled")  # what DELETE .../jobs/{jid} does meanwhile
        time.sleep(0.01)
        progress(0.9, "still going")
        raise AssertionError("progress should have stopped the job")

    monkeypatch.setattr(worker, "pipeline", lambda: fake_pipeline(cancelled_midway))
    assert worker.run_job(str(store.db_path), str(store.sessions_dir), job_id, {}) == "cancelled"
    assert store.get_job_any(job_id)["status"] == "cancelled"
    # A job cancelled before a worker took it is not started at all.
    assert worker.run_job(str(store.db_path), str(store.sessions_dir), job_id, {}) == "skipped"

    def finishes(motion, params, progress):
        store.finish_job(job_id, "cancelled")
        return motion, {}

    store.db.execute("UPDATE jobs SET status = 'queued' WHERE id = ?", (job_id,))
    monkeypatch.setattr(worker, "pipeline", lambda: fake_pipeline(finishes))
    assert worker.run_job(str(store.db_path), str(store.sessions_dir), job_id, {}) == "cancelled"
    assert not store.result_path(session_id, job_id).exists()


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
    from service.store import new_token
    tokens = [new_token() for _ in range(3000)]
    assert not [token for token in tokens if token.startswith("-")]
    assert len(set(tokens)) == len(tokens) and all(len(token) == 43 for token in tokens)
