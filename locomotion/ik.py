"""Analytic two-bone IK on hip-knee-ankle, vectorised over frames, for foot locking."""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from .kinematics import forward_kinematics, rotation_of_matrices
from .skeleton import Skeleton


def _normalise(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(F, 3, 3) minimal rotations taking directions a to b, each (F, 3)."""
    a, b = _normalise(a), _normalise(b)
    axis = np.cross(a, b)
    sin = np.linalg.norm(axis, axis=-1)
    angle = np.arctan2(sin, np.sum(a * b, axis=-1))
    axis = axis / np.maximum(sin, 1e-12)[:, None]
    return Rotation.from_rotvec(axis * angle[:, None]).as_matrix()


def _slerp_matrices(a: np.ndarray, b: np.ndarray, weight: np.ndarray) -> np.ndarray:
    delta = rotation_of_matrices(np.swapaxes(a, -1, -2) @ b).as_rotvec()
    return a @ Rotation.from_rotvec(delta * weight[:, None]).as_matrix()


def solve_leg(skeleton: Skeleton, rotations: np.ndarray, translations: np.ndarray, hip: int, knee: int, ankle: int,
              target: np.ndarray, weight: np.ndarray, target_rotation: np.ndarray | None = None) -> np.ndarray:
    """New local rotations (F, J, 4) moving the ankle toward `target` (F, 3) by `weight` (F,) in [0, 1].

    The knee bends in its current plane (law of cosines), the hip swings the leg onto
    the target, and the ankle keeps its global orientation (or turns toward
    `target_rotation` (F, 3, 3) by the same weight) so the foot stays level.
    """
    weight = np.clip(np.asarray(weight, dtype=np.float64), 0.0, 1.0)
    active = weight > 0
    out = np.array(rotations, copy=True)
    if not active.any():
        return out
    # Every step is per frame: work on the frames that move only, and on the leg's chain only.
    frames = np.flatnonzero(active)
    pose = forward_kinematics(skeleton, np.asarray(rotations)[frames], np.asarray(translations)[frames],
                              joints=[hip, knee, ankle])
    g_rot, g_pos = pose.rotations, pose.positions
    weight = weight[frames]
    target = np.asarray(target)[frames]
    if target_rotation is not None:
        target_rotation = np.asarray(target_rotation)[frames]
    hip_pos, knee_pos, ankle_pos = g_pos[:, hip], g_pos[:, knee], g_pos[:, ankle]
    goal = ankle_pos + (target - ankle_pos) * weight[:, None]
    thigh = np.linalg.norm(knee_pos - hip_pos, axis=-1)
    shin = np.linalg.norm(ankle_pos - knee_pos, axis=-1)
    reach = np.clip(np.linalg.norm(goal - hip_pos, axis=-1), np.abs(thigh - shin) * 1.0001 + 1e-9,
                    (thigh + shin) * 0.9999)
    upper, lower = knee_pos - hip_pos, ankle_pos - knee_pos
    current = np.arccos(np.clip(np.sum(_normalise(-upper) * _normalise(lower), axis=-1), -1.0, 1.0))
    wanted = np.arccos(np.clip((thigh ** 2 + shin ** 2 - reach ** 2) / (2 * thigh * shin), -1.0, 1.0))
    bend_axis = np.cross(upper, lower)
    straight = np.linalg.norm(bend_axis, axis=-1) < 1e-6 * thigh * shin
    # A straight leg has no bend plane: bend about the knee's own first local axis.
    bend_axis[straight] = g_rot[straight, knee][:, :, 0]
    bend = Rotation.from_rotvec(_normalise(bend_axis) * (current - wanted)[:, None]).as_matrix()
    new_ankle = knee_pos + np.einsum("fij,fj->fi", bend, lower)
    swing = _rotation_between(new_ankle - hip_pos, goal - hip_pos)

    hip_parent = skeleton.parents[hip]
    parent_rot = g_rot[:, hip_parent] if hip_parent >= 0 else np.broadcast_to(np.eye(3), g_rot[:, hip].shape)
    hip_local = np.swapaxes(parent_rot, -1, -2) @ swing @ g_rot[:, hip]
    knee_parent_rot = g_rot[:, skeleton.parents[knee]]
    knee_local = np.swapaxes(knee_parent_rot, -1, -2) @ bend @ g_rot[:, knee]
    ankle_goal = g_rot[:, ankle] if target_rotation is None else _slerp_matrices(g_rot[:, ankle], target_rotation, weight)
    ankle_parent_new = swing @ bend @ g_rot[:, skeleton.parents[ankle]]
    ankle_local = np.swapaxes(ankle_parent_new, -1, -2) @ ankle_goal
    # One conversion for the three joints: per call, scipy's overhead outweighs the few frames' work.
    local = np.stack([hip_local, knee_local, ankle_local], axis=1)
    out[frames[:, None], np.array([hip, knee, ankle])] = rotation_of_matrices(local).as_quat()
    return out
