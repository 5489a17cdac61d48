"""Synthetic walks: the ground truth is physically true in the generated clip.

Planted joints are exactly still and the free ones move; key times sit where the joint
motion says; phase durations follow the profile (Table 2 of the paper); every naming,
unit and axis variant survives a BVH round trip with the right rig, up axis, units and
leg length; noise has the requested size; the arms show the requested succession.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from locomotion import read_bvh, write_bvh
from locomotion.core.kinematics import global_pose
from locomotion.gait.rig import find_rig, foot_positions, measure_body
from locomotion.samples.synth import METRES_PER_UNIT, PROFILES, GaitProfile, SynthWalk, TrueStance, synth_walk, write_example_library

TABLE2 = {  # frames at 120 fps: left FS FF PO, right FS FF PO (paper, Table 2)
    "basic": (28, 18, 37, 24, 16, 38), "female": (42, 14, 49, 38, 12, 42), "jogging": (18, 19, 16, 17, 19, 15),
    "bouncy": (10, 23, 25, 12, 24, 28), "confident": (14, 23, 25, 12, 20, 33), "sneaky": (71, 20, 58, 68, 14, 52),
    "energetic": (13, 29, 20, 10, 28, 15), "tired": (20, 69, 13, 20, 62, 15),
}
STILL = 1e-6      # leg lengths per second: a planted joint
MOVING = 0.05     # leg lengths per second: clearly not planted


def _feet(walk: SynthWalk) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Ankle and toe tracks of both feet in leg lengths, canonical up = the clip's up axis."""
    pose = global_pose(walk.motion)
    rig = find_rig(walk.motion.skeleton)
    return {side: tuple(p / walk.leg_length for p in foot_positions(walk.motion, pose, rig, side))
            for side in ("left", "right")}


def _speed(track: np.ndarray, fps: float) -> np.ndarray:
    """Speed between frame k and k + 1, (F - 1,)."""
    return np.linalg.norm(np.diff(track, axis=0), axis=1) * fps


@pytest.fixture(scope="module")
def walks() -> dict[tuple[str, int], SynthWalk]:
    return {(name, fps): synth_walk(name, cycles=3, fps=fps) for name in PROFILES for fps in (30, 120)}


def test_profiles_follow_table2():
    assert set(TABLE2) <= set(PROFILES)
    for name, frames in TABLE2.items():
        profile = PROFILES[name]
        got = np.array(profile.phases("left") + profile.phases("right")) * 120
        np.testing.assert_allclose(got, frames, atol=1e-9, err_msg=name)
        for foot in ("left", "right"):
            fraction = profile.stance_fraction(foot)
            if name == "jogging":
                assert fraction < 0.5
            else:
                assert 0.5 < fraction < 0.7, (name, foot, fraction)
        assert profile.has_flight == (name == "jogging")


@pytest.mark.parametrize("name", sorted(PROFILES))
@pytest.mark.parametrize("fps", [30, 120])
def test_planted_joints_are_still_and_free_joints_move(walks, name, fps):
    walk = walks[name, fps]
    feet = _feet(walk)
    heel = walk.profile.strike == "heel"
    assert walk.stances
    for s in walk.stances:
        ankle, toe = (_speed(track, fps) for track in feet[s.foot])
        first, first_speed, second_speed = (s.ss, ankle, toe) if heel else (s.ss, toe, ankle)
        # contact joint planted from SS, the other from FF; the ankle lifts at HO, the toe at ES
        assert first_speed[first:s.ff].max() < STILL
        assert ankle[s.ff:s.ho].max() < STILL and toe[s.ff:s.es].max() < STILL
        assert first_speed[first - 1] > MOVING, "the contact joint arrives moving"
        assert second_speed[s.ss:s.ff].min() > MOVING, "the other joint rolls down during FS"
        assert ankle[s.ho] > MOVING and ankle[s.ho:s.es].min() > MOVING, "heel rises during PO"
        assert toe[s.es] > MOVING, "the toe leaves at ES"


@pytest.mark.parametrize("name", sorted(PROFILES))
def test_feet_touch_the_ground_only_in_stance(walks, name):
    walk = walks[name, 120]
    feet = _feet(walk)
    ankle_ground = min(feet[f][0][:, 1].min() for f in feet)
    toe_ground = min(feet[f][1][:, 1].min() for f in feet)
    for side in ("left", "right"):
        ankle, toe = feet[side]
        stances = [s for s in walk.stances if s.foot == side]
        for s in stances:
            flat = slice(s.ff, s.ho + 1)
            assert np.allclose(ankle[flat, 1], ankle_ground) and np.allclose(toe[flat, 1], toe_ground)
        for before, after in zip(stances[:-1], stances[1:]):
            swing = slice(before.es + 1, after.ss)
            assert toe[swing, 1].min() > toe_ground + 1e-4, "the toe clears the ground in swing"
            assert ankle[swing, 1].min() > ankle_ground + 1e-4


@pytest.mark.parametrize("name", sorted(PROFILES))
@pytest.mark.parametrize("fps", [30, 120])
def test_mid_stance_is_the_swing_ankle_peak(walks, name, fps):
    walk = walks[name, fps]
    feet = _feet(walk)
    for s in walk.stances:
        other = feet["right" if s.foot == "left" else "left"][0][:, 1]
        assert s.ff < s.ms < s.ho
        assert s.ms == s.ff + int(np.argmax(other[s.ff:s.ho + 1]))
        # it is the top of the other foot's whole swing, not just of the window
        assert other[s.ms] >= other[s.ss:s.es + 1].max() - 1e-12


@pytest.mark.parametrize("name", sorted(PROFILES))
@pytest.mark.parametrize("fps", [30, 120])
def test_durations_match_the_profile_within_a_frame(walks, name, fps):
    walk = walks[name, fps]
    profile = walk.profile
    for s in walk.stances:
        fs, ff, po = (d * fps for d in profile.phases(s.foot))
        assert abs((s.ff - s.ss) - fs) <= 1 and abs((s.ho - s.ff) - ff) <= 1 and abs((s.es - s.ho) - po) <= 1
    for foot in ("left", "right"):
        own = [s for s in walk.stances if s.foot == foot]
        for a, b in zip(own[:-1], own[1:]):
            assert abs((b.ss - a.ss) - profile.cycle * fps) <= 1
            assert abs((b.ss - a.es) - profile.swing_of(foot) * fps) <= 1


@pytest.mark.parametrize("cycles", [1, 2.5, 4])
def test_stances_alternate_and_cover_the_requested_cycles(cycles):
    walk = synth_walk("basic", cycles=cycles, fps=60)
    stances = walk.stances
    assert [s.ss for s in stances] == sorted(s.ss for s in stances)
    assert all(a.foot != b.foot for a, b in zip(stances[:-1], stances[1:]))
    for foot in ("left", "right"):
        assert len([s for s in stances if s.foot == foot]) >= math.floor(cycles)
    assert all(0 < s.ss < s.ff < s.ms < s.ho < s.es < walk.motion.frame_count - 1 for s in stances)
    assert isinstance(stances[0], TrueStance)


def test_jogging_has_flight_and_walks_have_double_support(walks):
    for name in PROFILES:
        walk = walks[name, 120]
        contact = np.zeros((2, walk.motion.frame_count), dtype=bool)
        for s in walk.stances:
            contact[0 if s.foot == "left" else 1, s.ss:s.es + 1] = True
        inside = slice(walk.stances[0].ss, walk.stances[-1].es + 1)
        both, neither = contact.all(axis=0)[inside], ~contact.any(axis=0)[inside]
        if name == "jogging":
            assert neither.any() and not both.any()
        else:
            assert both.any() and not neither.any(), name


NAMES = {
    "bandai": ("Hips", "UpperLeg_L", "LowerLeg_L", "Foot_L", "Toes_L", "Shoulder_R", "UpperArm_R", "LowerArm_R",
               "Hand_R", "Head"),
    "cmu": ("Hips", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "RightShoulder", "RightArm", "RightForeArm",
            "RightHand", "Head"),
    "mixamo": tuple(f"mixamorig:{n}" for n in ("Hips", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase",
                                               "RightShoulder", "RightArm", "RightForeArm", "RightHand", "Head")),
}
ROLES = ("pelvis", "left_hip", "left_knee", "left_ankle", "left_toe", "right_shoulder", "right_upper_arm",
         "right_forearm", "right_hand", "head")
CHANNELS = {"bandai": (6, "ZXY", 6), "cmu": (6, "ZYX", 3), "mixamo": (6, "ZXY", 3)}


@pytest.mark.parametrize("naming", sorted(NAMES))
@pytest.mark.parametrize("units", sorted(METRES_PER_UNIT))
@pytest.mark.parametrize("up", ["y", "z"])
def test_variants_round_trip_with_the_right_rig_axes_and_units(naming, units, up):
    walk = synth_walk("basic", cycles=1, fps=30, units=units, up=up, naming=naming)
    motion = read_bvh(write_bvh(walk.motion))
    assert motion.frame_count == walk.motion.frame_count and math.isclose(motion.fps, 30, rel_tol=1e-5)
    rig = find_rig(motion.skeleton)
    assert tuple(rig.names()[r] for r in ROLES) == NAMES[naming]
    root_channels, order, other_channels = CHANNELS[naming]
    sk = motion.skeleton
    assert len(sk.channels[0]) == root_channels
    assert all(len(c) == other_channels for c in sk.channels[1:])
    assert all(sk.rotation_order(j) == order for j in range(sk.joint_count))
    body = measure_body(motion, rig)
    assert body.up_axis == {"y": 1, "z": 2}[up] and body.up_sign == 1.0
    assert body.units == units
    assert math.isclose(body.leg_length, walk.leg_length, rel_tol=1e-4)
    assert math.isclose(walk.leg_length * METRES_PER_UNIT[units], 0.85, rel_tol=1e-9)
    forward = np.array([0.0, 0.0, 1.0]) if up == "y" else np.array([0.0, -1.0, 0.0])
    assert body.forward @ forward > 0.99
    before, after = global_pose(walk.motion).positions, global_pose(motion).positions
    assert np.abs(before - after).max() < 1e-4 * walk.leg_length


def test_z_up_is_the_y_up_walk_turned():
    y_up, z_up = (synth_walk("confident", cycles=1, fps=30, up=up, units="m") for up in "yz")
    a, b = global_pose(y_up.motion).positions, global_pose(z_up.motion).positions
    np.testing.assert_allclose(b, a @ Rotation.from_euler("x", 90, degrees=True).as_matrix().T, atol=1e-9)
    assert y_up.stances == z_up.stances


def test_noise_has_the_requested_std_and_is_seeded():
    clean = synth_walk("basic", cycles=2, fps=60)
    noisy = synth_walk("basic", cycles=2, fps=60, noise=0.005, seed=7)
    again = synth_walk("basic", cycles=2, fps=60, noise=0.005, seed=7)
    other = synth_walk("basic", cycles=2, fps=60, noise=0.005, seed=8)
    assert np.array_equal(noisy.motion.channels, again.motion.channels)
    assert not np.array_equal(noisy.motion.channels, other.motion.channels)
    assert noisy.stances == clean.stances
    jitter = (global_pose(noisy.motion).positions - global_pose(clean.motion).positions) / clean.leg_length
    moving = jitter[:, 1:]   # joint_Root stays at the origin, as in the Bandai-Namco files
    std = moving.std(axis=0)  # per joint and axis
    assert np.all(np.abs(std / 0.005 - 1) < 0.15), std.min() / 0.005
    assert np.abs(moving.mean(axis=0)).max() < 0.25 * 0.005 * 5
    # independent over time (capture jitter, not a slow drift)
    lagged = np.mean(moving[1:] * moving[:-1]) / np.mean(moving ** 2)
    assert abs(lagged) < 0.1
    body = measure_body(noisy.motion, find_rig(noisy.motion.skeleton))
    assert math.isclose(body.leg_length, clean.leg_length, rel_tol=1e-9)  # bones stay rigid


def _peak_frames(walk: SynthWalk, joints: list[str]) -> list[float]:
    """Cyclic peak of each joint's local rotation over one cycle (principal-axis projection)."""
    first = [s for s in walk.stances if s.foot == "left"][:2]
    window = slice(first[0].ss, first[1].ss)
    period = first[1].ss - first[0].ss
    sk = walk.motion.skeleton
    peaks = []
    for name in joints:
        rotation = Rotation.from_quat(walk.motion.rotations[window, sk.index(name)])
        deviation = (rotation.mean().inv() * rotation).as_rotvec()
        axis = np.linalg.svd(deviation - deviation.mean(axis=0), full_matrices=False)[2][0]
        axis = -axis if axis[0] > 0 else axis   # forward swing is a negative x rotation
        curve = deviation @ axis
        # refine to sub-frame accuracy on the first harmonic so offsets can be compared finely
        harmonic = np.sum(curve * np.exp(-2j * np.pi * np.arange(period) / period))
        peaks.append((-np.angle(harmonic) / (2 * np.pi) * period) % period)
    return peaks


@pytest.mark.parametrize("lag", [0.0, 0.06, 0.15])
def test_arm_succession_has_the_requested_lag(lag):
    walk = synth_walk("basic", cycles=2, fps=120, arm_lag=lag)
    period = walk.profile.cycle * 120
    chain = ["Shoulder_L", "UpperArm_L", "LowerArm_L", "Hand_L"]
    peaks = _peak_frames(walk, chain)
    offsets = (np.diff(peaks) + period / 2) % period - period / 2
    np.testing.assert_allclose(offsets, lag / 3 * period, atol=1.0)
    total = (peaks[-1] - peaks[0] + period / 2) % period - period / 2
    assert abs(total - lag * period) < 1.0


def test_arm_swing_amplitude_and_opposition_to_the_legs():
    walk = synth_walk("basic", cycles=2, fps=120, arm_swing=30)
    sk = walk.motion.skeleton
    flex = Rotation.from_quat(walk.motion.rotations[:, sk.index("UpperArm_L")]).as_euler("ZXY", degrees=True)[:, 1]
    assert abs((flex.max() - flex.min()) / 2 - 30) < 1.0
    pose = global_pose(walk.motion)
    hand_forward = pose.positions[:, sk.index("Hand_L"), 2] - pose.positions[:, sk.index("Hips"), 2]
    left = [s for s in walk.stances if s.foot == "left"]
    right = [s for s in walk.stances if s.foot == "right"]
    # the left hand is ahead at right heel strike and behind at left heel strike
    assert np.mean(hand_forward[[s.ss for s in right]]) > 0 > np.mean(hand_forward[[s.ss for s in left]])


def test_in_place_walk_stays_on_the_spot():
    walk = synth_walk("energetic", cycles=3, fps=60, in_place=True, units="m")
    pose = global_pose(walk.motion)
    hips = pose.positions[:, walk.motion.skeleton.index("Hips")] / walk.leg_length
    assert np.ptp(hips[:, 2]) < 0.1 and np.ptp(hips[:, 0]) < 0.1
    feet = _feet(walk)
    for s in walk.stances:
        ankle, toe = (_speed(t, 60) for t in feet[s.foot])
        assert ankle[s.ss:s.ho].max() < STILL and toe[s.ff:s.es].max() < STILL
    assert len(walk.stances) >= 6


def test_asymmetric_custom_profile_and_toe_strike():
    profile = GaitProfile("limp", foot_strike=0.1, foot_flat=0.3, push_off=0.2, swing=0.45, stride=1.2,
                          arm_swing=10, arm_lag=0.05, bob=0.03, sway=0.03, strike="toe",
                          right_foot_strike=0.2, right_foot_flat=0.15, right_push_off=0.15)
    walk = synth_walk(profile, cycles=3, fps=100)
    feet = _feet(walk)
    for s in walk.stances:
        fs, ff, po = (d * 100 for d in profile.phases(s.foot))
        assert abs(s.ff - s.ss - fs) <= 1 and abs(s.ho - s.ff - ff) <= 1 and abs(s.es - s.ho - po) <= 1
        ankle, toe = (_speed(t, 100) for t in feet[s.foot])
        assert toe[s.ss:s.es].max() < STILL and ankle[s.ss:s.ff].min() > MOVING  # toe first, heel lowers


def test_generation_is_deterministic_without_noise():
    a = synth_walk("tired", cycles=2, fps=30, seed=1)
    b = synth_walk("tired", cycles=2, fps=30, seed=2)
    assert np.array_equal(a.motion.channels, b.motion.channels) and a.stances == b.stances


@pytest.mark.parametrize("kwargs, words", [
    ({"profile": "moonwalk"}, "moonwalk"),
    ({"naming": "maya"}, "naming"),
    ({"units": "furlongs"}, "units"),
    ({"up": "x"}, "up axis"),
    ({"fps": 0}, "fps"),
    ({"noise": -0.1}, "noise"),
    ({"cycles": 0}, "cycles"),
    ({"profile": replace(PROFILES["basic"], swing=-1.0)}, "swing"),
    ({"profile": replace(PROFILES["basic"], strike="flat")}, "strike"),
    ({"profile": replace(PROFILES["basic"], stride=9.0)}, "stride"),
    ({"profile": "bouncy", "fps": 6}, "fps is too low"),
    ({"profile": replace(PROFILES["basic"], stride=3.5)}, "too long for its stance"),
])
def test_bad_arguments_give_clear_errors(kwargs, words):
    with pytest.raises(ValueError, match=words):
        synth_walk(**kwargs)


def test_example_library(tmp_path):
    paths = write_example_library(tmp_path / "examples")
    assert sorted(p.stem for p in paths) == sorted(PROFILES)
    for path in paths:
        motion = read_bvh(path)
        assert math.isclose(motion.fps, 30, rel_tol=1e-5)
        body = measure_body(motion, find_rig(motion.skeleton))
        assert body.units == "cm" and body.up_axis == 1
        cycle = PROFILES[path.stem].cycle
        assert abs(motion.duration - 4.5 * cycle) < 0.1
