"""Analytic two-bone IK on hip-knee-ankle, vectorised over frames, for foot locking."""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
from scipy.ndimage import gaussian_filter1d, maximum_filter1d
from scipy.spatial.transform import Rotation

from locomotion.core.kinematics import chain_joints, forward_kinematics, rotation_of_matrices
from locomotion.core.skeleton import Skeleton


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
    return solve_legs(skeleton, rotations, translations, [Leg(hip, knee, ankle, target, weight, target_rotation)])


@dataclass(frozen=True)
class Leg:
    """One solve_leg request: the chain's joints, the ankle target (F, 3), weights (F,), optional orientations."""

    hip: int
    knee: int
    ankle: int
    target: np.ndarray
    weight: np.ndarray
    target_rotation: np.ndarray | None = None


def solve_legs(skeleton: Skeleton, rotations: np.ndarray, translations: np.ndarray, legs: Sequence[Leg]) -> np.ndarray:
    """solve_leg for several legs with disjoint chains (left and right) in one pass: the same rotations as one
    call per leg, since neither leg's chain holds the other's joints, with the per-call overhead paid once."""
    out = np.array(rotations, copy=True)
    weights = [np.clip(np.asarray(leg.weight, dtype=np.float64), 0.0, 1.0) for leg in legs]
    chosen = [(leg, w, np.flatnonzero(w > 0)) for leg, w in zip(legs, weights)]
    chosen = [(leg, w, frames) for leg, w, frames in chosen if frames.size]
    if not chosen:
        return out
    if any((leg.target_rotation is None) != (chosen[0][0].target_rotation is None) for leg, _, _ in chosen):
        raise ValueError("give target rotations for every leg or for none")
    moved = [{leg.hip, leg.knee, leg.ankle} for leg, _, _ in chosen]
    if any(moved[a] & set(chain_joints(skeleton, [leg.ankle])) for b, (leg, _, _) in enumerate(chosen)
           for a in range(len(chosen)) if a != b):
        # One leg's joints above another's ankle (no real rig): solve them one after the other.
        for leg, _, _ in chosen:
            out = solve_legs(skeleton, out, translations, [leg])
        return out
    # Every step is per frame: work on the frames that move only, and on the legs' chains only; the legs'
    # frames are stacked into one batch. The chains' pose is read on every frame: each knee's usual bend
    # axis comes from the whole clip.
    pose = forward_kinematics(skeleton, np.asarray(rotations), np.asarray(translations),
                              joints=[j for leg, _, _ in chosen for j in (leg.hip, leg.knee, leg.ankle)])
    rows = [frames for _, _, frames in chosen]

    def stacked(select) -> np.ndarray:
        return np.concatenate([select(leg, row) for (leg, _, _), row in zip(chosen, rows)])

    roles = ("hip", "knee", "ankle")
    g_pos = {role: stacked(lambda leg, row: pose.positions[row, getattr(leg, role)]) for role in roles}
    g_rot = {role: stacked(lambda leg, row: pose.rotations[row, getattr(leg, role)]) for role in roles}
    parent_rot = {role: stacked(lambda leg, row: _parent_rotation(skeleton, pose.rotations, row, getattr(leg, role)))
                  for role in roles}
    weight = np.concatenate([w[frames] for _, w, frames in chosen])
    target = np.concatenate([np.asarray(leg.target)[frames] for leg, _, frames in chosen])
    target_rotation = (None if chosen[0][0].target_rotation is None else
                       np.concatenate([np.asarray(leg.target_rotation)[frames] for leg, _, frames in chosen]))
    hinge = np.concatenate([np.broadcast_to(_hinge_axis(*(pose.positions[:, j] for j in (leg.hip, leg.knee, leg.ankle)),
                                                        pose.rotations[:, leg.hip]), (row.size, 3))
                            for (leg, _, _), row in zip(chosen, rows)])
    local = _leg_locals(g_pos["hip"], g_pos["knee"], g_pos["ankle"], g_rot, parent_rot, target, weight,
                        target_rotation, hinge)
    quaternions = rotation_of_matrices(local).as_quat()   # one conversion for every joint of every leg
    offset = 0
    for leg, _, frames in chosen:
        out[frames[:, None], np.array([leg.hip, leg.knee, leg.ankle])] = quaternions[offset:offset + frames.size]
        offset += frames.size
    return out


def _parent_rotation(skeleton: Skeleton, rotations: np.ndarray, rows: np.ndarray, joint: int) -> np.ndarray:
    """(R, 3, 3) global rotation of the joint's parent on the given rows of (F, J, 3, 3) (identity for a root)."""
    parent = skeleton.parents[joint]
    return rotations[rows, parent] if parent >= 0 else np.broadcast_to(np.eye(3), (rows.size, 3, 3))


def _hinge_axis(hip: np.ndarray, knee: np.ndarray, ankle: np.ndarray, hip_rotation: np.ndarray) -> np.ndarray:
    """(3,) the knee's bend axis in the thigh's frame: cross(thigh, shin) over the frames (F, 3 each; hip global
    rotations (F, 3, 3)), the more bent frames counting more; zeros if the knee never bends."""
    cross = np.cross(knee - hip, ankle - knee)
    total = np.einsum("fji,fj->i", hip_rotation, cross)   # R^T cross, summed
    size = np.linalg.norm(total)
    return total / size if size > 1e-12 else np.zeros(3)


def _leg_locals(hip_pos: np.ndarray, knee_pos: np.ndarray, ankle_pos: np.ndarray, g_rot: dict, parent_rot: dict,
                target: np.ndarray, weight: np.ndarray, target_rotation: np.ndarray | None,
                hinge: np.ndarray) -> np.ndarray:
    """(F, 3, 3, 3) new local rotation matrices of hip, knee and ankle, per frame (the law of cosines step).

    The knee bends about `hinge` (F, 3), its usual axis in the thigh's frame, and its signed flexion is measured
    about it: a straight or slightly overstretched knee bends forward, never backward."""
    goal = ankle_pos + (target - ankle_pos) * weight[:, None]
    thigh = np.linalg.norm(knee_pos - hip_pos, axis=-1)
    shin = np.linalg.norm(ankle_pos - knee_pos, axis=-1)
    reach = np.clip(np.linalg.norm(goal - hip_pos, axis=-1), np.abs(thigh - shin) * 1.0001 + 1e-9,
                    (thigh + shin) * 0.9999)
    upper, lower = knee_pos - hip_pos, ankle_pos - knee_pos
    wanted = np.pi - np.arccos(np.clip((thigh ** 2 + shin ** 2 - reach ** 2) / (2 * thigh * shin), -1.0, 1.0))
    bend_axis = np.einsum("fij,fj->fi", g_rot["hip"], hinge)
    never_bent = ~np.any(hinge, axis=-1)
    # A knee that never bends has no usual axis: its bend plane now, or its own first local axis if straight.
    bend_axis[never_bent] = np.cross(upper, lower)[never_bent]
    straight = np.linalg.norm(bend_axis, axis=-1) < 1e-6 * thigh * shin
    bend_axis[straight] = g_rot["knee"][straight][:, :, 0]
    bend_axis = _normalise(bend_axis)
    # The shin's part across the axis: the knee's flexion is the angle from the thigh to it, signed about the axis.
    across = lower - np.sum(lower * bend_axis, axis=-1)[:, None] * bend_axis
    flexion = np.arctan2(np.sum(np.cross(upper, across) * bend_axis, axis=-1), np.sum(upper * across, axis=-1))
    bend = Rotation.from_rotvec(bend_axis * (wanted - flexion)[:, None]).as_matrix()
    new_ankle = knee_pos + np.einsum("fij,fj->fi", bend, lower)
    swing = _rotation_between(new_ankle - hip_pos, goal - hip_pos)

    hip_local = np.swapaxes(parent_rot["hip"], -1, -2) @ swing @ g_rot["hip"]
    knee_local = np.swapaxes(parent_rot["knee"], -1, -2) @ bend @ g_rot["knee"]
    ankle_goal = g_rot["ankle"] if target_rotation is None else _slerp_matrices(g_rot["ankle"], target_rotation, weight)
    ankle_parent_new = swing @ bend @ parent_rot["ankle"]
    ankle_local = np.swapaxes(ankle_parent_new, -1, -2) @ ankle_goal
    return np.stack([hip_local, knee_local, ankle_local], axis=1)


def toe_pivot(hip: np.ndarray, ankle_goal: np.ndarray, toe_goal: np.ndarray, reach: np.ndarray,
              ankle_rotation: np.ndarray, weight: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Ankle goals (F, 3) and global ankle orientations (F, 3, 3) that keep a held toe where the leg cannot reach
    its ankle goal: the ankle moves onto the point of the circle it can take around the toe that the hip reaches
    (`reach` (F,) from the hip), on the side of its goal, and the foot turns with it (the heel lifts, as in
    push off). Frames within reach keep their goal and orientation. `weight` (F,) in [0, 1]: how far each
    frame's goal goes from its own toward the pivoted one (so a pivot eases out as the toe lifts)."""
    foot = np.linalg.norm(toe_goal - ankle_goal, axis=-1)
    to_hip = hip - toe_goal
    distance = np.maximum(np.linalg.norm(to_hip, axis=-1), 1e-12)
    along = to_hip / distance[:, None]
    far = np.linalg.norm(hip - ankle_goal, axis=-1) > reach
    # Spheres |A - toe| = foot and |A - hip| = reach meet on a circle; its point in the plane of hip, toe and goal.
    a = np.clip((distance ** 2 + foot ** 2 - reach ** 2) / (2.0 * distance), -foot, foot)
    across = (ankle_goal - toe_goal) - np.sum((ankle_goal - toe_goal) * along, axis=-1)[:, None] * along
    across = _normalise(across)
    pivoted = toe_goal + a[:, None] * along + np.sqrt(np.maximum(foot ** 2 - a ** 2, 0.0))[:, None] * across
    goal = np.where(far[:, None], pivoted, ankle_goal)
    if weight is not None:
        goal = ankle_goal + np.asarray(weight, dtype=float)[:, None] * (goal - ankle_goal)
        far &= np.asarray(weight) > 0
    turn = np.broadcast_to(np.eye(3), (goal.shape[0], 3, 3)).copy()
    if far.any():
        turn[far] = _rotation_between(toe_goal[far] - ankle_goal[far], toe_goal[far] - goal[far])
    return goal, turn @ ankle_rotation


def pelvis_drop(hips: np.ndarray, goals: np.ndarray, reach: np.ndarray, up: np.ndarray, largest: float,
                width: int) -> np.ndarray:
    """(F,) how far to lower the pelvis (cyclic frames) so each leg reaches its ankle goal: hips and goals
    (L, F, 3) per leg, reach (L, F); at most `largest`, grown over `width` frames either side and eased so the
    body sinks and rises smoothly."""
    relative = hips - goals
    vertical = relative @ up
    across = np.linalg.norm(relative - vertical[..., None] * up, axis=-1)
    # Lowering by d leaves the horizontal gap and shortens the vertical one: sqrt(across^2 + (vertical - d)^2) = reach.
    standing = np.sqrt(np.maximum(reach ** 2 - across ** 2, 0.0))
    need = np.clip(vertical - standing, 0.0, largest).max(axis=0)
    if not need.any():
        return need
    grown = maximum_filter1d(need, size=2 * width + 1, mode="wrap")
    return np.minimum(gaussian_filter1d(grown, sigma=max(width / 2.0, 0.5), mode="wrap"), largest)
