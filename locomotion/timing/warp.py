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
from typing import NamedTuple

import numpy as np
from scipy.interpolate import PchipInterpolator
from scipy.optimize import isotonic_regression

from locomotion.quality.measures import pop_ratio

PHASE_BOUND = 2.0          # a phase's output share stays within [1/2, 2] x its input share
NEAR_ZERO_SHARE = 0.02     # a source phase shorter than this share of its cycle counts as about zero
PACE_SHARE = 0.6           # paced: inside a phase, progress follows the pelvis arc this much, uniform time the rest
PACE_RAMP = 0.25           # paced: over this share of a phase at either end the warp eases back to `smooth_warp`
_DENSE = 16                # samples per input frame for inverting a phase's arc fraction
POP_GUARD = 1.35           # the predicted largest frame change over its median stays within this x the clips' own
# Tried in turn until the prediction holds: (phase bound, pace share); the last is always taken.
GUARD_STEPS = ((PHASE_BOUND, PACE_SHARE), (1.5, PACE_SHARE), (1.5, 0.3), (1.25, 0.0))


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
                 source_phases: list[np.ndarray], bound: float | None = None,
                 reordered: tuple[str, ...] = ()) -> BoundedPhases:
    """Bound the target phases and say, in words, which source phases were about zero (where the input's is
    not: two key times that fall together in both clips make no snap) and what was done. A phase between
    two `reordered` key times (the source orders them the other way, so they meet) is bounded alike but
    not reported: the report lists those key times on their own."""
    bound = PHASE_BOUND if bound is None else bound
    bounded = bound_phases(target, input_phases, bound)
    clipped = tuple(int(k) for k in np.flatnonzero(np.abs(bounded - target) > 1e-6 * max(target.sum(), 1.0)))
    count = len(labels)
    warnings = []
    input_share = np.asarray(input_phases, dtype=float) / max(float(np.sum(input_phases)), 1e-12)
    for phases in source_phases:
        share = np.asarray(phases, dtype=float) / max(float(np.sum(phases)), 1e-12)
        for k in np.flatnonzero((share < NEAR_ZERO_SHARE) & (input_share >= NEAR_ZERO_SHARE)):
            if labels[k] in reordered and labels[(k + 1) % count] in reordered:
                continue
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


def _phase_fraction(arc: PchipInterpolator, knots: np.ndarray, phase: np.ndarray, times: np.ndarray,
                    share: float) -> np.ndarray:
    """Share of each phase's pelvis arc covered at `times` (mixed with uniform time by 1 - share), in [0, 1]."""
    start, stop = knots[phase], knots[phase + 1]
    length = np.maximum(stop - start, 1e-9)
    uniform = np.clip((times - start) / length, 0.0, 1.0)
    travelled = arc(stop) - arc(start)
    covered = np.where(travelled > 1e-9, (arc(times) - arc(start)) / np.maximum(travelled, 1e-9), uniform)
    return share * np.clip(covered, 0.0, 1.0) + (1.0 - share) * uniform


def cyclic_arc(arc: np.ndarray) -> PchipInterpolator:
    """Monotone C1 interpolant of a cumulative arc (N + 1,) over frames, extended a cycle either side."""
    n, total = arc.size - 1, float(arc[-1])
    frames = np.arange(-n, 2 * n + 1, dtype=float)
    values = np.concatenate([arc[:-1] - total, arc, arc[1:] + total])
    keep = np.concatenate([[True], np.diff(values) > 1e-12])
    return PchipInterpolator(frames[keep], values[keep]) if keep.sum() > 1 else PchipInterpolator([0, n], [0, 1])


def paced_warp(target_knots: np.ndarray, input_knots: np.ndarray, input_arc: np.ndarray,
               sources: list[tuple[np.ndarray, np.ndarray, float]], out_times: np.ndarray,
               share: float = PACE_SHARE) -> np.ndarray:
    """`smooth_warp` paced inside each phase by the sources' pelvis speed (N_out + 1,).

    Inside phase i, the output covers the share of the input's pelvis arc that the source covers of
    its own in the same share of the phase (mixed with uniform time by 1 - share, so a phase where
    either pelvis stands still keeps a finite speed): the speed profile inside each phase becomes
    the source's. sources: (source knots (K + 1,), cumulative source arc (M + 1,), weight); each arc,
    the input's too, may be given as its `cyclic_arc` already (a caller trying several warps builds it once).
    Near the knots the warp eases back to `smooth_warp` (over PACE_RAMP of the phase, with zero slope), so it
    stays C1 across every knot and hits it exactly; it is monotone (a violation is projected away).
    """
    count = target_knots.size - 1
    phase = np.clip(np.searchsorted(target_knots, out_times, side="right") - 1, 0, count - 1)
    u = np.clip((out_times - target_knots[phase]) / np.maximum(np.diff(target_knots)[phase], 1e-9), 0.0, 1.0)
    weights = np.array([w for *_, w in sources], dtype=float)
    wanted = np.zeros_like(u)
    for (knots, arc, _), w in zip(sources, weights / weights.sum()):
        times = knots[phase] + u * (knots[phase + 1] - knots[phase])
        wanted += w * _phase_fraction(arc if callable(arc) else cyclic_arc(arc), knots, phase, times, 1.0)
    wanted = share * wanted + (1.0 - share) * u
    own = input_arc if callable(input_arc) else cyclic_arc(input_arc)
    paced = np.empty_like(u)
    for i in np.unique(phase):
        at = phase == i
        grid = np.linspace(input_knots[i], input_knots[i + 1],
                           max(2, int(np.ceil((input_knots[i + 1] - input_knots[i]) * _DENSE)) + 1))
        fraction = _phase_fraction(own, input_knots, np.full(grid.size, i), grid, share)
        paced[at] = np.interp(wanted[at], np.maximum.accumulate(fraction), grid)
    smooth = smooth_warp(target_knots, input_knots, out_times)
    ease = np.clip(np.minimum(u, 1.0 - u) / PACE_RAMP, 0.0, 1.0)
    ease = ease * ease * (3.0 - 2.0 * ease)   # smoothstep: zero slope at the knots
    warp = smooth + (paced - smooth) * ease
    if np.any(np.diff(warp) < 0):
        warp = isotonic_regression(warp).x
    return warp


def played_moves(input_moves: np.ndarray, warp: np.ndarray) -> np.ndarray:
    """(N_out,) per-frame moves the output of a warp (N_out + 1,) over a cyclic input with per-frame moves (N,)
    will show: each output step moves as the input does where it samples, times the playback speed."""
    n = input_moves.size
    middle = 0.5 * (warp[:-1] + warp[1:])
    return np.interp(middle % n, np.arange(n) + 0.5, input_moves, period=n) * np.diff(warp)


def predicted_pop(input_moves: np.ndarray, warp: np.ndarray) -> float:
    """`pop_ratio` the output of a warp (N_out + 1,) will show (see played_moves)."""
    return pop_ratio(played_moves(input_moves, warp))


def output_time(warp: np.ndarray, n_input: float, input_frame: float) -> float:
    """Output time (in [0, N_out)) at which a warp (N_out + 1,) plays an input-cycle frame."""
    n_output = warp.size - 1
    frame = warp[0] + (float(input_frame) - warp[0]) % n_input
    return float(np.interp(frame, warp, np.arange(warp.size, dtype=float))) % n_output


@dataclass(frozen=True)
class WarpSetup:
    """What every warp one retime tries shares: the key-time labels, the input's and the sources' phases and
    the reordered key times (for the phase bound), the input's knots (K + 1,), the input's arc and the
    sources' (knots, arc, weight) the paced warp follows (as `cyclic_arc` interpolants when paced), the
    warp kind, and the pop check (the input's frame moves and the allowed ratio; None: unguarded)."""

    labels: list[str]
    input_phases: np.ndarray
    source_phases: list[np.ndarray]
    reordered: tuple[str, ...]
    input_knots: np.ndarray
    input_arc: object
    paces: list
    warp_kind: str
    pop_check: tuple | None


class Warp(NamedTuple):
    """One guarded warp: the bounded target phases (K,) before phase edits, their warnings, the (bound, pace
    share) used, and `phase_warp`'s target phases, knots (K + 1,), output times and warp (N_out + 1,)."""

    phases: np.ndarray
    warnings: tuple[str, ...]
    guard: tuple
    target: np.ndarray
    knots: np.ndarray
    out_times: np.ndarray
    warp: np.ndarray


def guarded_warp(unbounded: np.ndarray, pace: float, setup: WarpSetup, factors: np.ndarray | None) -> Warp:
    """The warp through bounded target phases (K,), the bound and pacing (at most `pace`) tightened along
    warp.GUARD_STEPS until the predicted pop holds (unguarded, `setup.pop_check` None: one warp with the
    phase edit `factors`)."""
    check = setup.pop_check
    steps = GUARD_STEPS if check is not None else ((None, 0.0),)
    for bound, share in steps:
        base, warnings = unbounded, ()
        if check is not None:
            bounded = check_phases(setup.labels, base, setup.input_phases, setup.source_phases, bound=bound,
                                   reordered=setup.reordered)
            base, warnings = bounded.phases, bounded.warnings
            share = min(1.0, share * pace / PACE_SHARE)
        edit = np.ones(len(setup.labels)) if factors is None else factors
        target, knots, out_times, warp = phase_warp(base, edit, setup.input_knots, setup.input_arc, setup.paces,
                                                     setup.warp_kind, share)
        if check is None or max(predicted_pop(m, warp) for m in check[0]) <= check[1]:
            break
    return Warp(base, warnings, (bound, share), target, knots, out_times, warp)


def phase_warp(target: np.ndarray, factors: np.ndarray, input_knots: np.ndarray, input_arc: np.ndarray,
                paces: list, warp_kind: str, share: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Output phases (K,) after the edit factors, rounded to whole output frames, their knots (K + 1,), the
    output times (N_out + 1,) and the warp of `warp_kind` through the knots."""
    target = target * factors
    n_out = max(int(round(target.sum())), 2)
    target = target * n_out / target.sum()
    out_times = np.arange(n_out + 1, dtype=float)
    target_knots = np.concatenate([[0.0], np.cumsum(target)])
    if warp_kind == "paced" and paces and share > 0:
        warp = paced_warp(target_knots, input_knots, input_arc, paces, out_times, share)
    elif warp_kind in ("smooth", "paced"):
        warp = smooth_warp(target_knots, input_knots, out_times)
    else:
        warp = np.interp(out_times, target_knots, input_knots)
    return target, target_knots, out_times, warp
