"""The time warp from output frames to input-cycle time: monotone, C1, with bounded phase changes.

A piecewise-linear warp through the key-time knots changes the playback speed abruptly at
every key time, and a source phase of about zero length (a bouncy walk whose MS and ES
fall on one frame) squeezes a whole input phase into a frame or two: a visible snap.

Bound: no phase's share of the output cycle is below 1/PHASE_BOUND or above PHASE_BOUND
times its share of the input cycle (so with the default 3, a phase plays at most 3x
faster or slower than the cycle as a whole). Target shares outside are clipped to the
bound and the rest of the cycle shares what is left in proportion, so the output still
lasts the source's cycle and every key time stays in order.

Warp: scipy's PchipInterpolator through the knots (output key frame -> input key frame),
extended by one cycle on both sides so the speed is continuous across the loop seam too.
PCHIP keeps the warp monotone and C1 and hits every knot exactly: key times land where the
bounded targets put them. Inside a phase its local speed may reach up to 3x the phase's
average (Fritsch-Carlson), in practice much less; `speed_range` reports it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import PchipInterpolator

PHASE_BOUND = 1.5          # a phase's output share stays within [1/1.5, 1.5] x its input share
NEAR_ZERO_SHARE = 0.02     # a source phase shorter than this share of its cycle counts as about zero
WARPS = ("smooth", "linear")


@dataclass(frozen=True)
class BoundedPhases:
    """Phase lengths (K,) after the bound, which phases it changed, and the warnings for the report."""

    phases: np.ndarray
    clipped: tuple[int, ...]
    warnings: tuple[str, ...]


def bound_phases(target: np.ndarray, input_phases: np.ndarray, bound: float | None = None) -> np.ndarray:
    """Target phase lengths (K,) with each share of the total kept within [1/bound, bound] x its input share."""
    bound = PHASE_BOUND if bound is None else bound
    target = np.asarray(target, dtype=float)
    total = float(target.sum())
    reference = np.asarray(input_phases, dtype=float) / max(float(np.sum(input_phases)), 1e-12)
    lo, hi = reference / bound, reference * bound
    share = target / max(total, 1e-12)
    fixed = np.zeros(share.size, dtype=bool)
    for _ in range(share.size + 1):
        clipped = np.clip(share, lo, hi)
        outside = (clipped != share) & ~fixed
        if not outside.any():
            break
        fixed |= outside
        share = np.where(fixed, clipped, share)
        free = ~fixed
        left = 1.0 - share[fixed].sum()
        if free.any() and share[free].sum() > 0:
            share[free] *= left / share[free].sum()
    return share * total


def check_phases(labels: list[str], target: np.ndarray, input_phases: np.ndarray,
                 source_phases: list[np.ndarray], bound: float | None = None) -> BoundedPhases:
    """Bound the target phases and say, in words, which source phases were about zero (where the input's is
    not: two key times that fall together in both clips make no snap) and what was done."""
    bound = PHASE_BOUND if bound is None else bound
    bounded = bound_phases(target, input_phases, bound)
    clipped = tuple(int(k) for k in np.flatnonzero(np.abs(bounded - target) > 1e-6 * max(target.sum(), 1.0)))
    count = len(labels)
    warnings = []
    input_share = np.asarray(input_phases, dtype=float) / max(float(np.sum(input_phases)), 1e-12)
    for phases in source_phases:
        share = np.asarray(phases, dtype=float) / max(float(np.sum(phases)), 1e-12)
        for k in np.flatnonzero((share < NEAR_ZERO_SHARE) & (input_share >= NEAR_ZERO_SHARE)):
            name = f"{labels[k]}->{labels[(k + 1) % count]}"
            warnings.append(f"timing source phase {name} lasts {phases[k]:.1f} frames (about zero: its key times "
                            f"fall together); spread to {bounded[k]:.1f} output frames, at least 1/{bound:g} of "
                            "the input's share")
    return BoundedPhases(bounded, clipped, tuple(warnings))


def smooth_warp(target_knots: np.ndarray, input_knots: np.ndarray, out_times: np.ndarray) -> np.ndarray:
    """Input-cycle time of each output time: PCHIP through the knots (K + 1,) each running 0 -> cycle length."""
    n_out, n_in = float(target_knots[-1]), float(input_knots[-1])
    x = np.concatenate([target_knots[:-1] - n_out, target_knots, target_knots[1:] + n_out])
    y = np.concatenate([input_knots[:-1] - n_in, input_knots, input_knots[1:] + n_in])
    keep = np.concatenate([[True], np.diff(x) > 1e-9])
    return PchipInterpolator(x[keep], y[keep])(out_times)


def speed_range(warp: np.ndarray) -> tuple[float, float]:
    """Slowest and fastest playback of a warp (N + 1,) relative to its average speed."""
    steps = np.diff(warp)
    average = (warp[-1] - warp[0]) / max(steps.size, 1)
    return float(steps.min() / average), float(steps.max() / average)
