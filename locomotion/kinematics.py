"""Forward kinematics for all frames at once (a loop over joints, never over frames)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from .skeleton import Motion, Skeleton


@dataclass(frozen=True)
class Pose:
    """Global joint transforms: positions (F, J, 3) and rotation matrices (F, J, 3, 3)."""

    positions: np.ndarray
    rotations: np.ndarray


def quat_to_matrix(quaternions: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions (x, y, z, w) to (..., 3, 3) rotation matrices."""
    shape = quaternions.shape[:-1]
    return Rotation.from_quat(quaternions.reshape(-1, 4)).as_matrix().reshape(*shape, 3, 3)


def forward_kinematics(skeleton: Skeleton, rotations: np.ndarray, translations: np.ndarray) -> Pose:
    """Global positions and rotations from local quaternions (F, J, 4) and translations (F, J, 3)."""
    local = quat_to_matrix(rotations)
    frames, joints = rotations.shape[:2]
    global_rot = np.empty((frames, joints, 3, 3))
    global_pos = np.empty((frames, joints, 3))
    for j, parent in enumerate(skeleton.parents):
        if parent < 0:
            global_rot[:, j] = local[:, j]
            global_pos[:, j] = translations[:, j]
        else:
            parent_rot = global_rot[:, parent]
            global_rot[:, j] = parent_rot @ local[:, j]
            global_pos[:, j] = global_pos[:, parent] + np.einsum("fij,fj->fi", parent_rot, translations[:, j])
    return Pose(global_pos, global_rot)


def global_pose(motion: Motion) -> Pose:
    """Forward kinematics of a whole motion."""
    return forward_kinematics(motion.skeleton, motion.rotations, motion.translations)


def end_site_positions(motion: Motion, pose: Pose, joint: int) -> np.ndarray | None:
    """Global (F, 3) position of the End Site of `joint`, or None if it has none."""
    offset = motion.skeleton.end_site_of(joint)
    if offset is None:
        return None
    return pose.positions[:, joint] + pose.rotations[:, joint] @ offset
