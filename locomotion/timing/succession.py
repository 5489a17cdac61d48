"""Upper-body timing transfer (paper IV-2, IV-3): joint rotation shift (succession) and scale.

For each upper-body parent-child pair, one scalar curve per joint over the loop: the local
rotation as a rotation vector relative to the cycle-mean rotation, projected on its
principal axis. The child's peak offset from its parent (as a fraction of the cycle) is
made the source's by a cyclic shift of the child's whole track, pelvis outward; the
child's deviation from its mean rotation is scaled by δ = (α_TC/α_TP)/(α_IC/α_IP).
Leg joints are never touched: their channels stay bit-for-bit those of the input motion.
"""
from __future__ import annotations

from dataclasses import replace
from typing import Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from locomotion.core.ops import with_rotations
from locomotion.core.quat import circular_mean, continuous, mean_rotation, relative_rotvec, wrap_fraction
from locomotion.gait.analysis import Analysis
from locomotion.gait.curves import FLAT_AMPLITUDE, JointCurve, joint_curve
from locomotion.gait.rig import role_names, upper_pairs
from locomotion.timing.types import TimingResult, UpperBodyResult

PAPER_DELTA_BOUNDS = (0.25, 4.0)   # the paper's δ read literally: bounded only against a degenerate amplitude ratio


def pair_measures(rotations: np.ndarray, pairs: Sequence[tuple[int, int]],
                  axes: dict[int, np.ndarray] | None = None) -> dict[int, JointCurve]:
    """JointCurve of every joint in the pairs, from (N, J, 4) local rotations."""
    joints = sorted({j for pair in pairs for j in pair})
    return {j: joint_curve(rotations[:, j], None if axes is None else axes.get(j)) for j in joints}


def _beta(curves: dict[int, JointCurve], parent: int, child: int, frames: int) -> float:
    return wrap_fraction((curves[child].peak - curves[parent].peak) / frames)


def _ratio(curves: dict[int, JointCurve], parent: int, child: int) -> float | None:
    a_child, a_parent = curves[child].amplitude, curves[parent].amplitude
    if a_child < FLAT_AMPLITUDE or a_parent < FLAT_AMPLITUDE:
        return None
    return a_child / a_parent


def transfer_upper_body(result: TimingResult, target: Analysis, sources: Sequence[tuple[Analysis, float]],
                        shift: bool = True, scale: bool = True,
                        bounds: tuple[float, float] = PAPER_DELTA_BOUNDS) -> UpperBodyResult:
    """Shift and scale the upper-body joints of the globally re-timed cycle to the sources' succession."""
    motion = result.motion
    skeleton = motion.skeleton
    frames = motion.frame_count
    pairs = upper_pairs(target.rig, skeleton)
    input_rot = continuous(np.array(target.cycle.motion.rotations), axis=0)
    input_curves = pair_measures(input_rot, pairs)
    axes = {j: c.axis for j, c in input_curves.items()}
    target_roles = role_names(target.rig)

    source_rows = []   # per source: (weight, {child role pair: (beta, amplitude ratio)})
    source_names = []  # per source: {pair: [its parent, child joint names]} (for plots)
    for analysis, weight in sources:
        source_pairs = upper_pairs(analysis.rig, analysis.motion.skeleton)
        roles = role_names(analysis.rig)
        by_role = {(roles.get(p), roles.get(c)): (p, c) for p, c in source_pairs}
        rotations = continuous(np.array(analysis.cycle.motion.rotations), axis=0)
        same_layout = analysis.motion.skeleton.same_layout(skeleton)
        curves = {}
        measures = {}
        names = {}
        for p, c in pairs:
            key = (target_roles.get(p), target_roles.get(c))
            if key not in by_role:
                continue
            sp, sc = by_role[key]
            for joint, mine in ((sp, p), (sc, c)):
                if joint not in curves:
                    curve = joint_curve(rotations[:, joint])
                    if same_layout and np.dot(curve.axis, axes[mine]) < 0:
                        curve = joint_curve(rotations[:, joint], -curve.axis)
                    curves[joint] = curve
            measures[(p, c)] = (_beta(curves, sp, sc, analysis.cycle.frames), _ratio(curves, sp, sc))
            names[(p, c)] = [analysis.motion.skeleton.names[sp], analysis.motion.skeleton.names[sc]]
        source_rows.append((float(weight), measures))
        source_names.append(names)

    rotations = continuous(np.array(motion.rotations), axis=0)
    changed: set[int] = set()
    report = []
    for p, c in pairs:
        beta_in = _beta(input_curves, p, c, target.cycle.frames)
        ratio_in = _ratio(input_curves, p, c)
        rows = [(w, m[(p, c)]) for w, m in source_rows if (p, c) in m and w > 0]
        beta_src, delta = None, 1.0
        if rows:
            weights = np.array([w for w, _ in rows]) / sum(w for w, _ in rows)
            # Offsets are on a circle: average them as angles so 0.45 and -0.45 give 0.5, not 0.
            beta_src = circular_mean([b for _, (b, _) in rows], weights, centred=True)
            ratios = [(wk, r) for wk, (_, (_, r)) in zip(weights, rows) if r is not None]
            if ratio_in is not None and ratios:
                log_ratio = sum(wk * np.log(r) for wk, r in ratios) / sum(wk for wk, _ in ratios)
                delta = float(np.clip(np.exp(log_ratio) / ratio_in, *bounds))
        shift_frames = 0
        track = rotations[:, c]
        if shift and beta_src is not None and input_curves[c].amplitude >= FLAT_AMPLITUDE:
            parent_peak = joint_curve(rotations[:, p], axes[p]).peak
            child_peak = joint_curve(track, axes[c]).peak
            wanted = parent_peak + beta_src * frames
            shift_frames = int(round(wrap_fraction((wanted - child_peak) / frames) * frames))
            if shift_frames:
                track = np.roll(track, shift_frames, axis=0)
        applied_scale = delta if scale else 1.0
        if applied_scale != 1.0:
            mean = mean_rotation(track)
            scaled = Rotation.from_rotvec(relative_rotvec(track, mean) * applied_scale)
            track = (Rotation.from_quat(mean) * scaled).as_quat()
        if shift_frames or applied_scale != 1.0:
            rotations[:, c] = track
            changed.add(c)
        report.append({"parent": skeleton.names[p], "child": skeleton.names[c],
                       "beta_input": round(beta_in, 6), "beta_source": None if beta_src is None else round(beta_src, 6),
                       "shift_frames": shift_frames, "scale": round(applied_scale, 6),
                       "delta": round(delta, 6), "source_joints": [n.get((p, c)) for n in source_names]})

    out = with_rotations(motion, sorted(changed), rotations)
    return UpperBodyResult(out, replace(result.cycle, motion=out), report)


