"""Upper-body timing transfer that keeps the walk natural (DESIGN.md, revised upper-body section).

Each upper-body joint's scalar curve (its rotation about the cycle mean, projected on the
input's principal axis) has a dominant harmonic, once or twice per gait cycle. Its phase
is measured relative to the gait cycle (the input's start key time, SS of the cycle foot,
at phase 0, in every clip) and the output joint's track is shifted cyclically so that its
phase becomes the source's: parent-child offsets are then the source's by construction,
and arm swing keeps the relation to the legs a real walk has (the legs already follow the
source's key times after the global step). Joints that swing a few degrees or less in
either clip keep their input timing and amplitude: their phase is noise.

Amplitudes change by the paper's δ = (α_SC/α_SP)/(α_IC/α_IP), bounded to NATURAL_DELTA_BOUNDS and
further so that no rotation axis leaves the range seen in input and source by more than
quality.RANGE_MARGIN_DEG, and no elbow passes straight. Last, the head is stabilised: its
world orientation may vary no more than in the input or the source (plus HEAD_STEADY_SLACK_DEG).
Leg joints and the pelvis are never touched.
"""
from __future__ import annotations

from dataclasses import replace
from typing import Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from locomotion.core.kinematics import chain_joints, forward_kinematics, rotation_of_matrices
from locomotion.core.ops import with_rotations
from locomotion.core.quat import circular_mean, continuous, mean_rotation, relative_rotvec, slerp, wrapped
from locomotion.gait.analysis import Analysis
from locomotion.gait.curves import joint_curve
from locomotion.gait.cycle import Cycle, read_only
from locomotion.gait.joints import (
    Hinge,
    arm_leg_correlation,
    find_hinges,
    head_range_deg,
    signed_bend,
    walking_direction,
)
from locomotion.gait.rig import ARM_ROLES, SIDES, role_names, upper_pairs
from locomotion.quality.measures import RANGE_MARGIN_DEG, arm_swings
from locomotion.quality.report import ARM_COORDINATION_SLACK, ARM_LIMIT, SWINGING
from locomotion.timing.options import SUCCESSION_METHODS
from locomotion.timing.succession import transfer_upper_body
from locomotion.timing.types import TimingResult, UpperBodyResult

COHERENT = 0.5               # a harmonic must explain this share of a curve's variance for its phase to mean anything
STILL_DEG = 3.0               # a joint swinging less than this (peak to peak) in either clip keeps its input track
NATURAL_DELTA_BOUNDS = (0.67, 1.5)   # the natural step's δ (a joint's amplitude scale), bounded
HEAD_STEADY_SLACK_DEG = 1.0          # stabilised head range: the larger of input's and sources' plus this
HANGING = 0.67                # a source wrist swinging less than this share of the input's, without a clear swing, hangs
ARM_MARGIN = 0.03            # an arm kept opposed to the legs keeps this much above quality.ARM_LIMIT
HANGING_FLOOR = 0.15          # a hanging arm's swing is scaled down at most to this share of the input's
_SCALE_STEPS = 9


def harmonic(curve: np.ndarray, order: int) -> complex:
    """Complex Fourier coefficient of a cyclic curve (N,) at `order` cycles per loop."""
    return complex(np.fft.rfft(curve)[order] / curve.size)


def dominant_order(curve: np.ndarray) -> int:
    """1 or 2: whichever harmonic carries more of the curve (arms swing once per cycle, the head bobs twice)."""
    return 1 if abs(harmonic(curve, 1)) >= abs(harmonic(curve, 2)) else 2


def coherence(curve: np.ndarray, order: int) -> float:
    """Share of the curve's variance its harmonic of `order` explains (1 for a pure sinusoid)."""
    variance = float(np.var(curve))
    return 2.0 * abs(harmonic(curve, order)) ** 2 / variance if variance > 1e-18 else 0.0


def peak_phase(curve: np.ndarray, order: int, origin: float = 0.0) -> float:
    """Cycle fraction in [0, 1/order) where the curve's harmonic of `order` peaks, counted from frame `origin`."""
    n = curve.size
    peak = -np.angle(harmonic(curve, order)) / (2 * np.pi * order)
    return float((peak - origin / n) % (1.0 / order))


def cyclic_shift(track: np.ndarray, frames: float) -> np.ndarray:
    """(N, 4) cyclic rotation track delayed by a (fractional) number of frames, slerped between samples."""
    n = track.shape[0]
    times = (np.arange(n) - frames) % n
    low = np.floor(times).astype(int)
    extended = continuous(np.concatenate([track, track[:1]]), axis=0)
    return slerp(extended[low], extended[low + 1], times - low)


def _scaled(track: np.ndarray, mean: np.ndarray, factor: float) -> np.ndarray:
    vectors = relative_rotvec(track, mean)
    return (Rotation.from_quat(mean) * Rotation.from_rotvec(vectors * factor)).as_quat()


def _allowed_scale(track: np.ndarray, mean: np.ndarray, wanted: float, ranges: tuple[np.ndarray, np.ndarray],
                   hinge: Hinge | None, translations: np.ndarray, floor_bend: float) -> tuple[float, str | None]:
    """The scale nearest `wanted` (towards 1) that keeps every axis in range and a hinge bent the right way."""
    if wanted <= 1.0 and hinge is None:
        return wanted, None
    lo, hi = ranges
    margin = np.radians(RANGE_MARGIN_DEG)
    vectors = relative_rotvec(track, mean)
    reason = None
    for factor in np.linspace(wanted, 1.0, _SCALE_STEPS):
        scaled = vectors * factor
        in_range = wanted <= 1.0 or bool(np.all(scaled.min(axis=0) >= lo - margin) and
                                          np.all(scaled.max(axis=0) <= hi + margin))
        if not in_range:
            reason = "joint range"
            continue
        if hinge is not None:
            rotations = np.zeros(translations.shape[:2] + (4,))
            rotations[:, hinge.joint] = (Rotation.from_quat(mean) * Rotation.from_rotvec(scaled)).as_quat()
            if signed_bend(rotations, translations, hinge).min() < floor_bend:
                reason = "hinge"
                continue
        return float(factor), reason
    return 1.0, reason


def _source_curves_once(source: Analysis, target: Analysis, start_label: str, joints: list[int],
                        axes: dict[int, np.ndarray], same_layout: bool, roles: dict[int, str],
                        source_roles: dict[str, int]):
    """_source_curves, once per source cycle and input (the source cycle's memo; shared: read only): `axes`
    and `roles` come from the input's cycle and rig, `source_roles` from the source's rig."""
    return source.cycle.memoised(
        ("upper_source_curves", start_label, tuple(joints), same_layout),
        lambda: _source_curves(source, start_label, joints, axes, same_layout, roles, source_roles),
        source.rig, target.cycle, target.rig)


def _source_curves(source: Analysis, start_label: str, joints: Sequence[int], axes: dict[int, np.ndarray],
                   same_layout: bool, roles: dict[int, str], source_roles: dict[str, int]):
    """Per input joint: the source's curve (on the input's axis where the layouts match) and the phase origin."""
    rotations = continuous_rotations(source.cycle)
    origin = next((k.frame for k in source.cycle.keytimes if k.label == start_label), None)
    if origin is None:
        return None, {}
    curves = {}
    for joint in joints:
        mine = joint if same_layout else source_roles.get(roles.get(joint, ""))
        if mine is None:
            continue
        curve = joint_curve(rotations[:, mine], axes[joint] if same_layout else None)
        curves[joint] = (curve, mine)
    return float(origin), curves


def continuous_rotations(cycle: Cycle) -> np.ndarray:
    """A cycle's local rotations (N, J, 4) made continuous over frames (read only), once per cycle (its memo):
    the upper-body step reads the input's and every source's on each transfer."""
    return cycle.memoised("continuous_rotations",
                          lambda: read_only(continuous(np.array(cycle.motion.rotations), axis=0)))


def _input_curves(target: Analysis, input_rot: np.ndarray, joints: set[int]) -> dict:
    """The input cycle's rotation curve (gait.curves.joint_curve) of each of `joints`, once per cycle (its memo;
    shared: read only)."""
    return target.cycle.memoised(("upper_input_curves", tuple(sorted(joints))),
                                 lambda: {j: joint_curve(input_rot[:, j]) for j in joints}, target.rig)


def _role_index(rig) -> tuple[dict[int, str], dict[str, int]]:
    roles = role_names(rig)
    return roles, {name: joint for joint, name in roles.items()}


def natural_upper_body(result: TimingResult, target: Analysis, sources: Sequence[tuple[Analysis, float]],
                       shift: bool = True, scale: bool = True) -> UpperBodyResult:
    """Give each moving upper-body joint the sources' phase relative to the gait cycle and a bounded amplitude."""
    motion = result.motion
    skeleton = motion.skeleton
    n_out = motion.frame_count
    pairs = upper_pairs(target.rig, skeleton)
    joints = [c for _, c in pairs]
    parent_of = {c: p for p, c in pairs}
    input_rot = continuous_rotations(target.cycle)
    input_curves = _input_curves(target, input_rot, set(joints) | set(parent_of.values()))
    axes = {j: c.axis for j, c in input_curves.items()}
    start_label = target.cycle.keytimes[0].label
    roles, _ = _role_index(target.rig)

    per_source = []
    for analysis, weight in sources:
        if weight <= 0:
            continue
        same = analysis.motion.skeleton.same_layout(skeleton)
        _, source_roles = _role_index(analysis.rig)
        origin, curves = _source_curves_once(analysis, target, start_label, list(input_curves), axes, same, roles,
                                             source_roles)
        if origin is not None:
            per_source.append((float(weight), origin, curves, same, analysis))
    hinges = target.cycle.memoised("hinges", lambda: {h.joint: h for h in find_hinges(target.cycle.motion, target.rig)},
                                   target.rig)
    translations = np.array(motion.translations)
    source_rotations = [continuous_rotations(a.cycle) for *_, a in per_source]

    rotations = continuous(np.array(motion.rotations), axis=0)
    changed: set[int] = set()
    report = []
    still = np.radians(STILL_DEG)
    for joint in joints:
        curve_in = input_curves[joint]
        order = dominant_order(curve_in.curve)
        rows = [(w, o, c[joint][0]) for w, o, c, _, _ in per_source if joint in c]
        row = {"joint": skeleton.names[joint], "order": order, "shift_frames": 0.0, "scale": 1.0,
               "phase_input": round(peak_phase(curve_in.curve, order), 4), "phase_source": None, "limited_by": None}
        report.append(row)
        moving = curve_in.amplitude >= still and rows and all(c.amplitude >= still for _, _, c in rows)
        if not moving:
            row["limited_by"] = "still"
            continue
        if min(coherence(c.curve, order) for _, _, c in rows) < COHERENT:
            row["limited_by"] = "no clear swing in the source"   # its phase would be noise
            continue
        track = rotations[:, joint]
        phase_src = circular_mean([peak_phase(c.curve, order, o) for _, o, c in rows], [w for w, _, _ in rows],
                                  1.0 / order)
        row["phase_source"] = round(phase_src, 4)
        if shift:
            phase_out = peak_phase(joint_curve(track, axes[joint]).curve, order)
            period = 1.0 / order
            delay = ((phase_src - phase_out + period / 2) % period - period / 2) * n_out
            if abs(delay) > 1e-3:
                track = cyclic_shift(track, delay)
                row["shift_frames"] = round(float(delay), 3)
        if scale:
            parent = parent_of[joint]
            ratio_in = curve_in.amplitude / max(input_curves[parent].amplitude, 1e-12)
            log_ratios, weights = [], []
            for (w, _, curves, same, _), (_, _, c) in zip(per_source, rows):
                parent_curve = curves.get(parent, (None,))[0]
                if input_curves[parent].amplitude >= still and parent_curve is not None and parent_curve.amplitude >= still:
                    log_ratios.append(np.log(c.amplitude / parent_curve.amplitude / ratio_in))
                else:
                    log_ratios.append(np.log(c.amplitude / curve_in.amplitude))
                weights.append(w)
            wanted = float(np.clip(np.exp(np.average(log_ratios, weights=weights)), *NATURAL_DELTA_BOUNDS))
            mean = mean_rotation(track)
            vectors = [relative_rotvec(input_rot[:, joint], mean)]
            vectors += [relative_rotvec(r[:, joint], mean) for r, (*_, same, _) in zip(source_rotations, per_source)
                        if same]
            stacked = np.concatenate(vectors)
            hinge = hinges.get(joint)
            floor_bend = 0.0
            if hinge is not None:
                input_translations = np.array(target.cycle.motion.translations)
                floor_bend = min(0.0, float(signed_bend(input_rot, input_translations, hinge).min()))
            factor, reason = _allowed_scale(track, mean, wanted, (stacked.min(axis=0), stacked.max(axis=0)),
                                            hinge, translations, floor_bend)
            if abs(factor - 1.0) > 1e-6:
                track = _scaled(track, mean, factor)
            row["scale"] = round(factor, 4)
            row["delta"] = round(wanted, 4)
            row["limited_by"] = reason
        if row["shift_frames"] or row["scale"] != 1.0:
            rotations[:, joint] = track
            changed.add(joint)

    if shift:
        report.extend(_coordinate_arms(rotations, translations, motion, target, [(w, a) for w, *_, a in per_source],
                                       changed))
    head_row = _stabilise_head(rotations, translations, target, [a for *_, a in per_source], changed, skeleton)
    out = with_rotations(motion, sorted(changed), rotations)
    report.append(head_row)
    return UpperBodyResult(out, replace(result.cycle, motion=out), report)


def _swing_phase(positions: np.ndarray, pelvis: int, joint: int, forward: np.ndarray, origin: float = 0.0) -> float:
    """Cycle fraction where the joint's forward offset from the pelvis peaks (its first harmonic)."""
    return peak_phase((positions[:, joint] - positions[:, pelvis]) @ forward, 1, origin)


def _arm_phases(skeleton, rotations: np.ndarray, translations: np.ndarray, cycle, rig, body,
                origin: float = 0.0, pose=None) -> dict[str, float]:
    """Per side: where the wrist's swing peaks minus where the opposite ankle's does (cycle fractions), and
    how clearly the wrist swings once per cycle (coherence). `pose`: the global pose when at hand."""
    forward = walking_direction(cycle, body)
    joints = [rig[f"{s}_hand"] for s in SIDES] + [rig[f"{s}_ankle"] for s in SIDES]
    pose = forward_kinematics(skeleton, rotations, translations, joints=joints) if pose is None else pose
    out = {}
    for side, other in zip(SIDES, SIDES[::-1]):
        wrist = _swing_phase(pose.positions, rig["pelvis"], rig[f"{side}_hand"], forward, origin)
        ankle = _swing_phase(pose.positions, rig["pelvis"], rig[f"{other}_ankle"], forward, origin)
        swing = (pose.positions[:, rig[f"{side}_hand"]] - pose.positions[:, rig["pelvis"]]) @ forward
        out[side] = wrist - ankle
        out[f"{side}_coherence"] = coherence(swing, 1)
        out[f"{side}_swing"] = float(np.ptp(swing)) / body.leg_length
    return out


def _coordinate_arms(rotations: np.ndarray, translations: np.ndarray, motion, target: Analysis,
                     sources: list, changed: set[int]) -> list[dict]:
    """Shift each whole arm so that its wrist's swing trails the opposite ankle's as in the sources (in place).

    Per-joint phases follow the sources, but the wrist's swing also depends on the joints that
    stayed still and on how the poses add up; this last shift makes the arm-leg relation a real
    walk's (the source's) whatever the joints did.
    """
    if not sources:
        return []
    wanted = {}
    def phases_of(analysis, origin: float = 0.0) -> dict[str, float]:
        m = analysis.cycle.motion
        return _arm_phases(m.skeleton, m.rotations, m.translations, analysis.cycle, analysis.rig, analysis.body,
                           origin, analysis.cycle.pose)

    own = phases_of(target)
    measured = []
    for weight, analysis in sources:
        origin = next(k.frame for k in analysis.cycle.keytimes if k.label == target.cycle.keytimes[0].label)
        measured.append(phases_of(analysis, origin))
    rows = []
    for side in SIDES:
        values, factors = [], []
        for m in measured:
            ratio = m[f"{side}_swing"] / max(own[f"{side}_swing"], 1e-12)
            if ratio < HANGING:
                # Arms that barely swing in the source (a sad walk), with a clear rhythm or none: the arm swings
                # as little as the source's, with its timing; so small a swing reads as the source's, whichever
                # leg it follows (the input's full swing at the source's timing would swing out of step).
                values.append(m[side])
                factors.append(max(ratio, HANGING_FLOOR))
            elif m[f"{side}_coherence"] >= COHERENT:
                values.append(m[side])
                factors.append(1.0)
            else:
                # A large swing without a clear once-per-cycle rhythm has no arm-leg relation to give: the
                # input's stays, so a full swing never goes with the same-side leg.
                values.append(own[side])
                factors.append(1.0)
        wanted[side] = circular_mean(values, [w for w, _ in sources])
        factor = float(np.exp(np.average(np.log(factors), weights=[w for w, _ in sources])))
        if factor < 1.0 - 1e-6:
            for joint in _arm_joints(target.rig, side):
                rotations[:, joint] = _scaled(rotations[:, joint], mean_rotation(rotations[:, joint]), factor)
                changed.add(joint)
            rows.append({"arm": side, "swing_scale": round(factor, 4), "limited_by": "source arm hangs"})
    n = rotations.shape[0]
    applied = dict.fromkeys(SIDES, 0.0)
    for _ in range(2):   # the chest is shared by both arms; a second pass settles what the first moved
        have = _arm_phases(motion.skeleton, rotations, translations, target.cycle, target.rig, target.body)
        for side in SIDES:
            delay = wrapped(wanted[side] - have[side]) * n
            if abs(delay) < 0.05:
                continue
            for joint in _arm_joints(target.rig, side):
                rotations[:, joint] = cyclic_shift(rotations[:, joint], delay)
                changed.add(joint)
            applied[side] += delay
            rows.append({"arm": side, "shift_frames": round(float(delay), 3)})
    rows.extend(_keep_arms_opposed(rotations, translations, motion, target, [a for _, a in sources], applied))
    return rows


def _opposition(skeleton, rotations: np.ndarray, translations: np.ndarray, cycle, rig, body, pose=None) -> dict:
    """Per arm, its arm-leg correlation (quality.arm_leg_correlation); `pose`: the global pose when at hand."""
    if pose is None:
        joints = [rig["pelvis"]] + [rig[f"{s}_{r}"] for s in SIDES for r in ("hand", "ankle")]
        pose = forward_kinematics(skeleton, rotations, translations, joints=joints)
    return arm_leg_correlation(pose, rig, walking_direction(cycle, body))


def _keep_arms_opposed(rotations: np.ndarray, translations: np.ndarray, motion, target: Analysis,
                       sources: list, applied: dict[str, float]) -> list[dict]:
    """Where input and sources swing an arm against the opposite leg (correlation >= quality.ARM_LIMIT) but the
    shifted output does not, take back as little of the arm's shift as brings it there (in place). Where one of
    them does not (an arm that barely swings, or swings out of step), an output arm that still swings visibly
    (quality.SWINGING) is brought the same way to no more than ARM_COORDINATION_SLACK below the least
    coordinated of them: a coordination seen in input or source, never one worse than both."""
    have = _opposition(motion.skeleton, rotations, translations, target.cycle, target.rig, target.body)
    rows = []
    given = [_opposition(a.cycle.motion.skeleton, a.cycle.motion.rotations, a.cycle.motion.translations,
                         a.cycle, a.rig, a.body, a.cycle.pose) for a in [target] + list(sources)]
    for side, total in applied.items():
        if abs(total) < 0.05 or have[side] is None or any(g[side] is None for g in given):
            continue
        if all(g[side] >= ARM_LIMIT for g in given):
            floor = ARM_LIMIT + ARM_MARGIN
        elif _wrist_swing(rotations, translations, motion, target, side) >= SWINGING:
            floor = min(g[side] for g in given) - ARM_COORDINATION_SLACK + ARM_MARGIN
        else:
            continue
        if have[side] >= floor:
            continue
        joints = _arm_joints(target.rig, side)
        start = {joint: rotations[:, joint].copy() for joint in joints}
        best = (have[side], 0.0)
        for kept in (0.75, 0.5, 0.25, 0.0):
            for joint in joints:
                rotations[:, joint] = cyclic_shift(start[joint], -(1.0 - kept) * total)
            now = _opposition(motion.skeleton, rotations, translations, target.cycle, target.rig, target.body)[side]
            best = max(best, (now, -(1.0 - kept) * total))
            if now >= floor:
                break
        for joint in joints:   # the least take-back that got there, or the best one tried
            rotations[:, joint] = cyclic_shift(start[joint], best[1]) if best[1] else start[joint]
        if best[1]:
            rows.append({"arm": side, "shift_frames": round(float(best[1]), 3),
                         "limited_by": f"arm-leg opposition {best[0]:.2f}"})
    return rows


def _wrist_swing(rotations: np.ndarray, translations: np.ndarray, motion, target: Analysis, side: str) -> float:
    """The wrist's forward swing about the pelvis (peak to peak) in leg lengths, as quality.arm_swings reads it."""
    rig = target.rig
    pose = forward_kinematics(motion.skeleton, rotations, translations, joints=[rig["pelvis"], rig[f"{side}_hand"]])
    swing = arm_swings(pose, rig, target.body, walking_direction(target.cycle, target.body))[side]
    return 0.0 if swing is None else swing


def _arm_joints(rig, side: str) -> list[int]:
    """The arm's joints below the shoulder (upper arm, forearm, hand) that the rig has."""
    return [j for j in (rig.joints.get(f"{side}_{r}") for r in ARM_ROLES[1:]) if j is not None]


def _cycle_head_range(analysis: Analysis) -> float:
    return head_range_deg(analysis.cycle.pose, analysis.rig["head"])


def _stabilise_head(rotations: np.ndarray, translations: np.ndarray, target: Analysis, sources: list,
                    changed: set[int], skeleton) -> dict:
    """Scale the head's world-orientation deviation down to what the input or the sources show (in place)."""
    head = target.rig["head"]
    row = {"joint": skeleton.names[head], "stabilised": False}
    if not changed & set(chain_joints(skeleton, [head])):
        return row
    allowed = max([_cycle_head_range(target)] + [_cycle_head_range(a) for a in sources]) + HEAD_STEADY_SLACK_DEG
    pose = forward_kinematics(skeleton, rotations, translations, joints=[head])
    current = head_range_deg(pose, head)
    row.update({"range_before_deg": round(current, 3), "allowed_deg": round(allowed, 3)})
    if current <= allowed:
        return row
    world = continuous(rotation_of_matrices(pose.rotations[:, head]).as_quat(), axis=0)
    mean = mean_rotation(world)
    steady = Rotation.from_quat(mean) * Rotation.from_rotvec(relative_rotvec(world, mean) * (allowed / current))
    parent = rotation_of_matrices(pose.rotations[:, int(skeleton.parents[head])])
    rotations[:, head] = continuous((parent.inv() * steady).as_quat(), axis=0)
    changed.add(head)
    row.update({"stabilised": True, "factor": round(allowed / current, 4)})
    return row




def upper_body(result: TimingResult, target: Analysis, sources: Sequence[tuple[Analysis, float]],
               method: str = "natural", shift: bool = True, scale: bool = True) -> UpperBodyResult:
    """The upper-body step by name: "natural" (phase relative to the gait cycle, bounded) or "paper" (Eq. 3-4 read
    literally: argmax peaks chained pelvis outward, unbounded δ up to succession.PAPER_DELTA_BOUNDS)."""
    if method == "natural":
        return natural_upper_body(result, target, sources, shift=shift, scale=scale)
    if method == "paper":
        return transfer_upper_body(result, target, sources, shift=shift, scale=scale)
    raise ValueError(f"unknown succession method {method!r}; use one of {', '.join(SUCCESSION_METHODS)}")
