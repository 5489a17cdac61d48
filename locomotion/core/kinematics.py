"""Forward kinematics for all frames at once (a loop over joints, never over frames)."""
from __future__ import annotations

import inspect
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from locomotion.core.skeleton import Motion, Skeleton


@dataclass(frozen=True)
class Pose:
    """Global joint transforms: positions (F, J, 3) and rotation matrices (F, J, 3, 3)."""

    positions: np.ndarray
    rotations: np.ndarray


def quat_to_matrix(quaternions: np.ndarray) -> np.ndarray:
    """(..., 4) quaternions (x, y, z, w) to (..., 3, 3) rotation matrices."""
    components = np.moveaxis(np.asarray(quaternions, dtype=np.float64), -1, 0)
    return np.moveaxis(_component_matrices(np.ascontiguousarray(components)), (0, 1), (-2, -1))


# Since scipy 1.16 from_matrix checks each matrix (determinant, Gram matrix) and orthogonalises what is not,
# several times the cost of the conversion; scipy's own `assume_valid` skips that where it exists.
_VALID = {"assume_valid": True} if "assume_valid" in inspect.signature(Rotation.from_matrix).parameters else {}


def rotation_of_matrices(matrices: np.ndarray) -> Rotation:
    """Rotation.from_matrix of (..., 3, 3) matrices that are rotations to rounding (products of rotation
    matrices, as kinematics makes them), without the checks meant for arbitrary matrices."""
    return Rotation.from_matrix(matrices, **_VALID)


def _component_matrices(q: np.ndarray) -> np.ndarray:
    """(4, ...) quaternion components (x, y, z, w) to (3, 3, ...) matrices; need not be unit length."""
    x, y, z, w = q
    scale = 2.0 / np.maximum(x * x + y * y + z * z + w * w, 1e-300)
    sx, sy, sz = x * scale, y * scale, z * scale
    xx, yy, zz = x * sx, y * sy, z * sz
    xy, xz, yz = x * sy, x * sz, y * sz
    wx, wy, wz = w * sx, w * sy, w * sz
    out = np.empty((3, 3) + x.shape)
    out[0, 0] = 1.0 - (yy + zz)
    out[0, 1] = xy - wz
    out[0, 2] = xz + wy
    out[1, 0] = xy + wz
    out[1, 1] = 1.0 - (xx + zz)
    out[1, 2] = yz - wx
    out[2, 0] = xz - wy
    out[2, 1] = yz + wx
    out[2, 2] = 1.0 - (xx + yy)
    return out


_BLOCK_FRAMES = 1024


def ancestors(skeleton: Skeleton, joint: int) -> list[int]:
    """The joint's parent, its parent's parent and so on up to the root: nearest first, the joint itself not
    included (the one ancestor walk: rig roles, the root-motion joint and chain_joints read it)."""
    out = []
    parent = int(skeleton.parents[joint])
    while parent >= 0:
        out.append(parent)
        parent = int(skeleton.parents[parent])
    return out


def chain_joints(skeleton: Skeleton, joints) -> list[int]:
    """The given joints and all their ancestors, in skeleton (parents-first) order."""
    needed = {int(joint) for joint in joints}
    for joint in list(needed):
        needed.update(ancestors(skeleton, joint))
    return sorted(needed)


def joints_below(skeleton: Skeleton, joint: int) -> np.ndarray:
    """Indices of `joint` and every joint below it, ascending (the skeleton lists parents first)."""
    parents = np.asarray(skeleton.parents)
    inside = np.zeros(parents.size, dtype=bool)
    inside[joint] = True
    for k in range(joint + 1, parents.size):
        inside[k] = parents[k] >= 0 and inside[parents[k]]
    return np.flatnonzero(inside)


def root_relative(pose: Pose, pelvis: int, joints=None) -> np.ndarray:
    """(F, J, 3) joint positions relative to the pelvis (only those of `joints`, in their order, when given)."""
    positions = pose.positions if joints is None else pose.positions[:, joints]
    return positions - pose.positions[:, pelvis:pelvis + 1]


def forward_kinematics(skeleton: Skeleton, rotations: np.ndarray, translations: np.ndarray,
                       joints=None) -> Pose:
    """Global positions and rotations from local quaternions (F, J, 4) and translations (F, J, 3).

    With `joints`, only those joints and their ancestors are computed (the same values as a full
    pass); every other joint is NaN.
    """
    rotations = np.asarray(rotations, dtype=np.float64)
    translations = np.asarray(translations, dtype=np.float64)
    frames, joint_count = rotations.shape[:2]
    if (rotations.shape != (frames, skeleton.joint_count, 4)
            or translations.shape != (frames, skeleton.joint_count, 3)):
        raise ValueError(f"rotations {rotations.shape} and translations {translations.shape} must be "
                         f"(frames, {skeleton.joint_count}, 4) and (frames, {skeleton.joint_count}, 3)")
    if joints is None:
        needed = list(range(joint_count))
        positions = np.empty((frames, joint_count, 3))
        matrices = np.empty((frames, joint_count, 3, 3))
    else:
        needed = chain_joints(skeleton, joints)
        positions = np.full((frames, joint_count, 3), np.nan)
        matrices = np.full((frames, joint_count, 3, 3), np.nan)
    slot = {joint: k for k, joint in enumerate(needed)}
    parents = [slot[int(skeleton.parents[j])] if skeleton.parents[j] >= 0 else -1 for j in needed]
    subset = None if joints is None else np.array(needed, dtype=np.int64)
    # Work in blocks of frames laid out component-major, (3, 3, J, block): every operation runs
    # over contiguous frames and the working set stays in cache, several times faster than
    # stacks of 3x3 matrices over the whole clip.
    for start in range(0, frames, _BLOCK_FRAMES):
        stop = min(start + _BLOCK_FRAMES, frames)
        block_rot, block_trans = rotations[start:stop], translations[start:stop]
        if subset is not None:
            block_rot, block_trans = block_rot[:, subset], block_trans[:, subset]
        local = _component_matrices(np.ascontiguousarray(block_rot.transpose(2, 1, 0)))
        offsets = np.ascontiguousarray(block_trans.transpose(2, 1, 0))
        global_rot = np.empty_like(local)
        global_pos = np.empty_like(offsets)
        for j, parent in enumerate(parents):
            if parent < 0:
                global_rot[:, :, j] = local[:, :, j]
                global_pos[:, j] = offsets[:, j]
                continue
            parent_rot = global_rot[:, :, parent]
            np.einsum("ilf,lkf->ikf", parent_rot, local[:, :, j], out=global_rot[:, :, j])
            global_pos[:, j] = global_pos[:, parent] + np.einsum("ilf,lf->if", parent_rot, offsets[:, j])
        if subset is None:
            matrices[start:stop] = global_rot.transpose(3, 2, 0, 1)
            positions[start:stop] = global_pos.transpose(2, 1, 0)
        else:
            matrices[start:stop, subset] = global_rot.transpose(3, 2, 0, 1)
            positions[start:stop, subset] = global_pos.transpose(2, 1, 0)
    return Pose(positions, matrices)


def global_pose(motion: Motion) -> Pose:
    """Forward kinematics of a whole motion."""
    return forward_kinematics(motion.skeleton, motion.rotations, motion.translations)


def end_site_positions(motion: Motion, pose: Pose, joint: int) -> np.ndarray | None:
    """Global (F, 3) position of the End Site of `joint`, or None if it has none."""
    offset = motion.skeleton.end_site_of(joint)
    if offset is None:
        return None
    return pose.positions[:, joint] + pose.rotations[:, joint] @ offset
