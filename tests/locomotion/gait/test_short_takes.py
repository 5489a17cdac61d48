"""Clips as they come: short takes cut from the shared walks, joins of two styles, starts from standing,
and the two style-set takes in shared/data/xia (the clips are made here, never stored in the repo)."""
from __future__ import annotations

import numpy as np
import pytest

from clipmaking import cut, join, standing_start, turned
from locomotion import pipeline, read_bvh
from locomotion.errors import LocomotionError
from locomotion.gait.analysis import analyse
from locomotion.gait.cycle import repeat
from locomotion.core.kinematics import global_pose
from locomotion.quality.measures import frame_moves
from locomotion.quality.skate import seam_ratio
from locomotion.core.ops import resample
from locomotion.samples.synth import synth_walk
from locomotion_service.models import CycleJob, SynthesizeJob, TransferJob


@pytest.fixture(scope="module")
def walks(bandai_walks):
    return {path.stem: read_bvh(path) for path in bandai_walks}


def _first_gait_cycle(motion):
    """The first complete stance of the uncut clip and the next SS of the same foot."""
    stances = analyse(motion).keytimes.stances
    first = stances[0]
    following = next(s for s in stances if s.foot == first.foot and s.ss > first.ss)
    return first, following


# At 120 fps a stance the clip's end cuts can start up to 2 frames (17 ms) off its SS in the whole take:
# the detector's planted-spot estimate near the clip end (see the note of issue 11).
@pytest.mark.parametrize("fps,tolerance", [(None, 1), (120.0, 2), (24.0, 1)])
def test_takes_cut_to_one_gait_cycle_keep_its_length(walks, fps, tolerance):
    assert len(walks) == 15
    errors = {}
    for name, motion in walks.items():
        motion = motion if fps is None else resample(motion, fps)
        first, following = _first_gait_cycle(motion)
        period = following.ss - first.ss
        for extra in (0.1, 0.2, 0.4):
            take = cut(motion, first.ss, following.ss + int(round(extra * motion.fps)) + 1)
            result = analyse(take)
            assert result.cycle is not None, (name, extra, result.cycle_error)
            errors[(name, extra)] = result.cycle.frames - period
            assert result.cycle.start == 0 and "cycle from stance" in result.cycle.reason
            if extra == 0.1:
                assert "the clip ends during the next" in result.cycle.reason, (name, result.cycle.reason)
    worst = max(errors.items(), key=lambda item: abs(item[1]))
    assert abs(worst[1]) <= tolerance, (worst, errors)


def test_cut_take_loops_without_a_seam(walks):
    motion = walks["walk_normal_001"]
    first, following = _first_gait_cycle(motion)
    take = cut(motion, first.ss, following.ss + 4)   # 0.1 s of the next stance at 30 fps
    result = analyse(take)
    looped = global_pose(repeat(result.cycle, 3))
    pelvis = result.rig["pelvis"]
    median = float(np.median(frame_moves(result.pose, pelvis)))
    n = result.cycle.frames
    assert seam_ratio(looped, pelvis, [n, 2 * n], median) <= 1.5


def test_two_styles_joined_give_a_cycle_from_one_of_them(walks):
    normal, tired = walks["walk_normal_001"], walks["walk_tired_001"]
    for cut_at, start_at in ((109, 58), (141, 21)):
        joined, middle = join(normal, cut_at, tired, start_at, 0.5)
        window = int(round(0.5 * normal.fps))
        result = analyse(joined)
        cycle = result.cycle
        before = cycle.end + cycle.blend_frames <= cut_at
        after = cycle.start >= cut_at + window
        assert before or after, (cut_at, cycle.start, cycle.end, cycle.reason)
        # The report says which stances (and so which side of the join) the cycle came from.
        assert f"frames {cycle.start}-{cycle.end}" in cycle.reason
        assert "regular run of steady stances" in cycle.reason


def test_a_start_from_standing_is_not_steady(walks, bandai_clips):
    bow = read_bvh(next(p for p in bandai_clips if p.stem == "bow_normal_001"))
    clip, walking_from = standing_start(walks["walk_normal_001"], bow, hold=1.0, blend=0.5)
    result = analyse(clip)
    report = pipeline.analysis_dict(result)
    standing = [p for p in report["partial_stances"] if p["first"] == 0]
    assert standing and not any(p["steady"] for p in standing)
    # The first whole stance is the walk's own (it lands as the blend ends): found, and the cycle is
    # built after the standing contacts, from the walk.
    first = report["stances"][0]
    assert first["ss"] < walking_from + clip.fps * 0.5, first
    assert any(s["steady"] for s in report["stances"])
    assert result.cycle.start >= walking_from


def test_other_directions_runs_and_dashes_keep_their_stances(bandai_clips):
    by_name = {p.stem: p for p in bandai_clips}
    for name in ("walk-left_normal_001", "walk-back_normal_001", "run_normal_001", "dash_normal_001"):
        result = analyse(read_bvh(by_name[name]))
        assert result.keytimes.stances, name
        if name == "walk-left_normal_001":
            assert result.cycle is not None and result.cycle.frames > 0
        else:   # too short for a gait cycle: they say what is there and what is missing
            assert result.cycle is None and "a loop cycle needs SS of one foot" in result.cycle_error, name


def test_a_take_with_less_than_a_cycle_says_what_is_missing(shared_data):
    motion = read_bvh(shared_data / "xia" / "sexy_01_001.bvh")
    result = analyse(motion)
    assert result.cycle is None
    assert result.cycle_error.startswith("the clip holds a left stance (frames ")
    assert "and two partial right stances (frames " in result.cycle_error
    assert "a loop cycle needs SS of one foot and that foot's next SS" in result.cycle_error
    with pytest.raises(LocomotionError, match="the clip holds a left stance"):
        pipeline.run_cycle(motion, {})


def test_mirror_half_loops_a_half_cycle_and_warns(shared_data):
    motion = read_bvh(shared_data / "xia" / "sexy_01_001.bvh")
    out, report = pipeline.run_cycle(motion, {"mirror_half": True, "repeat": 3})
    cycle = report["cycle"]
    assert cycle["mirrored"] and report["warnings"] and "gait becomes symmetric" in report["warnings"][0]
    result = analyse(motion)
    left = result.keytimes.of_foot("left")[0]
    right = next(p for p in result.keytimes.partial if p.foot == "right" and p.cut == "end")
    assert abs(cycle["frames"] - 2 * (right.ss - left.ss)) <= 2
    assert cycle["heading_change_degrees"] == 0.0
    looped = global_pose(out)
    pelvis = result.rig["pelvis"]
    median = float(np.median(frame_moves(result.pose, pelvis)))
    n = cycle["frames"]
    assert seam_ratio(looped, pelvis, [n // 2, n, 2 * n], median) <= 1.5


def test_a_standing_take_stays_not_locomotion(shared_data):
    motion = read_bvh(shared_data / "xia" / "depressed_18_000.bvh")
    for mirror in (False, True):
        result = analyse(motion, mirror_half=mirror)
        assert result.cycle is None and "not locomotion" in result.cycle_error


def test_short_takes_serve_as_timing_and_path_sources(walks):
    normal, tired = walks["walk_normal_001"], walks["walk_tired_001"]
    first, following = _first_gait_cycle(tired)
    take = cut(tired, first.ss, following.ss + 4)
    out, report = pipeline.run_transfer(normal, [(take, 1.0)], {"cycles": 1})
    assert report["source_cycles"][0]["frames"] == following.ss - first.ss
    assert report["warnings"] == []
    path = {"points": [[0, 0], [0, 6]], "units": "leg", "smooth": False}
    out, report = pipeline.run_synthesize(normal, path, [{"timing": "take"}], {"take": take}, {})
    assert out.frame_count > 0


def test_jobs_take_mirror_half():
    clip = "c_3f9a01b2c4d5e6f7"
    assert CycleJob(kind="cycle", input=clip, mirror_half=True).options()["mirror_half"] is True
    assert TransferJob(kind="transfer", input=clip, timing=clip).options()["mirror_half"] is False
    assert SynthesizeJob(kind="synthesize", input=clip, path={}, schedule=[], mirror_half=True).options()["mirror_half"]


@pytest.mark.parametrize("first,second", [("basic", "tired"), ("basic", "energetic"), ("confident", "sneaky")])
def test_synthetic_walks_of_two_styles_joined_cycle_on_one_side(first, second):
    a = synth_walk(first, cycles=4, fps=30, noise=0.003, seed=2)
    b = synth_walk(second, cycles=4, fps=30, noise=0.003, seed=3)
    cut_at = [s for s in a.stances if s.foot == "left"][2].ss
    start_at = [s for s in b.stances if s.foot == "left"][1].ss
    joined, _ = join(a.motion, cut_at, b.motion, start_at, 0.5)
    cycle = analyse(joined).cycle
    assert cycle.end + cycle.blend_frames <= cut_at or cycle.start >= cut_at + 15, (cycle.start, cycle.end)


def test_synthetic_takes_cut_to_one_gait_cycle_keep_the_true_period():
    from locomotion.samples.synth import PROFILES
    errors = {}
    for name in PROFILES:
        walk = synth_walk(name, cycles=3, fps=30, noise=0.005, seed=1)
        first, following = _first_gait_cycle(walk.motion)
        true_first = max((t for t in walk.stances if t.foot == first.foot and t.ss <= first.ss + 3), key=lambda t: t.ss)
        true_next = min((t for t in walk.stances if t.foot == first.foot and t.ss > first.ss + 3), key=lambda t: t.ss)
        for extra in (0.1, 0.4):
            result = analyse(cut(walk.motion, first.ss, following.ss + int(round(extra * 30)) + 1))
            assert result.cycle is not None, (name, extra, result.cycle_error)
            errors[(name, extra)] = result.cycle.frames - (true_next.ss - true_first.ss)
    assert max(abs(e) for e in errors.values()) <= 1, errors


@pytest.mark.parametrize("degrees_per_second", [20.0, -20.0])
def test_a_turning_take_keeps_its_heading_change_per_cycle(walks, degrees_per_second):
    motion = turned(walks["walk_normal_001"], degrees_per_second)
    result = analyse(motion)
    assert result.steadiness.steady.all()   # a steady turn is steady walking
    first, following = _first_gait_cycle(motion)
    take = analyse(cut(motion, first.ss, following.ss + 4))
    for cycle in (result.cycle, take.cycle):
        expected = abs(degrees_per_second) * cycle.frames / motion.fps
        assert abs(np.degrees(cycle.heading_change) - expected) <= 3.0, (cycle.start, cycle.end, cycle.heading_change)
