"""Job budgets, the session rate limit, the address-space limit and start-up recovery, without a server.

The budgets are worked out from the stored analysis of a real clip (F = walk_normal_001: a 32-frame
loop cycle at 30 fps, leg length 80 units, one cycle travelling 136 units)."""
from __future__ import annotations

import json

import numpy as np
import pytest

from locomotion import pipeline
from locomotion.io.bvh import read_bvh
from locomotion_service.jobs.budget import JobBudget, OverBudget, check_job
from locomotion_service.config import Settings
from locomotion_service.models import CycleJob, SynthesizeJob, TransferJob
from locomotion_service.http.ratelimit import RateLimit
from locomotion_service.storage.store import Store
from locomotion_service.jobs import process


@pytest.fixture(scope="module")
def rows(bandai_walks) -> dict[str, dict]:
    """Clip rows as the store keeps them (info and analysis as JSON text), for two real walks."""
    out = {}
    for clip_id, path in (("c_f", bandai_walks[0].parent / "walk_normal_001.bvh"),
                          ("c_t", bandai_walks[0].parent / "walk_tired_001.bvh")):
        info, analysis = pipeline.describe_clip(read_bvh(path))
        out[clip_id] = {"id": clip_id, "info": json.dumps(info), "analysis": json.dumps(analysis, default=float)}
    return out


def rejected(job, rows, budget=JobBudget(), sources=None) -> OverBudget:
    with pytest.raises(OverBudget) as caught:
        check_job(job, sources or [], rows, budget)
    return caught.value


def test_cycle_output_frames_are_the_cycle_times_the_repeats(rows):
    frames = json.loads(rows["c_f"]["analysis"])["cycle"]["frames"]
    check_job(CycleJob(kind="cycle", input="c_f", repeat=1000), [], rows, JobBudget(max_output_frames=frames * 1000))
    error = rejected(CycleJob(kind="cycle", input="c_f", repeat=1000), rows, JobBudget(max_output_frames=frames * 999))
    assert error.loc == ["body", "repeat"]
    assert f"{frames * 1000:,}" in str(error) and "LOCOMOTION_MAX_OUTPUT_FRAMES" in str(error)


def test_a_clip_without_a_loop_cycle_cannot_be_a_job_input(rows):
    still = dict(rows["c_f"], id="c_s", analysis=json.dumps({"cycle": None, "cycle_error": "the feet never lift",
                                                             "stances": []}))
    error = rejected(CycleJob(kind="cycle", input="c_s"), {**rows, "c_s": still})
    assert error.loc == ["body", "input"] and "no loop cycle" in str(error) and "the feet never lift" in str(error)
    error = rejected(TransferJob(kind="transfer", input="c_f", timing="c_s"), {**rows, "c_s": still},
                     sources=[{"clip": "c_s", "weight": 1.0}])
    assert error.loc == ["body", "timing", "0"]


def test_start_stance_must_be_one_of_the_clips_stances(rows):
    stances = len(json.loads(rows["c_f"]["analysis"])["stances"])
    error = rejected(CycleJob(kind="cycle", input="c_f", start_stance=stances), rows)
    assert error.loc == ["body", "start_stance"] and f"has {stances} stances" in str(error)


def test_stretch_factors_multiply_over_overlapping_spans_and_are_bounded(rows):
    job = TransferJob(kind="transfer", input="c_f", stretch={"SS-MS": 4, "SS-ES": 3})
    check_job(job, [], rows, JobBudget(max_stretch=12))
    error = rejected(job, rows, JobBudget(max_stretch=10))
    assert "largest phase stretch factor is 12" in str(error) and error.loc == ["body", "stretch"]
    error = rejected(TransferJob(kind="transfer", input="c_f", stretch={"MS-ES": 0.05}), rows)
    assert "smallest phase stretch factor is 0.05" in str(error)
    error = rejected(TransferJob(kind="transfer", input="c_f", stretch={"HO-ES": 2}), rows)
    assert "no such span" in str(error)


def test_transfer_frames_follow_cycles_stretch_and_output_fps(rows):
    sources = [{"clip": "c_t", "weight": 1.0}]
    tired = json.loads(rows["c_t"]["analysis"])["cycle"]["frames"] / json.loads(rows["c_t"]["info"])["fps"]
    job = TransferJob(kind="transfer", input="c_f", timing="c_t", cycles=50, stretch={"MS-ES": 2}, fps=120)
    expected = 50 * tired * 2 * 120
    check_job(job, sources, rows, JobBudget(max_output_frames=int(expected * 1.01)))
    error = rejected(job, rows, JobBudget(max_output_frames=int(expected * 0.99)), sources=sources)
    assert error.loc == ["body", "cycles"] and f"{expected:,.0f}" in str(error)
    blend = [{"clip": "c_t", "weight": 1.0}] * 9
    error = rejected(TransferJob(kind="transfer", input="c_f", timing=[{"clip": "c_t"}] * 9), rows, sources=blend)
    assert "blend sources is 9, over the limit of 8" in str(error)


def synthesize(points, schedule=None, units="leg") -> SynthesizeJob:
    return SynthesizeJob(kind="synthesize", input="c_f", path={"points": points, "units": units},
                         schedule=schedule or [{"timing": "c_t"}])


def test_path_length_in_leg_lengths_and_points(rows):
    leg = json.loads(rows["c_f"]["info"])["leg_length"]
    check_job(synthesize([[0, 0], [30, 40]]), [], rows, JobBudget(max_path_leg_lengths=50))
    error = rejected(synthesize([[0, 0], [30, 40.1]]), rows, JobBudget(max_path_leg_lengths=50))
    assert "path length in leg lengths is 50.1" in str(error) and error.loc == ["body", "path"]
    error = rejected(synthesize([[0, 0], [60 * leg, 0]], units="clip"), rows, JobBudget(max_path_leg_lengths=50))
    assert "is 60" in str(error)
    error = rejected(synthesize([[k, 0] for k in range(1001)]), rows)
    assert "path points is 1,001, over the limit of 1,000" in str(error)
    for bad in ([[0, 0], [float("nan"), 0]], [[0, 0], [float("inf"), 0]], [[0, 0], [10 ** 400, 0]], [[0, 0]],
                [[1, 1], [1, 1]]):
        assert rejected(synthesize(bad), rows).loc == ["body", "path"]


def test_schedule_cycles_segments_and_blends(rows):
    error = rejected(synthesize([[0, 0], [4, 0]], [{"timing": "c_t", "cycles": 1e9}, {"timing": "c_f"}]), rows)
    assert "schedule's cycles is 1,000,000,000, over the limit of 1,000" in str(error)
    error = rejected(synthesize([[0, 0], [4, 0]], [{"timing": "c_t", "cycles": 1}] * 101), rows)
    assert "schedule segments is 101" in str(error)
    error = rejected(synthesize([[0, 0], [4, 0]], [{"timing": [{"clip": "c_t", "weight": 1}] * 9}]), rows)
    assert error.loc == ["body", "schedule", "0", "timing"]
    error = rejected(synthesize([[0, 0], [4, 0]], [{"timing": "c_t", "stretch": {"MS-ES": 50}}]), rows)
    assert error.loc == ["body", "schedule", "0", "stretch"]


def test_synthesize_frames_count_the_cycles_the_path_needs(rows):
    """1000 leg lengths at F's stride of 1.7 leg lengths need ~590 cycles of ~1.1 s at 30 fps."""
    cycle = json.loads(rows["c_f"]["analysis"])["cycle"]
    leg = json.loads(rows["c_f"]["info"])["leg_length"]
    stride = np.linalg.norm(cycle["displacement"]) / leg
    tired = json.loads(rows["c_t"]["analysis"])["cycle"]["frames"] / json.loads(rows["c_t"]["info"])["fps"]
    fps = json.loads(rows["c_f"]["info"])["fps"]
    expected = (1000 / stride + 2) * tired * fps
    job = synthesize([[0, 0], [1000, 0]])
    check_job(job, [], rows, JobBudget(max_output_frames=int(expected * 1.01)))
    error = rejected(job, rows, JobBudget(max_output_frames=int(expected * 0.99)))
    assert f"{expected:,.0f}" in str(error)


def test_budget_defaults_come_from_the_settings(monkeypatch, tmp_path):
    monkeypatch.setenv("LOCOMOTION_MAX_STRETCH", "4.5")
    monkeypatch.setenv("LOCOMOTION_MAX_OUTPUT_FRAMES", "1234")
    budget = JobBudget.from_settings(Settings.from_env(tmp_path))
    assert budget.max_stretch == 4.5 and budget.max_output_frames == 1234
    monkeypatch.setenv("LOCOMOTION_MAX_STRETCH", "nan")
    with pytest.raises(ValueError, match="LOCOMOTION_MAX_STRETCH must be a positive number"):
        Settings.from_env(tmp_path)


def test_session_rate_limit_is_a_token_bucket_per_client():
    limit = RateLimit(rate_per_minute=6, burst=3)
    assert [limit.retry_after("a", now=0.0) for _ in range(3)] == [0, 0, 0]
    assert limit.retry_after("a", now=0.0) == 10  # one token every 10 s
    assert limit.retry_after("b", now=0.0) == 0
    assert limit.retry_after("a", now=5.0) == 5
    assert limit.retry_after("a", now=10.0) == 0
    assert limit.retry_after("a", now=10.0) == 10


def test_the_address_space_limit_turns_an_allocation_past_it_into_memory_error():
    process.warm_up()
    with pytest.raises(MemoryError):
        with process.address_space_limit(64):
            np.ones(200 * 1024 * 1024 // 8)
    assert np.ones(200 * 1024 * 1024 // 8).size  # lifted again


def test_orphan_files_are_the_files_no_row_stands_for(tmp_path):
    store = Store(Settings.from_env(data_dir=tmp_path, database_url="", storage="files"))
    store.initialise()
    session, _ = store.create_session(3600)
    sid = session["id"]
    store.blobs.put(store.clip_key(sid, "c_kept"), b"HIERARCHY")
    kept = store.local_file(store.clip_key(sid, "c_kept"))
    store.add_clip(10, clip_id="c_kept", session_id=sid, name="kept", origin="upload", size=9, info={}, analysis={})
    store.add_job(10, job_id="j_done", session_id=sid, kind="cycle", params={})
    store.add_job(10, job_id="j_failed", session_id=sid, kind="cycle", params={})
    store.finish_job("j_done", "succeeded")
    store.finish_job("j_failed", "failed", "no")
    for key in (store.result_key(sid, "j_done"), store.result_key(sid, "j_failed"),
                store.clip_key(sid, "c_gone"), store.result_key(sid, "j_gone")):
        store.blobs.put(key, b"x")
    temporary = kept.with_suffix(".tmp-0a1b2c3d")
    temporary.write_bytes(b"half")
    orphans = sorted(p.name for p in store.orphan_files())
    assert orphans == sorted(["j_failed.bvh", "c_gone.bvh", "j_gone.bvh", temporary.name])
