"""How natural a loop cycle looks: pops, arm-leg opposition, head steadiness, joint ranges, hinges, pelvis
surges, snaps, knees that stay bent, limps.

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
from locomotion.gait.contact import contact_mask, longest_run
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
from locomotion.gait.rig import SIDES, BodyMeasures, Rig, upper_pairs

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


def pelvis_speed(cycle: Cycle, rig: Rig, body: BodyMeasures) -> dict:
    """The pelvis's ground-plane speed over a loop cycle (the step to the wrap frame included): its peak in leg
    lengths per second and its variation (standard deviation over mean), what a surge at every strike raises."""
    track = looped_track(cycle.pose.positions[:, rig["pelvis"]], cycle.transform, wrap=True)
    speed = np.linalg.norm(np.diff(body.horizontal(track), axis=0), axis=1) * cycle.motion.fps / body.leg_length
    mean = float(speed.mean())
    return {"peak": round(float(speed.max()), 4), "variation": round(float(speed.std()) / max(mean, 1e-12), 4)}


def angular_acceleration(bend: np.ndarray, fps: float) -> np.ndarray:
    """(N,) the cyclic second difference of a hinge's bend (N,) in degrees, in degrees/s²."""
    return (np.roll(bend, -1) - 2.0 * bend + np.roll(bend, 1)) * fps * fps


def hinge_measures(cycle: Cycle, hinges: tuple[Hinge, ...], down: dict[str, np.ndarray] | None = None) -> dict:
    """Per hinge kind, the largest angular acceleration (degrees/s², cyclic: the loop seam is inside), what a
    one-frame snap raises; per knee, its straightest bend in degrees while its foot is down (`down`: side ->
    (N,) contact mask; the whole cycle where none is given), what a stance knee that never straightens
    raises (over the whole cycle, a knee straight only at the strike would pass)."""
    rotations, translations = np.array(cycle.motion.rotations), np.array(cycle.motion.translations)
    fps = cycle.motion.fps
    largest = {"knee": 0.0, "elbow": 0.0}
    straightest = {}
    for hinge in hinges:
        bend = signed_bend(rotations, translations, hinge)
        if bend.size >= 3:
            acceleration = angular_acceleration(bend, fps)
            kind = hinge.name.split("_")[-1]
            largest[kind] = max(largest.get(kind, 0.0), float(np.abs(acceleration).max()))
        if hinge.name.endswith("_knee"):
            side = hinge.name.split("_")[0]
            mask = (down or {}).get(side)
            stance = bend[mask] if mask is not None and mask.any() else bend
            straightest[side] = round(float(stance.min()), 3)
    return {"largest_angular_acceleration": {k: round(v, 1) for k, v in largest.items()},
            "straightest_knee_deg": straightest}


def contact_masks(cycle: Cycle, rig: Rig, body: BodyMeasures) -> dict[str, np.ndarray | None]:
    """Per foot, (N,) where it is down on the loop cycle (contact.py's rule: ankle or toe low and slow)."""
    positions = cycle.pose.positions
    masks: dict[str, np.ndarray | None] = {}
    for side in SIDES:
        ankle, toe = rig.joints.get(f"{side}_ankle"), rig.joints.get(f"{side}_toe")
        toe_track = None if ankle is None else positions[:, toe if toe is not None else ankle]
        masks[side] = None if ankle is None else contact_mask(positions[:, ankle], toe_track, body, cycle.motion.fps)
    return masks


def stance_shares(masks: dict[str, np.ndarray | None]) -> dict[str, float | None]:
    """Per foot, the share of the loop cycle its longest contact span (`contact_masks`) takes; None where the
    foot has no clear contact span."""
    shares: dict[str, float | None] = {}
    for side, mask in masks.items():
        span = None if mask is None else longest_run(mask)
        shares[side] = None if span is None else round(span.length / mask.size, 4)
    return shares


def arm_swings(pose: Pose, rig: Rig, body: BodyMeasures, forward: np.ndarray) -> dict[str, float | None]:
    """Per arm, the wrist's forward swing about the pelvis (peak to peak) in leg lengths."""
    pelvis = pose.positions[:, rig["pelvis"]]
    out: dict[str, float | None] = {}
    for side in SIDES:
        wrist = rig.joints.get(f"{side}_hand")
        out[side] = None if wrist is None else round(float(np.ptp((pose.positions[:, wrist] - pelvis) @ forward))
                                                     / body.leg_length, 4)
    return out


def measures(name: str, cycle: Cycle, rig: Rig, body: BodyMeasures, reference: Reference | None = None,
             hinges: tuple[Hinge, ...] | None = None) -> dict:
    """The naturalness measures M of one loop cycle (DESIGN.md "Judging naturalness"), JSON-ready."""
    pose = _looped_pose(cycle)
    forward = walking_direction(cycle, body)
    correlation = arm_leg_correlation(pose, rig, forward)
    hinges = find_hinges(cycle.motion, rig) if hinges is None else hinges
    down = contact_masks(cycle, rig, body)
    shares = stance_shares(down)
    return {"name": name,
            "max_frame_change_ratio": round(frame_change_ratio(pose, rig["pelvis"]), 4),
            "arm_leg_correlation": {k: None if v is None else round(v, 4) for k, v in correlation.items()},
            "arm_swing": arm_swings(pose, rig, body, forward),
            "head_orientation_range_deg": round(head_range_deg(pose, rig["head"]), 3),
            "joint_range_violations": (range_violations(cycle.motion, reference) if reference is not None
                                       else {"count": 0, "worst_deg": 0.0}),
            "hinge_violations": hinge_violations(cycle.motion, hinges),
            "pelvis_speed": pelvis_speed(cycle, rig, body),
            **hinge_measures(cycle, hinges, {k: v for k, v in down.items() if v is not None}),
            "stance_share": shares,
            "limp": (None if None in shares.values() else round(abs(shares["left"] - shares["right"]), 4))}
