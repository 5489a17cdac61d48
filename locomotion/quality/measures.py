"""How natural a loop cycle looks: pops, arm-leg opposition, head steadiness, joint ranges, hinges.

These are the checks an animator makes on a re-timed walk (DESIGN.md, "Judging
naturalness"), measured on a loop cycle (the wrap frame included) so that input,
timing sources and output are judged the same way. Angles are in degrees, ratios are
unitless; nothing depends on units or fps.

Hinge bend is measured locally: in the parent's frame the upper bone runs along the
hinge joint's offset and the lower bone along its rotated child offset; the bend is
their angle, signed about the hinge axis found on the reference clip, so a negative
bend is a joint bent backwards.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np

from locomotion.core.kinematics import Pose, joints_below, root_relative
from locomotion.core.quat import continuous, mean_rotation, relative_rotvec
from locomotion.gait.cycle import Cycle, looped_track, repeated_pose
from locomotion.gait.joints import (
    HINGE_SLACK_DEG,
    Hinge,
    arm_leg_correlation,
    find_hinges,
    head_range_deg,
    signed_bend,
    walking_direction,
)
from locomotion.gait.rig import BodyMeasures, Rig, upper_pairs

RANGE_MARGIN_DEG = 3.0   # a joint may leave the range seen in input and sources by this much


@dataclass(frozen=True)
class Reference:
    """What an output is judged against: hinge axes and, per upper-body joint, the rotation-vector range
    (lo, hi) (3,) each, radians, about the input's mean rotation, over input and sources."""

    hinges: tuple[Hinge, ...]
    means: dict[int, np.ndarray]
    ranges: dict[int, tuple[np.ndarray, np.ndarray]]


def make_reference(input_cycle: Cycle, input_rig: Rig, source_cycles: list[Cycle]) -> Reference:
    """Hinge axes from the input, and each upper-body joint's range over the input and same-layout sources."""
    skeleton = input_cycle.motion.skeleton
    joints = sorted({c for _, c in upper_pairs(input_rig, skeleton)})
    rotations = continuous(np.array(input_cycle.motion.rotations), axis=0)
    others = [continuous(np.array(c.motion.rotations), axis=0) for c in source_cycles
              if c.motion.skeleton.same_layout(skeleton)]
    means = {joint: mean_rotation(rotations[:, joint]) for joint in joints}
    # Every joint at once: relative_rotvec is the same arithmetic per rotation, so the same numbers.
    mean_rows = np.array([means[joint] for joint in joints]).reshape(len(joints), 4)
    stacked = np.concatenate([relative_rotvec(r[:, joints], mean_rows) for r in [rotations] + others])
    low, high = stacked.min(axis=0), stacked.max(axis=0)
    ranges = {joint: (low[k], high[k]) for k, joint in enumerate(joints)}
    return Reference(find_hinges(input_cycle.motion, input_rig), means, ranges)


def _looped_pose(cycle: Cycle) -> Pose:
    """Global pose of the cycle plus its wrap frame (N + 1 frames)."""
    pose = cycle.pose
    # The wrap frame is frame 0 of the second copy: move that one frame, not a whole copy.
    wrap = repeated_pose(cycle, Pose(pose.positions[:1], pose.rotations[:1]), 2)
    return Pose(np.concatenate([pose.positions, wrap.positions[1:]]),
                np.concatenate([pose.rotations, wrap.rotations[1:]]))


def frame_moves(pose: Pose, pelvis: int, joints: Sequence[int] | None = None, cyclic: bool = False) -> np.ndarray:
    """(F - 1,) the largest move of a joint relative to the pelvis from each frame of a pose to the next (the
    joints `joints`, default all). `cyclic`: (F,), the last frame to the first included (a loop cycle without
    its wrap frame, whose root-relative pose is read as repeating: the ground transform's turn is left out)."""
    relative = root_relative(pose, pelvis, joints)
    if cyclic:
        relative = np.concatenate([relative, relative[:1]])
    return np.linalg.norm(np.diff(relative, axis=0), axis=-1).max(axis=1)


def pop_ratio(moves: np.ndarray) -> float:
    """Largest frame move over the median one (what a pop check reads)."""
    return float(moves.max() / max(float(np.median(moves)), 1e-12))


def frame_change_ratio(pose: Pose, pelvis: int) -> float:
    """Largest frame-to-frame move over its median (`pop_ratio`): joints relative to the pelvis (`frame_moves`),
    and the pelvis itself."""
    jumps = frame_moves(pose, pelvis)
    pelvis_steps = np.linalg.norm(np.diff(pose.positions[:, pelvis], axis=0), axis=1)
    ratios = [pop_ratio(v) for v in (jumps, pelvis_steps) if v.size]
    return max(ratios) if ratios else 0.0


def cycle_moves(cycle: Cycle, rig: Rig) -> tuple[np.ndarray, np.ndarray]:
    """(N,) per frame of a loop cycle (the last to the wrap included): `frame_moves` of the joints below the
    pelvis (cyclic), and the pelvis's own step (to the wrap frame moved by the ground transform). The transfer's
    pop guard reads these; `frame_change_ratio` reads the same on the looped pose (`_looped_pose`)."""
    positions = cycle.pose.positions
    pelvis = rig["pelvis"]
    moves = frame_moves(cycle.pose, pelvis, joints_below(cycle.motion.skeleton, pelvis), cyclic=True)
    track = looped_track(positions[:, pelvis], cycle.transform, wrap=True)
    return moves, np.linalg.norm(np.diff(track, axis=0), axis=1)


def range_violations(motion, reference: Reference) -> dict:
    """Upper-body joint axes that leave the reference range by more than the margin: count and worst excess."""
    rotations = continuous(np.array(motion.rotations), axis=0)
    margin = np.radians(RANGE_MARGIN_DEG)
    joints = list(reference.ranges)
    if not joints:
        return {"count": 0, "worst_deg": 0.0}
    vectors = relative_rotvec(rotations[:, joints], np.array([reference.means[joint] for joint in joints]))
    low = np.array([reference.ranges[joint][0] for joint in joints])
    high = np.array([reference.ranges[joint][1] for joint in joints])
    excess = np.maximum(np.maximum(low - vectors.min(axis=0), vectors.max(axis=0) - high), 0.0)   # (K, 3)
    bad = excess > margin
    worst = float(np.degrees(excess[bad.any(axis=1)].max(axis=1) - margin).max()) if bad.any() else 0.0
    return {"count": int(bad.sum()), "worst_deg": round(max(worst, 0.0), 3)}


def hinge_violations(motion, hinges: tuple[Hinge, ...]) -> dict:
    """Frames (summed over hinges) bent backwards past the slack, and the worst backward bend in degrees."""
    rotations, translations = np.array(motion.rotations), np.array(motion.translations)
    count, worst = 0, 0.0
    for hinge in hinges:
        bend = signed_bend(rotations, translations, hinge)
        bad = bend < -HINGE_SLACK_DEG
        count += int(bad.sum())
        if bad.any():
            worst = max(worst, float(-bend.min()))
    return {"count": count, "worst_deg": round(worst, 3)}


def measures(name: str, cycle: Cycle, rig: Rig, body: BodyMeasures, reference: Reference | None = None,
             hinges: tuple[Hinge, ...] | None = None) -> dict:
    """The naturalness measures M of one loop cycle (DESIGN.md "Judging naturalness"), JSON-ready."""
    pose = _looped_pose(cycle)
    correlation = arm_leg_correlation(pose, rig, walking_direction(cycle, body))
    hinges = find_hinges(cycle.motion, rig) if hinges is None else hinges
    return {"name": name,
            "max_frame_change_ratio": round(frame_change_ratio(pose, rig["pelvis"]), 4),
            "arm_leg_correlation": {k: None if v is None else round(v, 4) for k, v in correlation.items()},
            "head_orientation_range_deg": round(head_range_deg(pose, rig["head"]), 3),
            "joint_range_violations": (range_violations(cycle.motion, reference) if reference is not None
                                       else {"count": 0, "worst_deg": 0.0}),
            "hinge_violations": hinge_violations(cycle.motion, hinges)}
