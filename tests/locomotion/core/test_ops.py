"""Slice, concatenate, sample and resample, on synthetic motions with known answers and real clips."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation, Slerp

from locomotion import Motion, Skeleton, read_bvh
from locomotion.core.kinematics import global_pose
from locomotion.core.ops import concatenate, resample, sample, sample_pose, slice_motion
from locomotion.core.quat import slerp


def two_joint_motion(values, frame_time: float = 0.1) -> Motion:
    """Root with X/Y/Z position + Z, X, Y rotation channels; child with Y, X rotations."""
    skeleton = Skeleton(("root", "child"), np.array([-1, 0]), np.array([[0, 0, 0], [0, 1, 0]], float),
                        (("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation"),
                         ("Yrotation", "Xrotation")))
    return Motion(skeleton, frame_time, np.asarray(values, float), name="two", meta={"source": "test"})


def rotation_error(a: np.ndarray, b: np.ndarray) -> float:
    """Largest angle (radians) between two arrays of quaternions (..., 4)."""
    return float((Rotation.from_quat(a.reshape(-1, 4)).inv() * Rotation.from_quat(b.reshape(-1, 4))).magnitude().max())


def ramp(frames: int) -> Motion:
    k = np.arange(frames, dtype=float)
    # The root's middle (X) angle stays below 90 degrees: no gimbal lock, so channels are unique.
    return two_joint_motion(np.stack([k, 2 * k, -k, 10 * k, 2 * k, -3 * k, 4 * k, 2 * k], axis=1))


def test_slice():
    motion = ramp(10)
    part = slice_motion(motion, 2, 5)
    np.testing.assert_array_equal(part.channels, motion.channels[2:5])
    assert (part.name, part.meta, part.frame_time) == ("two", {"source": "test"}, 0.1)
    np.testing.assert_array_equal(slice_motion(motion, -3).channels, motion.channels[7:])
    assert slice_motion(motion, 4, 4).frame_count == 0
    part.channels[0, 0] = 99  # a copy, not a view of the original
    assert motion.channels[2, 0] == 2
    with pytest.raises(TypeError, match="whole frame index"):
        slice_motion(motion, 1.5, 3)


def test_concatenate():
    a, b = ramp(4), ramp(6)
    joined = concatenate([a, b])
    np.testing.assert_array_equal(joined.channels, np.concatenate([a.channels, b.channels]))
    assert joined.frame_count == 10 and joined.frame_time == a.frame_time
    assert concatenate([a]).frame_count == 4


def test_concatenate_refuses_different_layouts():
    a = ramp(3)
    renamed = Motion(Skeleton(("root", "other"), a.skeleton.parents, a.skeleton.offsets, a.skeleton.channels),
                     0.1, a.channels, name="renamed")
    with pytest.raises(ValueError, match=r"motion 1 \(renamed\) has a different skeleton layout: "
                                         r"joint 1 is 'other' instead of 'child'"):
        concatenate([a, renamed])
    rechanneled = Motion(Skeleton(a.skeleton.names, a.skeleton.parents, a.skeleton.offsets,
                                  (a.skeleton.channels[0], ("Xrotation", "Yrotation"))), 0.1, a.channels)
    with pytest.raises(ValueError, match="joint 'child' has channels Xrotation Yrotation instead of "
                                         "Yrotation Xrotation"):
        concatenate([a, rechanneled])
    single = Motion(Skeleton(("root",), [-1], np.zeros((1, 3)), (a.skeleton.channels[0],)), 0.1, a.channels[:, :6])
    with pytest.raises(ValueError, match="1 joints instead of 2"):
        concatenate([a, single])
    with pytest.raises(ValueError, match="frame time 0.05 s, motion 0 has 0.1 s"):
        concatenate([a, a.with_channels(a.channels, frame_time=0.05)])
    with pytest.raises(ValueError, match="at least one motion"):
        concatenate([])


def test_sample_at_whole_frames_reproduces_the_pose():
    motion = ramp(6)
    rotations, translations = sample_pose(motion, np.arange(6.0))
    assert rotation_error(rotations, motion.rotations) < 1e-12
    np.testing.assert_allclose(translations, motion.translations, atol=1e-12)
    again = sample(motion, np.arange(6.0))
    np.testing.assert_allclose(again.channels, motion.channels, atol=1e-9)
    assert (again.name, again.meta, again.frame_time) == ("two", {"source": "test"}, 0.1)


def test_sample_between_frames_lerps_and_slerps():
    motion = two_joint_motion([[0, 0, 0, 10, 0, 0, 20, 0], [4, 2, -6, 50, 0, 0, 60, 0]])
    halfway = sample(motion, np.array([0.5, 0.25]))
    # Translations lerp; single-axis rotations slerp to the angle in between.
    np.testing.assert_allclose(halfway.channels[0], [2, 1, -3, 30, 0, 0, 40, 0], atol=1e-9)
    np.testing.assert_allclose(halfway.channels[1], [1, 0.5, -1.5, 20, 0, 0, 30, 0], atol=1e-9)


def test_slerp_takes_the_short_way_across_180_degrees():
    # 170 -> -170 degrees about Z is a 20 degree turn through 180, not 340 degrees back through 0.
    motion = two_joint_motion([[0, 0, 0, 170, 0, 0, 0, 0], [0, 0, 0, -170, 0, 0, 0, 0]])
    rotations, _ = sample_pose(motion, np.array([0.5]))
    assert rotation_error(rotations[:, 0], Rotation.from_euler("Z", [180], degrees=True).as_quat()) < 1e-12
    # Quaternions from the Euler channels at 179 and -179 degrees lie in opposite hemispheres.
    motion = two_joint_motion([[0, 0, 0, 179, 0, 0, 0, 0], [0, 0, 0, -179, 0, 0, 0, 0]])
    assert np.dot(motion.rotations[0, 0], motion.rotations[1, 0]) < 0
    rotations, _ = sample_pose(motion, np.array([0.25]))
    assert rotation_error(rotations[:, 0], Rotation.from_euler("Z", [179.5], degrees=True).as_quat()) < 1e-12


def test_slerp_matches_scipy():
    keys = Rotation.random(40, random_state=7)
    quats = keys.as_quat() * np.where(np.arange(40) % 3 == 0, -1.0, 1.0)[:, None]
    times = np.random.default_rng(8).uniform(0, 39, 300)
    before = np.minimum(np.floor(times).astype(int), 38)
    ours = slerp(quats[before], quats[before + 1], times - before)
    reference = Slerp(np.arange(40), keys)(times).as_quat()
    assert rotation_error(ours, reference) < 1e-9
    np.testing.assert_allclose(np.linalg.norm(ours, axis=1), 1.0)
    same = slerp(quats[:5], quats[:5], np.full(5, 0.3))  # identical ends: no division by zero
    assert rotation_error(same, quats[:5]) < 1e-12


def test_sample_rejects_bad_times():
    motion = ramp(5)
    with pytest.raises(ValueError, match="times run from -1 to 2 but the motion has frames 0 to 4"):
        sample(motion, np.array([-1.0, 2.0]))
    with pytest.raises(ValueError, match="not"):
        sample(motion, np.array([1.0, np.nan]))
    with pytest.raises(ValueError, match="1-D"):
        sample(motion, np.zeros((2, 2)))
    with pytest.raises(ValueError, match="no frames"):
        sample(slice_motion(motion, 0, 0), np.array([0.0]))
    single = slice_motion(motion, 0, 1)
    np.testing.assert_allclose(sample(single, np.zeros(3)).channels, np.repeat(single.channels, 3, axis=0))


def test_resample_up_and_down():
    motion = ramp(31)  # 3 seconds at 10 fps
    fast = resample(motion, 40)
    assert fast.frame_count == 121 and fast.frame_time == pytest.approx(1 / 40)
    assert (fast.frame_count - 1) * fast.frame_time == pytest.approx((motion.frame_count - 1) * motion.frame_time)
    assert rotation_error(fast.rotations[::4], motion.rotations) < 1e-9
    np.testing.assert_allclose(fast.translations[::4], motion.translations, atol=1e-9)
    np.testing.assert_allclose(fast.translations[1:4, 0, 0], [0.25, 0.5, 0.75], atol=1e-12)
    slow = resample(fast, 10)
    assert slow.frame_count == 31
    np.testing.assert_allclose(slow.channels, motion.channels, atol=1e-9)
    odd = resample(motion, 15)
    assert odd.frame_count == 46
    np.testing.assert_allclose(odd.translations[:, 0, 0], np.arange(46) * 10 / 15, atol=1e-9)
    with pytest.raises(ValueError, match="fps must be a positive number"):
        resample(motion, 0)


def test_resampled_real_clip_keeps_its_poses(bandai_walks):
    motion = read_bvh(bandai_walks[0])
    doubled = resample(motion, 60)
    assert doubled.frame_count == 2 * motion.frame_count - 1
    # 'Frame Time: 0.0333333' is not exactly 1/30 s, so the 60 fps frames drift from the old
    # ones by up to (F - 1) * 1e-6 frames: tiny, but not zero.
    assert rotation_error(doubled.rotations[::2], motion.rotations) < 1e-3
    exact = resample(motion.with_channels(motion.channels, frame_time=1 / 30), 60)
    assert rotation_error(exact.rotations[::2], motion.rotations) < 1e-9
    back = resample(exact, 30)
    assert rotation_error(back.rotations, motion.rotations) < 1e-9
    np.testing.assert_allclose(back.translations, motion.translations, atol=1e-9)
    # In-between frames: every joint's global position lies close to the mean of its neighbours.
    positions = global_pose(doubled).positions
    middle = positions[1:-1:2]
    around = 0.5 * (positions[0:-2:2] + positions[2::2])
    assert np.abs(middle - around).max() < 5.0  # centimetres, in 1/60 s
    # Channels of the resampled clip are continuous: no 360-degree flips appear.
    assert np.abs(np.diff(doubled.channels, axis=0)).max() < np.abs(np.diff(motion.channels, axis=0)).max()
