"""Upper-body timing transfer (paper IV-2, IV-3): joint rotation shift (succession) and scale.

For each upper-body parent-child pair, one scalar curve per joint over the loop: the local
rotation as a rotation vector relative to the cycle-mean rotation, projected on its
principal axis. The child's peak offset from its parent (as a fraction of the cycle) is
made the source's by a cyclic shift of the child's whole track, pelvis outward; the
child's deviation from its mean rotation is scaled by δ = (α_TC/α_TP)/(α_IC/α_IP).
Leg joints are never touched: their channels stay bit-for-bit those of the input motion.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from .cycle import Cycle
from .quat import continuous, multiply
from .rig import SIDES, Rig
from .skeleton import Motion, quat_to_euler

if TYPE_CHECKING:
    from .timing import Analysis, TimingResult

SCALE_BOUNDS = (0.25, 4.0)
FLAT_AMPLITUDE = np.radians(0.5)   # a joint swinging less than this has no meaningful peak or amplitude


@dataclass(frozen=True)
class JointCurve:
    """Scalar motion of one joint over a cycle: curve (N,), principal axis (3,), mean rotation, peak, amplitude."""

    curve: np.ndarray
    axis: np.ndarray
    mean: Rotation
    peak: float
    amplitude: float


@dataclass(frozen=True)
class UpperBodyResult:
    """The cycle after the upper-body step and one report row per pair."""

    motion: Motion
    cycle: Cycle
    report: list[dict]


def mean_rotation(quaternions: np.ndarray) -> np.ndarray:
    """Chordal L2 mean (4,) of (N, 4) unit quaternions: the top eigenvector of sum q q^T (as scipy's mean)."""
    _, vectors = np.linalg.eigh(quaternions.T @ quaternions)
    mean = vectors[:, -1]
    return mean if mean[3] >= 0 else -mean


def deviation(quaternions: np.ndarray) -> tuple[np.ndarray, Rotation]:
    """Rotation vectors (N, 3) of (N, 4) rotations relative to their mean rotation, and that mean."""
    mean = mean_rotation(quaternions)
    conjugate = mean * np.array([-1.0, -1.0, -1.0, 1.0])
    relative = multiply(np.broadcast_to(conjugate, quaternions.shape), quaternions)
    relative *= np.where(relative[:, 3:] < 0, -1.0, 1.0)
    sine = np.linalg.norm(relative[:, :3], axis=1)
    angle = 2.0 * np.arctan2(sine, relative[:, 3])
    # angle / sin(angle / 2) -> 2 as the rotation vanishes
    factor = np.where(sine > 1e-12, angle / np.maximum(sine, 1e-12), 2.0)
    return relative[:, :3] * factor[:, None], Rotation.from_quat(mean)


def cyclic_peak(curve: np.ndarray) -> float:
    """Frame of the curve's maximum, refined to a sub-frame by a parabola through its cyclic neighbours."""
    n = curve.size
    k = int(np.argmax(curve))
    before, here, after = curve[(k - 1) % n], curve[k], curve[(k + 1) % n]
    bend = before - 2 * here + after
    offset = 0.5 * (before - after) / bend if bend < 0 else 0.0
    return float(k + np.clip(offset, -0.5, 0.5))


def joint_curve(quaternions: np.ndarray, axis: np.ndarray | None = None) -> JointCurve:
    """Scalar curve of one joint's (N, 4) local rotations; `axis` fixes the projection (else PCA, sign fixed)."""
    vectors, mean = deviation(quaternions)
    if axis is None:
        centred = vectors - vectors.mean(axis=0)
        _, _, vt = np.linalg.svd(centred, full_matrices=False)
        axis = vt[0]
        # PCA leaves the sign free; fix it so the same joint gets the same curve in every clip.
        axis = axis if axis[np.argmax(np.abs(axis))] > 0 else -axis
    curve = vectors @ axis
    return JointCurve(curve, axis, mean, cyclic_peak(curve), float(np.ptp(curve)))


def wrap_fraction(value: float) -> float:
    """A cycle fraction wrapped into [-0.5, 0.5)."""
    return float((value + 0.5) % 1.0 - 0.5)


def _role_names(rig: Rig) -> dict[int, str]:
    """Joint index -> role name, spine joints numbered from the pelvis up and from the neck down."""
    roles = {}
    for role, joint in rig.joints.items():
        if joint is not None:
            roles.setdefault(joint, role)
    count = len(rig.spine)
    for k, joint in enumerate(rig.spine):
        roles.setdefault(joint, f"spine{k}" if k < count - 1 else "spine_top")
    return roles


def _leg_joints(rig: Rig, parents: np.ndarray) -> set[int]:
    """Every joint of both legs, hip downward."""
    legs = {rig[f"{side}_hip"] for side in SIDES}
    for joint in range(len(parents)):
        if parents[joint] in legs:
            legs.add(joint)
    return legs


def upper_pairs(rig: Rig, parents: np.ndarray) -> list[tuple[int, int]]:
    """rig.upper_body_pairs() without any pair whose child is a leg joint (parents first)."""
    legs = _leg_joints(rig, parents)
    return [(p, c) for p, c in rig.upper_body_pairs() if c not in legs and p not in legs and p != c]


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


def transfer_upper_body(result: "TimingResult", target: "Analysis", sources: Sequence[tuple["Analysis", float]],
                        shift: bool = True, scale: bool = True,
                        bounds: tuple[float, float] = SCALE_BOUNDS) -> UpperBodyResult:
    """Shift and scale the upper-body joints of the globally re-timed cycle to the sources' succession."""
    motion = result.motion
    skeleton = motion.skeleton
    frames = motion.frame_count
    pairs = upper_pairs(target.rig, skeleton.parents)
    input_rot = continuous(np.array(target.cycle.motion.rotations), axis=0)
    input_curves = pair_measures(input_rot, pairs)
    axes = {j: c.axis for j, c in input_curves.items()}
    target_roles = _role_names(target.rig)

    source_rows = []   # per source: (weight, {child role pair: (beta, amplitude ratio)})
    source_names = []  # per source: {pair: [its parent, child joint names]} (for plots)
    for analysis, weight in sources:
        source_pairs = upper_pairs(analysis.rig, analysis.motion.skeleton.parents)
        roles = _role_names(analysis.rig)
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
            angles = np.array([b for _, (b, _) in rows]) * 2 * np.pi
            # Offsets are on a circle: average them as angles so 0.45 and -0.45 give 0.5, not 0.
            beta_src = wrap_fraction(float(np.arctan2(weights @ np.sin(angles), weights @ np.cos(angles)) / (2 * np.pi)))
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
            vectors, mean = deviation(track)
            track = (mean * Rotation.from_rotvec(vectors * applied_scale)).as_quat()
        if shift_frames or applied_scale != 1.0:
            rotations[:, c] = track
            changed.add(c)
        report.append({"parent": skeleton.names[p], "child": skeleton.names[c],
                       "beta_input": round(beta_in, 6), "beta_source": None if beta_src is None else round(beta_src, 6),
                       "shift_frames": shift_frames, "scale": round(applied_scale, 6),
                       "delta": round(delta, 6), "source_joints": [n.get((p, c)) for n in source_names]})

    out = with_rotations(motion, sorted(changed), rotations)
    return UpperBodyResult(out, replace(result.cycle, motion=out), report)


def with_translations(motion: Motion, joints: Sequence[int], translations: np.ndarray) -> Motion:
    """The motion with the position channels of `joints` taken from (F, J, 3) local translations; every other
    channel keeps its exact bits."""
    return _with_channels(motion, joints, lambda joint: ("XYZ", translations[:, joint]), "position")


def with_rotations(motion: Motion, joints: Sequence[int], rotations: np.ndarray) -> Motion:
    """The motion with the rotation channels of `joints` taken from (F, J, 4) quaternions; every other
    channel keeps its exact bits."""
    def angles(joint: int) -> tuple[str, np.ndarray]:
        order = motion.skeleton.rotation_order(joint)
        return order, (quat_to_euler(order, rotations[:, joint]) if order else np.zeros((motion.frame_count, 0)))
    return _with_channels(motion, joints, angles, "rotation")


def _with_channels(motion: Motion, joints: Sequence[int], values, kind: str) -> Motion:
    """The motion with the `kind` ("position" or "rotation") channels of `joints` set: values(joint) gives the
    axes ("XYZ", an Euler order) and their (F, len(axes)) values; a joint without such a channel is left alone."""
    skeleton = motion.skeleton
    channels = motion.channels.copy()
    starts = skeleton.channel_starts
    for joint in joints:
        axes, columns = values(joint)
        names = skeleton.channels[joint]
        for k, axis in enumerate(axes):
            if f"{axis}{kind}" in names:
                channels[:, starts[joint] + names.index(f"{axis}{kind}")] = columns[:, k]
    return Motion(skeleton, motion.frame_time, channels, name=motion.name, meta=dict(motion.meta))
