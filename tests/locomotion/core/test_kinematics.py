"""Forward kinematics against hand-computed poses, Euler conventions and real clips."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from locomotion import Motion, Skeleton, read_bvh
from locomotion.core.kinematics import end_site_positions, forward_kinematics, global_pose, quat_to_matrix
from locomotion.core.skeleton import euler_to_quat, quat_to_euler


def rx(degrees: float) -> np.ndarray:
    c, s = np.cos(np.deg2rad(degrees)), np.sin(np.deg2rad(degrees))
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def ry(degrees: float) -> np.ndarray:
    c, s = np.cos(np.deg2rad(degrees)), np.sin(np.deg2rad(degrees))
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rz(degrees: float) -> np.ndarray:
    c, s = np.cos(np.deg2rad(degrees)), np.sin(np.deg2rad(degrees))
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


AXIS = {"X": rx, "Y": ry, "Z": rz}


def chain(channels, offsets=((0, 0, 0), (1, 0, 0), (0, 1, 0)), end_site=(0, 0, 2)) -> Skeleton:
    count = len(channels)
    return Skeleton(tuple(f"j{k}" for k in range(count)), np.arange(count) - 1, np.array(offsets[:count], float),
                    tuple(tuple(c) for c in channels), ((count - 1, np.array(end_site, float)),))


def test_three_joint_chain_by_hand():
    skeleton = chain([("Xposition", "Yposition", "Zposition", "Zrotation"), ("Xrotation",), ()])
    motion = Motion(skeleton, 0.1, np.array([[1, 2, 3, 90, 90]], float))
    pose = global_pose(motion)
    # Root at (1, 2, 3) turned 90 degrees about Z: its child offset (1, 0, 0) points along +Y.
    np.testing.assert_allclose(pose.positions[0, 0], [1, 2, 3], atol=1e-12)
    np.testing.assert_allclose(pose.positions[0, 1], [1, 3, 3], atol=1e-12)
    # The child turns 90 degrees about its X: the grandchild's (0, 1, 0) becomes +Z.
    np.testing.assert_allclose(pose.positions[0, 2], [1, 3, 4], atol=1e-12)
    np.testing.assert_allclose(pose.rotations[0, 1], rz(90) @ rx(90), atol=1e-12)
    np.testing.assert_allclose(pose.rotations[0, 2], rz(90) @ rx(90), atol=1e-12)
    # End Site (0, 0, 2) of the grandchild: Rz(90) Rx(90) (0, 0, 2) = (2, 0, 0).
    np.testing.assert_allclose(end_site_positions(motion, pose, 2)[0], [3, 3, 4], atol=1e-12)
    assert end_site_positions(motion, pose, 0) is None


def test_position_channels_replace_the_offset():
    skeleton = chain([("Zrotation",), ("Xposition", "Yposition", "Zposition"), ("Yposition",)])
    motion = Motion(skeleton, 0.1, np.array([[90, 5, 0, 0, 7]], float))
    pose = global_pose(motion)
    np.testing.assert_allclose(pose.positions[0, 0], [0, 0, 0])
    # Child: (5, 0, 0) instead of its OFFSET (1, 0, 0), turned by the root: (0, 5, 0).
    np.testing.assert_allclose(pose.positions[0, 1], [0, 5, 0], atol=1e-12)
    # Grandchild: OFFSET (0, 1, 0) with only Y replaced by 7 -> (0, 7, 0), turned: (-7, 0, 0).
    np.testing.assert_allclose(motion.translations[0, 2], [0, 7, 0])
    np.testing.assert_allclose(pose.positions[0, 2], [-7, 5, 0], atol=1e-12)


@pytest.mark.parametrize("order", ["ZXY", "XYZ", "YZX", "ZYX", "XZY", "YXZ"])
def test_rotation_channels_are_intrinsic_in_listed_order(order):
    angles = {"Z": 30.0, "X": -50.0, "Y": 70.0}
    skeleton = chain([tuple(f"{a}rotation" for a in order)])
    motion = Motion(skeleton, 0.1, np.array([[angles[a] for a in order]]))
    expected = AXIS[order[0]](angles[order[0]]) @ AXIS[order[1]](angles[order[1]]) @ AXIS[order[2]](angles[order[2]])
    np.testing.assert_allclose(global_pose(motion).rotations[0, 0], expected, atol=1e-12)


def test_zxy_means_rz_rx_ry():
    skeleton = chain([("Zrotation", "Xrotation", "Yrotation"), ()], end_site=(0, 0, 0))
    motion = Motion(skeleton, 0.1, np.array([[90.0, 90.0, 0.0], [0.0, 90.0, 90.0]]))
    pose = global_pose(motion)
    # Frame 0: Rz(90) Rx(90) (1, 0, 0) = Rz(90) (1, 0, 0) = (0, 1, 0).
    np.testing.assert_allclose(pose.positions[0, 1], [0, 1, 0], atol=1e-12)
    # Frame 1: Rx(90) Ry(90) (1, 0, 0) = Rx(90) (0, 0, -1) = (0, 1, 0).
    np.testing.assert_allclose(pose.positions[1, 1], rx(90) @ ry(90) @ [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(pose.positions[1, 1], [0, 1, 0], atol=1e-12)


def test_vectorised_fk_matches_a_frame_by_frame_reference():
    rng = np.random.default_rng(3)
    joints, frames = 9, 2500  # more frames than one block
    parents = np.array([-1, 0, 1, 2, 1, 4, 0, 6, 7])
    skeleton = Skeleton(tuple(f"j{k}" for k in range(joints)), parents, rng.normal(size=(joints, 3)),
                        tuple(("Zrotation", "Yrotation", "Xrotation") for _ in range(joints)))
    rotations = Rotation.random(frames * joints, random_state=4).as_quat().reshape(frames, joints, 4)
    translations = rng.normal(size=(frames, joints, 3))
    pose = forward_kinematics(skeleton, rotations, translations)
    for frame in (0, 1023, 1024, 2499):
        for j in range(joints):
            chain_joints = []
            k = j
            while k >= 0:
                chain_joints.append(k)
                k = parents[k]
            rotation, position = np.eye(3), np.zeros(3)
            for k in reversed(chain_joints):
                position = position + rotation @ translations[frame, k]
                rotation = rotation @ Rotation.from_quat(rotations[frame, k]).as_matrix()
            np.testing.assert_allclose(pose.positions[frame, j], position, atol=1e-10)
            np.testing.assert_allclose(pose.rotations[frame, j], rotation, atol=1e-12)


def test_fk_rejects_wrong_shapes():
    skeleton = chain([("Zrotation",), ()])
    with pytest.raises(ValueError, match="must be"):
        forward_kinematics(skeleton, np.zeros((3, 3, 4)), np.zeros((3, 3, 3)))


def test_quaternion_conversions_match_scipy():
    rng = np.random.default_rng(5)
    quats = Rotation.random(500, random_state=6).as_quat()
    np.testing.assert_allclose(quat_to_matrix(quats), Rotation.from_quat(quats).as_matrix(), atol=1e-14)
    np.testing.assert_allclose(quat_to_matrix(3 * quats.reshape(5, 100, 4))[2, 7],
                               Rotation.from_quat(quats[207]).as_matrix(), atol=1e-14)
    for order in ["ZXY", "XYZ", "YZX", "ZYX", "XZY", "YXZ", "X", "YZ"]:
        angles = rng.uniform(-720, 720, (200, len(order)))
        ours = Rotation.from_quat(euler_to_quat(order, angles))
        assert (ours.inv() * Rotation.from_euler(order, angles, degrees=True)).magnitude().max() < 1e-12
        if len(order) == 3:
            back = quat_to_euler(order, euler_to_quat(order, angles))
            assert (Rotation.from_euler(order, back, degrees=True).inv() * ours).magnitude().max() < 1e-12


def test_quat_to_euler_for_fewer_channels_keeps_the_axis():
    angles = np.linspace(-170, 530, 50)[:, None]
    np.testing.assert_allclose(quat_to_euler("X", euler_to_quat("X", angles)), angles, atol=1e-9)
    two = np.stack([np.linspace(0, 400, 50), np.linspace(-30, 30, 50)], axis=1)
    np.testing.assert_allclose(quat_to_euler("ZY", euler_to_quat("ZY", two)), two, atol=1e-9)


def test_real_clip_stands_on_the_ground(bandai_walks):
    motion = read_bvh(bandai_walks[0])
    pose = global_pose(motion)
    sk = motion.skeleton
    head = pose.positions[:, sk.index("Head")]
    toes = np.stack([pose.positions[:, sk.index(n)] for n in ("Toes_L", "Toes_R")], axis=1)
    assert np.all((head[:, 1] > 130) & (head[:, 1] < 200))  # centimetres, Y up
    assert np.all(toes[..., 1].min(axis=1) < 15)  # one foot near the ground on every frame
    # Bone lengths stay as in the skeleton over every frame.
    for j in range(2, sk.joint_count):
        parent = sk.parents[j]
        lengths = np.linalg.norm(pose.positions[:, j] - pose.positions[:, parent], axis=1)
        np.testing.assert_allclose(lengths, np.linalg.norm(motion.translations[:, j], axis=1), atol=1e-9)


def test_both_legs_in_one_ik_pass_equal_one_leg_after_the_other(shared_data):
    """solve_legs batches the legs' frames; on a real walk it gives the bits of solve_leg called per leg."""
    from locomotion.core.ik import Leg, solve_leg, solve_legs
    from locomotion.gait.rig import find_rig
    motion = read_bvh(shared_data / "bandai" / "walk_normal_001.bvh")
    rig = find_rig(motion.skeleton)
    rotations, translations = np.array(motion.rotations), np.array(motion.translations)
    pose = global_pose(motion)
    rng = np.random.default_rng(3)
    legs = []
    for side in ("left", "right"):
        ankle = rig[f"{side}_ankle"]
        weight = rng.random(motion.frame_count) * (rng.random(motion.frame_count) > 0.4)
        legs.append(Leg(rig[f"{side}_hip"], rig[f"{side}_knee"], ankle,
                        pose.positions[:, ankle] + rng.normal(scale=3.0, size=(motion.frame_count, 3)), weight,
                        pose.rotations[::-1, ankle]))
    one_by_one = rotations
    for leg in legs:
        one_by_one = solve_leg(motion.skeleton, one_by_one, translations, leg.hip, leg.knee, leg.ankle, leg.target,
                               leg.weight, leg.target_rotation)
    together = solve_legs(motion.skeleton, rotations, translations, legs)
    assert np.array_equal(together, one_by_one)
    assert not np.array_equal(together, rotations)   # the targets moved the legs
