"""The naturalness bench's own measures (bench/naturalness_measures.py) against synthetic ground truth.

The walks come from locomotion.samples.synth with phase durations on whole frames, so one gait cycle
is a known number of frames and cutting it out and laying it end to end (the root moved on by one
stride per copy) is an exact loop, without the library's cycle detection. Edits to the raw channels
(a knee's hinge channel, the root's forward channel) give the expected change of each measure.
"""
from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))

from bench_naturalness import CHECKS, TAKE_PAIRS, judge, take_pairs  # noqa: E402
from naturalness_measures import humps, measure  # noqa: E402

from locomotion.core.kinematics import global_pose  # noqa: E402
from locomotion.core.skeleton import Motion  # noqa: E402
from locomotion.samples.synth import GaitProfile, synth_walk  # noqa: E402

FPS = 30
COPIES = 3
START = 10   # first frame of the cut cycle
STYLE = {"stride": 1.4, "arm_swing": 20, "arm_lag": 0.06, "bob": 0.03, "sway": 0.03}
# 0.2 + 0.2 + 0.3 s stance and 0.4 s swing: a 33-frame cycle at 30 fps, both feet alike
EVEN = GaitProfile("even", foot_strike=0.2, foot_flat=0.2, push_off=0.3, swing=0.4, **STYLE)
# the right foot stays flat 0.2 s longer: stance shares 21/33 and 27/33
LIMP = GaitProfile("limp", foot_strike=0.2, foot_flat=0.2, push_off=0.3, swing=0.4, right_foot_strike=0.2,
                   right_foot_flat=0.4, right_push_off=0.3, **STYLE)


def _columns(motion: Motion, joint: str) -> tuple[int, list[str]]:
    """First channel column of a joint and its channel names."""
    sk = motion.skeleton
    column = 0
    for j, name in enumerate(sk.names):
        if name == joint:
            return column, list(sk.channels[j])
        column += len(sk.channels[j])
    raise KeyError(joint)


def _loop(profile: GaitProfile, copies: int = COPIES) -> tuple[Motion, int]:
    """One cycle of a synthetic walk laid end to end `copies` times, and the cycle's frame count."""
    walk = synth_walk(profile, cycles=6, fps=FPS)
    frames = profile.cycle * FPS
    period = round(frames)
    assert abs(frames - period) < 1e-9
    motion = walk.motion
    column, _ = _columns(motion, "Hips")
    cycle = motion.channels[START:START + period]
    travel = np.zeros(cycle.shape[1])
    travel[column:column + 3] = motion.channels[START + period, column:column + 3] - motion.channels[START, column:column + 3]
    channels = np.concatenate([cycle + k * travel for k in range(copies)])
    return Motion(motion.skeleton, motion.frame_time, channels), period


def _edited(motion: Motion, joint: str, channel: str, change) -> Motion:
    """The motion with `change` (a scalar or a per-frame array) added to one raw channel."""
    column, names = _columns(motion, joint)
    channels = motion.channels.copy()
    channels[:, column + names.index(channel)] += change
    return Motion(motion.skeleton, motion.frame_time, channels)


@pytest.fixture(scope="module")
def even():
    return _loop(EVEN)


def test_the_cut_cycle_is_a_pure_hinge_at_the_knee(even):
    """The edits below turn the knee's X channel: the generator's knee rotates about that axis alone."""
    motion, _ = even
    column, names = _columns(motion, "LowerLeg_L")
    others = [column + names.index(c) for c in ("Zrotation", "Yrotation")]
    assert np.abs(motion.channels[:, others]).max() < 1e-6


def test_knee_straightest_is_the_law_of_cosines_minimum(even):
    motion, _ = even
    m = measure(motion, COPIES)
    pose = global_pose(motion)     # the library's forward kinematics: a second opinion on the geometry
    names = list(motion.skeleton.names)
    for side, key in (("L", "l"), ("R", "r")):
        hip, knee, ankle = (pose.positions[:, names.index(f"{j}_{side}")] for j in ("UpperLeg", "LowerLeg", "Foot"))
        thigh = np.linalg.norm(knee - hip, axis=1).mean()
        shin = np.linalg.norm(ankle - knee, axis=1).mean()
        reach = np.linalg.norm(ankle - hip, axis=1)
        flexion = 180.0 - np.degrees(np.arccos((thigh ** 2 + shin ** 2 - reach ** 2) / (2 * thigh * shin)))
        assert m.knee_straightest[key] == pytest.approx(flexion.min(), abs=0.05)
    # the generator keeps a little bend (hip to ankle at most 0.997 L): about 9 degrees, never straight
    assert min(m.knee_straightest.values()) > 8.5


def test_a_knee_bent_further_is_straightest_that_much_later(even):
    motion, _ = even
    before = measure(motion, COPIES)
    after = measure(_edited(motion, "LowerLeg_L", "Xrotation", 10.0), COPIES)
    assert after.knee_straightest["l"] == pytest.approx(before.knee_straightest["l"] + 10.0, abs=0.01)
    assert after.knee_straightest["r"] == pytest.approx(before.knee_straightest["r"], abs=1e-6)
    assert after.snap == pytest.approx(before.snap, rel=1e-6)   # a constant bend has no acceleration


def test_flexion_is_signed_through_straight(even):
    """A knee turned past straight reads negative (bent backwards), and its acceleration does not fold at 0."""
    motion, _ = even
    before = measure(motion, COPIES)
    after = measure(_edited(motion, "LowerLeg_L", "Xrotation", -(before.knee_straightest["l"] + 5.0)), COPIES)
    assert after.knee_straightest["l"] == pytest.approx(-5.0, abs=0.01)
    assert after.snap == pytest.approx(before.snap, rel=1e-6)


def test_a_one_frame_snap_is_found_where_it_is(even):
    motion, period = even
    clean = measure(motion, COPIES)
    bump = np.zeros(motion.frame_count)
    frame = period + 7
    bump[frame] = 15.0
    snapped = measure(_edited(motion, "LowerLeg_L", "Xrotation", bump), COPIES)
    expected = 2 * 15.0 * FPS ** 2       # the second difference at the bumped frame
    assert clean.snap < expected / 1.5
    assert abs(snapped.snap - expected) <= clean.snap
    assert snapped.snap_at == ("l_knee", 7, period)
    assert snapped.snap > 1.5 * clean.snap                       # the bench's snap check fails it


def test_a_cycle_that_does_not_close_snaps_at_the_loop_seam(even):
    motion, period = even
    clean = measure(motion, COPIES)
    drift = np.tile(np.arange(period) * 30.0 / period, COPIES)   # the knee drifts 30 degrees over the cycle
    seamed = measure(_edited(motion, "LowerLeg_L", "Xrotation", drift), COPIES)
    jump = 30.0 * (period - 1) / period * FPS ** 2
    assert seamed.snap_at[0] == "l_knee" and seamed.snap_at[1] in (0, period - 1)
    assert abs(seamed.snap - jump) <= clean.snap


def test_limp_is_the_difference_of_the_stance_shares():
    limp_motion, period = _loop(LIMP)
    limp = measure(limp_motion, COPIES)
    truth = abs(LIMP.stance("left") - LIMP.stance("right")) / LIMP.cycle
    assert truth == pytest.approx(6 / 33)
    assert limp.limp == pytest.approx(truth, abs=1.5 / period)
    for value, foot in zip(limp.features[:2], ("left", "right")):
        assert value == pytest.approx(LIMP.stance_fraction(foot), abs=1.5 / period)


def test_an_even_walk_barely_limps(even):
    motion, period = even
    assert measure(motion, COPIES).limp <= 1.0 / period + 1e-9   # at most a frame between the feet


def test_pelvis_speed_of_a_steady_walk_and_of_a_surging_one(even):
    motion, _ = even
    steady = measure(motion, COPIES)
    speed = EVEN.stride / EVEN.cycle                             # L/s forward
    sway = EVEN.sway * 2 * math.pi / EVEN.cycle                  # L/s sideways at its fastest
    assert steady.pelvis_peak == pytest.approx(math.hypot(speed, sway), rel=0.01)
    assert steady.pelvis_cv < 0.02

    # the root surges forward twice a cycle: forward speed = speed (1 + 0.5 cos(2 w t))
    leg_cm = synth_walk(EVEN, cycles=1, fps=FPS).leg_length
    w = 2 * math.pi / EVEN.cycle
    amplitude = 0.5 * speed / (2 * w)                            # L
    t = np.arange(motion.frame_count) / FPS
    surging = measure(_edited(motion, "Hips", "Zposition", amplitude * leg_cm * np.sin(2 * w * t)), COPIES)
    assert surging.pelvis_peak == pytest.approx(1.5 * speed, rel=0.03)
    assert surging.pelvis_cv == pytest.approx(0.5 / math.sqrt(2), rel=0.05)
    assert surging.features[3] == surging.pelvis_cv              # the style feature's pelvis_speed_cv, reused


def test_swing_humps_count_maxima_not_jitter():
    t = np.linspace(0.0, 1.0, 15)
    one = 4.0 * np.sin(np.pi * t)
    assert humps(one) == 1
    assert humps(one + 0.01 * np.sin(40 * t)) == 1                # ripple under the prominence
    two = one - 2.0 * np.exp(-((t - 0.5) / 0.12) ** 2)             # a dip mid-swing: hesitation
    assert humps(two) == 2
    assert humps(np.linspace(0.0, 3.0, 12)) == 1                   # still rising at contact: one maximum


def test_clean_synthetic_swings_have_one_speed_maximum(even):
    motion, _ = even
    m = measure(motion, COPIES)
    assert m.swing_humps["l"] == [1] and m.swing_humps["r"] == [1]
    assert m.head_humps == 2                                      # the head rises and falls once per step


def test_arm_coordination_and_swing_per_side(even):
    motion, _ = even
    m = measure(motion, COPIES)
    assert m.arm_leg["left"] > 0.9 and m.arm_leg["right"] > 0.9
    still, _ = _loop(GaitProfile("still", foot_strike=0.2, foot_flat=0.2, push_off=0.3, swing=0.4,
                                 **{**STYLE, "arm_swing": 0.0}))
    hanging = measure(still, COPIES)
    assert m.arm_swing["left"] > 0.3 and hanging.arm_swing["left"] < 0.05 and hanging.arm_swing["right"] < 0.05


def test_the_bench_checks_pass_a_clip_against_itself_and_catch_a_limp_and_a_snap(even):
    motion, period = even
    m = measure(motion, COPIES)
    same = judge(("even", "even"), m, m, m, m.hinge_axes)
    assert all(same[c] for c in CHECKS) and same["all_checks"]

    limp_m = measure(_loop(LIMP)[0], COPIES)
    limped = judge(("limp", "even"), limp_m, m, m, m.hinge_axes)
    assert not limped["limp"] and not limped["knees"] and not limped["all_checks"]

    bump = np.zeros(motion.frame_count)
    bump[period + 7] = 15.0
    snapped_m = measure(_edited(motion, "LowerLeg_L", "Xrotation", bump), COPIES)
    snapped = judge(("snapped", "even"), snapped_m, m, m, m.hinge_axes)
    assert not snapped["snap"] and snapped["limp"] and snapped["knees"]


def test_bandai2_pairs_pair_other_takes_of_every_style_pair():
    styles = ("active", "elderly", "exhausted", "feminine", "masculine", "normal", "youthful")
    names = [f"bandai2/walk_{s}_{k:03d}" for s in styles for k in range(1, 5)]
    pairs = take_pairs(names, 2)
    assert len(pairs) == 42 * 2 and len(set(pairs)) == len(pairs)

    def split(name):
        style, take = name.split("/")[1][len("walk_"):].rsplit("_", 1)
        return style, int(take)

    counts: dict = {}
    for a, b in pairs:
        (sa, ta), (sb, tb) = split(a), split(b)
        assert sa != sb and ta != tb
        counts[sa, sb] = counts.get((sa, sb), 0) + 1
    assert len(counts) == 42 and set(counts.values()) == {2}
    assert {(split(a)[1], split(b)[1]) for a, b in pairs} == {(1, 2), (3, 4)}
    assert len(take_pairs(names, len(TAKE_PAIRS))) == 42 * 12


def test_knees_are_judged_while_their_foot_is_down(even):
    """A knee straightened in the swing alone leaves knee_straightest as it was: the stance is what counts (a
    knee that straightens only at the strike and stays bent through the stance must not pass)."""
    motion, period = even
    before = measure(motion, COPIES)
    # In mid-swing (the ankle at its highest) the left knee is straightened past its stance's straightest, over
    # five frames of every copy: over the whole cycle that would be the knee's straightest.
    positions = global_pose(motion).positions
    names = list(motion.skeleton.names)
    ankle = positions[:, names.index("Foot_L")]
    swing = int(np.argmax(ankle[period:2 * period, 1]))
    flexion = before.hinge_angles["l_knee"]
    bump = np.zeros(motion.frame_count)
    for copy in range(COPIES):
        frames = np.arange(swing - 2, swing + 3) + copy * period
        frames = frames[(frames >= 0) & (frames < motion.frame_count)]
        bump[frames] = before.knee_straightest["l"] - 5.0 - flexion[frames]
    after = measure(_edited(motion, "LowerLeg_L", "Xrotation", bump), COPIES)
    assert after.hinge_angles["l_knee"].min() == pytest.approx(before.knee_straightest["l"] - 5.0, abs=0.01)
    assert after.knee_straightest["l"] == pytest.approx(before.knee_straightest["l"], abs=1e-6)
    # Bent 10 degrees further only while the foot is down, it reads 10 degrees later.
    down = np.zeros(motion.frame_count)
    heights = ankle[:, 1]
    down[heights - heights.min() < 0.03 * (heights.max() - heights.min()) + 1e-9] = 10.0
    stance = measure(_edited(motion, "LowerLeg_L", "Xrotation", down), COPIES)
    assert stance.knee_straightest["l"] >= before.knee_straightest["l"] + 5.0
