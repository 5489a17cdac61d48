"""Key times and loop cycles on the real Bandai-Namco clips."""
from __future__ import annotations

import numpy as np
import pytest

from locomotion import read_bvh
from locomotion.errors import CycleError
from locomotion.gait.cycle import repeat
from locomotion.gait.loop import build_cycle
from locomotion.gait.contact import runs_of
from locomotion.gait.keytimes import detect_keytimes
from locomotion.core.kinematics import global_pose
from locomotion.quality.measures import frame_moves
from locomotion.quality.skate import foot_skate, seam_ratio
from locomotion.gait.contact import planted_speeds
from locomotion.gait.rig import SIDES, find_rig, foot_positions, measure_body


def _analyse(path):
    motion = read_bvh(path)
    rig = find_rig(motion.skeleton)
    pose = global_pose(motion)
    body = measure_body(motion, rig, pose)
    return motion, rig, pose, body, detect_keytimes(motion, rig, body, pose=pose)


def _reference_contacts(motion, pose, rig, body, side):
    """Independent contact reference: toe within 2% of a leg above its lowest level and slower than 0.5 L/s."""
    _, toe = foot_positions(motion, pose, rig, side)
    height = body.height(toe)
    height = (height - height.min()) / body.leg_length
    speed = np.linalg.norm(np.gradient(body.horizontal(toe), axis=0), axis=1) * motion.fps / body.leg_length
    return (height < 0.02) & (speed < 0.5)


@pytest.fixture(scope="module")
def walks(bandai_walks):
    return {p.stem: _analyse(p) for p in bandai_walks}


def test_every_walk_has_alternating_stances(walks):
    for name, (motion, rig, pose, body, keytimes) in walks.items():
        feet = [s.foot for s in keytimes.stances]
        assert len(feet) >= 4, name
        assert all(a != b for a, b in zip(feet[:-1], feet[1:])), f"{name}: stances do not alternate: {feet}"
        for s in keytimes.stances:
            assert s.ss <= s.ff <= s.ms <= s.ho <= s.es, (name, s)


def test_stances_agree_with_an_independent_contact_reference(walks):
    # Tolerances: SS within 0.1 s of where the reference contact starts. ES from 0.3 s before to 0.1 s after
    # where it ends: by Table 1 the stance ends when the toe joint starts to move (it rolls off its spot), while
    # the reference still counts a rolling toe as down until it is 2% of a leg above the ground.
    starts, ends = [], []
    for name, (motion, rig, pose, body, keytimes) in walks.items():
        for side in SIDES:
            runs = runs_of(_reference_contacts(motion, pose, rig, body, side))
            for stance in keytimes.of_foot(side):
                overlapping = runs[(runs[:, 0] <= stance.es) & (runs[:, 1] > stance.ss)]
                assert overlapping.size, f"{name} {stance}: the reference sees no contact at all"
                starts.append((stance.ss - overlapping[:, 0].min()) / motion.fps)
                ends.append((stance.es - (overlapping[:, 1].max() - 1)) / motion.fps)
    starts, ends = np.array(starts), np.array(ends)
    assert np.abs(starts).max() <= 0.1 + 1e-6, starts
    assert ends.min() >= -0.3 - 1e-6 and ends.max() <= 0.1 + 1e-6, ends
    assert np.median(np.abs(ends)) <= 0.1 + 1e-6, ends


def test_heel_strike_is_the_norm_in_walks(walks):
    strikes = [s.strike for *_, k in walks.values() for s in k.stances]
    assert strikes.count("heel") / len(strikes) > 0.8


@pytest.mark.parametrize("clip", ["run_normal_001", "dash_normal_001", "walk-back_normal_001"])
def test_runs_and_other_directions_give_stances(bandai_clips, clip):
    path = next(p for p in bandai_clips if p.stem == clip)
    *_, keytimes = _analyse(path)
    assert keytimes.stances, keytimes.reason


def test_bow_gives_no_stances_with_a_reason(bandai_clips):
    path = next(p for p in bandai_clips if p.stem == "bow_normal_001")
    motion, rig, pose, body, keytimes = _analyse(path)
    assert keytimes.stances == []
    assert "not locomotion" in keytimes.reason
    with pytest.raises(CycleError, match="not locomotion"):
        build_cycle(motion, keytimes, rig, body, pose=pose)


def test_short_run_clip_has_no_cycle_and_says_why(bandai_clips):
    path = next(p for p in bandai_clips if p.stem == "run_normal_001")
    motion, rig, pose, body, keytimes = _analyse(path)
    with pytest.raises(CycleError, match=r"the clip holds .* right stance .*; a loop cycle needs SS of one foot and "
                                         r"that foot's next SS, .*about \d\.\d s more than the clip holds"):
        build_cycle(motion, keytimes, rig, body, pose=pose)


def test_loop_cycles_are_seamless_on_every_walk(walks):
    for name, (motion, rig, pose, body, keytimes) in walks.items():
        cycle = build_cycle(motion, keytimes, rig, body, pose=pose)
        looped = repeat(cycle, 3)
        looped_pose = global_pose(looped)
        median = float(np.median(frame_moves(pose, rig["pelvis"])))
        n = cycle.frames
        assert seam_ratio(looped_pose, rig["pelvis"], [n, 2 * n], median) <= 1.5, name
        # The root keeps walking: each copy starts where the last one ended.
        pelvis = body.horizontal(looped_pose.positions[:, rig["pelvis"]])
        step = np.linalg.norm(pelvis[n] - pelvis[n - 1]) / body.leg_length
        typical = np.median(np.linalg.norm(np.diff(pelvis, axis=0), axis=1)) / body.leg_length
        assert step < 3 * typical + 1e-3, name


def test_loop_cycle_foot_skate_stays_near_the_source(walks):
    # The source is the stretch the cycle was cut from: the cycle comes from the clip's steadiest part,
    # whose own skate can differ from the whole take's (a take that slows to a stop skates less).
    ratios = {}
    for name, (motion, rig, pose, body, keytimes) in walks.items():
        cycle = build_cycle(motion, keytimes, rig, body, pose=pose)
        looped = repeat(cycle, 3)
        speeds, planted = planted_speeds(motion, rig, body, pose)
        source = slice(cycle.start, cycle.end)
        ratios[name] = foot_skate(looped, rig, body) / float(speeds[source][planted[source]].mean())
    assert max(ratios.values()) <= 1.10, ratios


def test_cycle_keytimes_are_complete_and_ordered(walks):
    for name, (motion, rig, pose, body, keytimes) in walks.items():
        cycle = build_cycle(motion, keytimes, rig, body, pose=pose)
        kinds = [(k.kind, k.foot) for k in cycle.keytimes]
        assert len(set(kinds)) == 6, (name, kinds)
        assert cycle.keytimes[0].kind == "SS" and cycle.keytimes[0].frame == 0
        frames = [k.frame for k in cycle.keytimes]
        assert frames == sorted(frames) and frames[-1] < cycle.frames


def test_explicit_start_stance_is_honoured_and_bad_one_explained(walks):
    motion, rig, pose, body, keytimes = walks["walk_normal_001"]
    cycle = build_cycle(motion, keytimes, rig, body, start_stance=2, pose=pose)
    assert cycle.start == keytimes.stances[2].ss
    last = len(keytimes.stances) - 1
    with pytest.raises(CycleError, match=f"stance {last} cannot start a cycle"):
        build_cycle(motion, keytimes, rig, body, start_stance=last, pose=pose)
