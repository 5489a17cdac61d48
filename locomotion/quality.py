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

import numpy as np
from scipy.spatial.transform import Rotation

from .cycle import Cycle, repeated_pose
from .kinematics import Pose
from .quat import continuous, multiply
from .rig import SIDES, BodyMeasures, Rig
from .succession import mean_rotation, upper_pairs
from .warp import pop_ratio

RANGE_MARGIN_DEG = 3.0   # a joint may leave the range seen in input and sources by this much
HINGE_SLACK_DEG = 1.0    # a hinge counts as reversed when bent backwards by more than this


@dataclass(frozen=True)
class Hinge:
    """One hinge joint: its index, the child whose offset is the lower bone, and its axis (3,) in the parent frame."""

    name: str
    joint: int
    child: int
    axis: np.ndarray


@dataclass(frozen=True)
class Reference:
    """What an output is judged against: hinge axes and, per upper-body joint, the rotation-vector range
    (lo, hi) (3,) each, radians, about the input's mean rotation, over input and sources."""

    hinges: tuple[Hinge, ...]
    means: dict[int, np.ndarray]
    ranges: dict[int, tuple[np.ndarray, np.ndarray]]


def relative_rotvec(quaternions: np.ndarray, mean: np.ndarray) -> np.ndarray:
    """(N, ..., 3) rotation vectors of (N, ..., 4) rotations relative to the rotation(s) `mean` ((4,), or (..., 4)
    one per column: several joints at once)."""
    conjugate = np.asarray(mean) * np.array([-1.0, -1.0, -1.0, 1.0])
    relative = multiply(np.broadcast_to(conjugate, quaternions.shape), quaternions)
    relative = relative * np.where(relative[..., 3:] < 0, -1.0, 1.0)
    sine = np.linalg.norm(relative[..., :3], axis=-1)
    angle = 2.0 * np.arctan2(sine, relative[..., 3])
    # angle / sin(angle / 2) -> 2 as the rotation vanishes
    factor = np.where(sine > 1e-12, angle / np.maximum(sine, 1e-12), 2.0)
    return relative[..., :3] * factor[..., None]


def _hinge_chain(rig: Rig, side: str) -> list[tuple[str, str, str]]:
    return [(f"{side}_elbow", f"{side}_forearm", f"{side}_hand"), (f"{side}_knee", f"{side}_knee", f"{side}_ankle")]


def bend_vectors(rotations: np.ndarray, translations: np.ndarray, joint: int, child: int) -> tuple[np.ndarray, np.ndarray]:
    """Upper bone (F, 3) and lower bone (F, 3) directions of a hinge, both in the hinge's parent frame."""
    upper = translations[:, joint]
    lower = Rotation.from_quat(rotations[:, joint]).apply(translations[:, child])
    return upper, lower


def signed_bend(rotations: np.ndarray, translations: np.ndarray, hinge: Hinge) -> np.ndarray:
    """(F,) bend of a hinge in degrees, positive in the reference's bending direction."""
    upper, lower = bend_vectors(rotations, translations, hinge.joint, hinge.child)
    cross = np.cross(upper, lower)
    return np.degrees(np.arctan2(cross @ hinge.axis, np.sum(upper * lower, axis=1)))


def find_hinges(motion, rig: Rig) -> tuple[Hinge, ...]:
    """Elbows and knees of a clip, each with the axis it bends about (the mean bend direction)."""
    rotations, translations = np.array(motion.rotations), np.array(motion.translations)
    hinges = []
    for side in SIDES:
        for name, joint_role, child_role in _hinge_chain(rig, side):
            joint, child = rig.joints.get(joint_role), rig.joints.get(child_role)
            if joint is None or child is None or motion.skeleton.parents[child] != joint:
                continue
            upper, lower = bend_vectors(rotations, translations, joint, child)
            cross = np.cross(upper, lower)
            axis = cross.sum(axis=0)
            if np.linalg.norm(axis) < 1e-9:
                continue
            hinges.append(Hinge(name, joint, child, axis / np.linalg.norm(axis)))
    return tuple(hinges)


def make_reference(input_cycle: Cycle, input_rig: Rig, source_cycles: list[Cycle]) -> Reference:
    """Hinge axes from the input, and each upper-body joint's range over the input and same-layout sources."""
    skeleton = input_cycle.motion.skeleton
    joints = sorted({c for _, c in upper_pairs(input_rig, skeleton.parents)})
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


def frame_change_ratio(pose: Pose, pelvis: int) -> float:
    """Largest frame-to-frame move over its median: joints relative to the pelvis, and the pelvis itself."""
    relative = pose.positions - pose.positions[:, pelvis:pelvis + 1]
    jumps = np.linalg.norm(np.diff(relative, axis=0), axis=-1).max(axis=1)
    pelvis_steps = np.linalg.norm(np.diff(pose.positions[:, pelvis], axis=0), axis=1)
    ratios = [pop_ratio(v) for v in (jumps, pelvis_steps) if v.size]
    return max(ratios) if ratios else 0.0


def walking_direction(cycle: Cycle, body: BodyMeasures) -> np.ndarray:
    """(3,) unit ground-plane direction the cycle travels (the body's forward when it stays in place)."""
    shift = body.horizontal(cycle.displacement)
    size = np.linalg.norm(shift)
    return shift / size if size > 1e-6 * body.leg_length else body.forward


def arm_leg_correlation(pose: Pose, rig: Rig, forward: np.ndarray) -> dict[str, float | None]:
    """Per arm, the correlation of the wrist's forward offset from the pelvis with the opposite ankle's."""
    pelvis = pose.positions[:, rig["pelvis"]]
    out: dict[str, float | None] = {}
    for side, other in zip(SIDES, SIDES[::-1]):
        wrist = rig.joints.get(f"{side}_hand")
        ankle = rig.joints.get(f"{other}_ankle")
        if wrist is None or ankle is None:
            out[side] = None
            continue
        a = (pose.positions[:, wrist] - pelvis) @ forward
        b = (pose.positions[:, ankle] - pelvis) @ forward
        if a.std() < 1e-12 or b.std() < 1e-12:
            out[side] = 0.0
            continue
        out[side] = float(np.corrcoef(a, b)[0, 1])
    return out


def head_range_deg(pose: Pose, head: int) -> float:
    """Largest angle between the head's world orientation and its mean orientation, degrees.

    The mean is the chordal one (the rotation nearest the summed matrices), as for quaternions.
    """
    matrices = pose.rotations[:, head]
    u, _, vt = np.linalg.svd(matrices.sum(axis=0))
    mean = u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt
    cosine = (np.einsum("ij,fij->f", mean, matrices) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0)).max()))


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


POP_LIMIT = 1.5          # output frame change ratio at most this times the larger of input's and sources'
ARM_LIMIT = 0.7          # arm-leg correlation a real walk keeps
HEAD_SLACK_DEG = 3.0     # head range at most the larger of input's and sources' plus this


def quality_warnings(input_m: dict, source_ms: list[dict], output_m: dict) -> list[str]:
    """Plain-words warnings for each naturalness check the output fails against its input and sources."""
    warnings = []
    name = output_m["name"]
    worst_pop = max([input_m["max_frame_change_ratio"]] + [m["max_frame_change_ratio"] for m in source_ms])
    if output_m["max_frame_change_ratio"] > POP_LIMIT * worst_pop:
        warnings.append(f"pop: {name}'s largest frame change is {output_m['max_frame_change_ratio']:.2f}x its median "
                        f"(input and sources at most {worst_pop:.2f}x)")
    for side in SIDES:
        value = output_m["arm_leg_correlation"].get(side)
        given = [input_m["arm_leg_correlation"].get(side)] + [m["arm_leg_correlation"].get(side) for m in source_ms]
        if value is not None and all(g is not None and g >= ARM_LIMIT for g in given) and value < ARM_LIMIT:
            warnings.append(f"arms: the {side} arm's swing correlates {value:.2f} with the opposite leg "
                            f"(input and sources >= {ARM_LIMIT})")
    head = max([input_m["head_orientation_range_deg"]] + [m["head_orientation_range_deg"] for m in source_ms])
    if output_m["head_orientation_range_deg"] > head + HEAD_SLACK_DEG:
        warnings.append(f"head: its world orientation ranges {output_m['head_orientation_range_deg']:.1f} degrees "
                        f"(input and sources at most {head:.1f})")
    hinges = output_m["hinge_violations"]
    allowed = max([input_m["hinge_violations"]["count"]] + [m["hinge_violations"]["count"] for m in source_ms])
    if hinges["count"] > allowed:
        warnings.append(f"hinges: an elbow or knee bends backwards in {hinges['count']} frames, by up to "
                        f"{hinges['worst_deg']:.1f} degrees")
    ranges = output_m["joint_range_violations"]
    if ranges["count"]:
        warnings.append(f"joint ranges: {ranges['count']} joint axes leave the range seen in input and sources by "
                        f"more than {RANGE_MARGIN_DEG:g} degrees (worst {ranges['worst_deg']:.1f})")
    return warnings


def quality_block(input_m: dict, source_ms: list[dict], output_m: dict, phase_factors: dict[str, float],
                  warnings: list[str]) -> dict:
    """The report's `quality` block: measures of input, sources and output, phase factors, warnings."""
    block: dict = {"input": input_m, "sources": source_ms, "output": output_m,
                   "phase_factors": {k: round(float(v), 4) for k, v in phase_factors.items()},
                   "most_compressed": None, "most_stretched": None,
                   "warnings": list(warnings) + quality_warnings(input_m, source_ms, output_m)}
    if phase_factors:
        low = min(phase_factors, key=phase_factors.get)
        high = max(phase_factors, key=phase_factors.get)
        block["most_compressed"] = {"phase": low, "factor": round(float(phase_factors[low]), 4)}
        block["most_stretched"] = {"phase": high, "factor": round(float(phase_factors[high]), 4)}
    return block


def quality_of_transfer(target, sources: list, output_cycle: Cycle, phase_factors: dict[str, float],
                        warnings: list[str]) -> dict:
    """The quality block of a transfer: `target` and `sources` are Analyses, `output_cycle` the re-timed loop."""
    reference = make_reference(target.cycle, target.rig, [a.cycle for a in sources])
    input_m = measures(f"input {target.motion.name}".strip(), target.cycle, target.rig, target.body, reference,
                       reference.hinges)
    source_ms = [measures(f"source {a.motion.name}".strip(), a.cycle, a.rig, a.body) for a in sources]
    output_m = measures(f"output {output_cycle.motion.name}".strip(), output_cycle, target.rig, target.body,
                        reference, reference.hinges)
    return quality_block(input_m, source_ms, output_m, phase_factors, warnings)


def merge_quality(blocks: list[dict]) -> dict:
    """One quality block for several re-timed cycles (a path's segments): the measures of the cycle with the
    most warnings, every cycle's warnings (numbered), and the extreme phase factors over all of them."""
    worst = max(range(len(blocks)), key=lambda k: len(blocks[k]["warnings"]))
    merged = dict(blocks[worst])
    merged["warnings"] = [w if len(blocks) == 1 else f"cycle {k + 1}: {w}"
                          for k, block in enumerate(blocks) for w in block["warnings"]]
    rated = [b for b in blocks if b["most_compressed"] is not None]
    if rated:
        merged["most_compressed"] = min((b["most_compressed"] for b in rated), key=lambda x: x["factor"])
        merged["most_stretched"] = max((b["most_stretched"] for b in rated), key=lambda x: x["factor"])
    return merged
