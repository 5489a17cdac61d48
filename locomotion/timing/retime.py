"""Global timing transfer (paper IV-1, Eq. 1), phase edits, timing blends, and the whole `transfer`.

Key times of the input cycle are matched to the source cycle's by label (kind and foot,
feet mirrored when the cycles start on different feet). Between consecutive matched key
times lie the phases; each output phase gets the length of Eq. (1)

    è_i = o_i ë_i / ö_i,    ê_i = N_T è_i / Σ_k è_k

with arc lengths in leg lengths and durations in seconds, so that only timing crosses
over between skeletons, units and frame rates. Output frames are mapped onto the input
cycle piecewise linearly inside phases and sampled (root lerp, rotation slerp).
"""
from __future__ import annotations

from typing import NamedTuple, Sequence

import numpy as np

from locomotion.core.ops import sample_track
from locomotion.core.skeleton import Motion
from locomotion.errors import TransferError
from locomotion.gait.cycle import Cycle, KeyTime, with_wrap
from locomotion.gait.rig import BodyMeasures, Rig
from locomotion.quality.measures import cycle_moves, pop_ratio
from locomotion.timing.match import match_keytimes, untied
from locomotion.timing.phases import (
    arclength_warp,
    cumulative_arc,
    parse_stretch,
    phase_lengths,
    ratio_phases,
)
from locomotion.timing.rhythm import rhythm_choice
from locomotion.timing.options import METHODS, WARPS
from locomotion.timing.types import TimingResult
from locomotion.timing.warp import (
    PACE_SHARE,
    POP_GUARD,
    WarpSetup,
    cyclic_arc,
    guarded_warp,
    phase_warp,
)


class _Targets(NamedTuple):
    """What a retime aims at, before any warp: the matched key-time labels, their input frames (K,) and knots
    (K + 1,), the input's phases (K,), the labels dropped and the reordered ones, the correspondences; each
    source's target phases (K,) at the output fps (and Eq. 1's for method "rhythm"), its own phases and its
    pacing (knots, arc, weight); the normalised weights, the output length in frames (unrounded), the sources'
    phases and length for the report, and the input's cumulative arc (N + 1,)."""

    labels: list[str]
    input_frames: np.ndarray
    input_knots: np.ndarray
    input_phases: np.ndarray
    dropped: tuple[str, ...]
    reordered: tuple[str, ...]
    correspondences: list
    targets: list
    ratio_targets: list
    source_phase_list: list
    paces: list
    weights: np.ndarray
    total: float
    source_phases: np.ndarray | None
    source_frames: int | None
    input_arc: np.ndarray


class _Timing(NamedTuple):
    """The warp a retime settled on: its kind, warnings, the pop guard's (bound, pace share), the output's
    target phases (K,) and knots (K + 1,), the warp (N_out + 1,) and method "rhythm"'s report entry."""

    warp_kind: str
    warnings: tuple[str, ...]
    guard: tuple
    target: np.ndarray
    target_knots: np.ndarray
    warp: np.ndarray
    chosen: dict


def retime(input_cycle: Cycle, input_rig: Rig, input_body: BodyMeasures,
           sources: Sequence[tuple[Cycle, Rig, BodyMeasures, float]] = (), *, method: str = "rhythm",
           stretch: dict[str, float] | None = None, fps: float | None = None, warp: str = "paced",
           pelvis_follows: bool = False) -> TimingResult:
    """Re-time the input loop cycle with the (weighted) timing of source cycles, then apply phase edits.

    With no source the input's own phase lengths are the target (phase edits only). method: "rhythm"
    (default: of blends of "shares" and "ratio", the one whose rhythm is most the source's, see rhythm.py),
    "shares" (the source's phase durations), "ratio" (the paper's Eq. 1) or "arclength" (the baseline).
    `warp`: "paced" (default: "smooth", paced inside each phase by the source's pelvis speed), "smooth"
    (monotone C1 through the key times, the phase shares bounded: see warp.py) or "linear" (Eq. 2:
    piecewise linear through the key times, unbounded).
    The steps: `_targets` (key times matched, the phases aimed at), `_guarded` (the warp through them, with
    the pop guard and the rhythm choice; `_arclength` for the baseline), `_sampled` (the input on the warp).
    `pelvis_follows`: the pelvis will take the sources' speed profile afterwards (pelvis.py), so the rhythm
    choice judges the candidates by their contacts alone.
    """
    if method not in METHODS:
        raise TransferError(f"unknown method {method!r}; use one of {', '.join(METHODS)}")
    if warp not in WARPS:
        raise TransferError(f"unknown warp {warp!r}; use one of {', '.join(WARPS)}")
    input_fps = input_cycle.motion.fps
    output_fps = float(fps) if fps else input_fps
    if not output_fps > 0:
        raise TransferError(f"output fps must be positive, got {fps!r}")
    weights = np.array([float(w) for *_, w in sources])
    if len(sources) and (not np.all(np.isfinite(weights)) or np.any(weights < 0) or weights.sum() <= 0):
        raise TransferError(f"timing weights must be non-negative with a positive sum, got {weights.tolist()}")
    aims = _targets(input_cycle, input_rig, input_body, sources, weights, method, output_fps)
    factors = parse_stretch(stretch, aims.labels)
    if method in ("rhythm", "ratio", "shares") or not sources:
        timing = _guarded(aims, input_cycle, input_rig, sources, method, warp, factors, pelvis_follows)
    else:
        timing = _arclength(aims, sources, factors)
    return _sampled(input_cycle, aims, timing, method, output_fps)


def _targets(input_cycle: Cycle, input_rig: Rig, input_body: BodyMeasures,
             sources: Sequence[tuple[Cycle, Rig, BodyMeasures, float]], weights: np.ndarray, method: str,
             output_fps: float) -> _Targets:
    """The key times matched between the input and every source, and the output phases each source asks for."""
    input_fps = input_cycle.motion.fps
    n_in = input_cycle.frames
    input_arc = cumulative_arc(input_cycle, input_rig, input_body)
    correspondences = [match_keytimes(input_cycle, cycle) for cycle, *_ in sources]
    if correspondences:
        # The first correspondence's order and (untied) frames: ties keep the order the source gave them.
        first = correspondences[0]
        keep = [k for k, x in enumerate(first.labels) if all(x in c.labels for c in correspondences)]
        labels = [first.labels[k] for k in keep]
        input_frames = first.input_frames[keep]
    else:
        labels = [k.label for k in input_cycle.keytimes]
        input_frames = untied(np.array([k.frame for k in input_cycle.keytimes], dtype=float), n_in)
    dropped = tuple(k.label for k in input_cycle.keytimes if k.label not in labels)
    input_phases = phase_lengths(input_frames, n_in)

    source_phases = None
    source_frames_total = None
    paces: list = []
    source_phase_list: list = []
    ratio_targets: list = []
    if sources:
        targets, totals = [], []
        for (cycle, rig, body, weight), c in zip(sources, correspondences):
            by_label = dict(zip(c.labels, c.source_frames))
            frames = np.array([by_label[x] for x in labels])
            paces.append((np.append(frames, float(cycle.frames)), cumulative_arc(cycle, rig, body), float(weight)))
            source_phase_list.append(phase_lengths(frames, cycle.frames))
            totals.append(cycle.frames / cycle.motion.fps * output_fps)
            if method == "ratio":
                arc = paces[-1][1]
                targets.append(ratio_phases(input_frames, input_arc, input_fps, frames, arc, cycle.motion.fps,
                                            cycle.frames, output_fps))
            elif method in ("shares", "rhythm"):
                # The source's own phase durations: its stance and double-support shares carry over.
                targets.append(source_phase_list[-1] / cycle.motion.fps * output_fps)
                if method == "rhythm":
                    ratio_targets.append(ratio_phases(input_frames, input_arc, input_fps, frames, paces[-1][1],
                                                      cycle.motion.fps, cycle.frames, output_fps))
            else:
                targets.append(None)
        w = weights / weights.sum()
        total = float(np.dot(w, totals))
        if len(sources) == 1:
            source_phases = source_phase_list[0]
            source_frames_total = sources[0][0].frames
        else:
            source_phases = np.sum([wk * p / s[0].motion.fps * output_fps
                                    for wk, p, s in zip(w, source_phase_list, sources)], axis=0)
            source_frames_total = int(round(total))
    else:
        total = n_in / input_fps * output_fps
        targets = [input_phases / input_fps * output_fps]
        w = np.ones(1)
    reordered = tuple(x for x in labels if any(x in c.reordered for c in correspondences))
    return _Targets(labels, input_frames, np.append(input_frames, float(n_in)), input_phases, dropped, reordered,
                    correspondences, targets, ratio_targets, source_phase_list, paces, w, total, source_phases,
                    source_frames_total, input_arc)


def _guarded(aims: _Targets, input_cycle: Cycle, input_rig: Rig, sources: Sequence, method: str, warp_kind: str,
             factors: np.ndarray, pelvis_follows: bool = False) -> _Timing:
    """The warp through the target phases (methods "rhythm", "ratio", "shares", or no source): with sources on
    a smooth or paced warp, guarded against pops (warp.guarded_warp) and, for "rhythm", the blend whose rhythm
    is most the source's (rhythm.rhythm_choice); phase edits come after the guard."""
    guarded = warp_kind in ("smooth", "paced") and bool(sources)
    pop_check = None
    if guarded:
        moves = cycle_moves(input_cycle, input_rig)
        allowed = POP_GUARD * max([pop_ratio(m) for m in moves] +
                                  [pop_ratio(m) for s in sources for m in cycle_moves(s[0], s[1])])
        pop_check = (moves, allowed)
    # A paced warp reads the arcs as interpolants: built once for the several warps the guard (and
    # "rhythm") may try.
    arc_of = cyclic_arc if warp_kind == "paced" else (lambda arc: arc)
    setup = WarpSetup(aims.labels, aims.input_phases, aims.source_phase_list if sources else [], aims.reordered,
                      aims.input_knots, arc_of(aims.input_arc),
                      [(knots, arc_of(arc), weight) for knots, arc, weight in aims.paces], warp_kind, pop_check)
    chosen: dict = {}
    if method == "rhythm" and sources:
        chosen, best = rhythm_choice(aims.targets, aims.ratio_targets, aims.weights, sources, aims.correspondences,
                                     input_cycle, aims.input_arc, [arc for _, arc, _ in aims.paces], setup,
                                     pelvis_follows)
    else:
        best = guarded_warp(np.sum([wk * t for wk, t in zip(aims.weights, aims.targets)], axis=0), PACE_SHARE,
                            setup, None if guarded else factors)
    target, target_knots, warp = best.target, best.knots, best.warp
    if guarded and not np.allclose(factors, 1.0):
        # The pop guard judges the sources' timing alone; phase edits, the caller's own wish, come after it.
        target, target_knots, _, warp = phase_warp(best.phases, factors, aims.input_knots, setup.input_arc,
                                                   setup.paces, warp_kind, best.guard[1])
    return _Timing(warp_kind, best.warnings, best.guard, target, target_knots, warp, chosen)


def _arclength(aims: _Targets, sources: Sequence, factors: np.ndarray) -> _Timing:
    """Method "arclength": the baseline's own (linear) warp, phase edits stretching the phases it produced."""
    n_out = max(int(round(aims.total)), 2)
    out_times = np.arange(n_out + 1, dtype=float)
    warp = arclength_warp(aims.input_arc, sources, aims.weights, n_out)
    if not np.allclose(factors, 1.0):
        # Phase edits on top of the baseline: stretch the phases it produced.
        produced = np.diff(np.interp(aims.input_knots, warp, out_times))
        target = produced * factors
        n_out = max(int(round(target.sum())), 2)
        target = target * n_out / target.sum()
        out_times = np.arange(n_out + 1, dtype=float)
        warp = np.interp(out_times, np.concatenate([[0.0], np.cumsum(target)]), aims.input_knots)
    target_knots = np.interp(aims.input_knots, warp, np.arange(warp.size, dtype=float))
    return _Timing("linear", (), (None, 0.0), np.diff(target_knots), target_knots, warp, {})


def _sampled(input_cycle: Cycle, aims: _Targets, timing: _Timing, method: str, output_fps: float) -> TimingResult:
    """The input cycle sampled on the warp (root lerp, rotation slerp) as the re-timed loop, its key times
    where the warp puts them, and the bookkeeping."""
    warp = timing.warp
    n_out = warp.size - 1
    rotations, translations = with_wrap(input_cycle)
    rot, trans = sample_track(rotations, translations, warp[:-1])
    name = f"{input_cycle.motion.name}_retimed" if input_cycle.motion.name else "retimed"
    motion = Motion.from_pose(input_cycle.motion.skeleton, 1.0 / output_fps, rot, trans, name=name)
    target_times = timing.target_knots[:-1]
    keys = {k.label: k for k in input_cycle.keytimes}
    out_keys = [KeyTime(keys[x].kind, keys[x].foot, int(round(t)) % n_out) for x, t in zip(aims.labels, target_times)]
    out_cycle = Cycle(motion, input_cycle.foot, 0, n_out, out_keys, input_cycle.transform, input_cycle.root_joint, 0)
    mirrored = any(c.mirrored for c in aims.correspondences)
    return TimingResult(motion, out_cycle, tuple(aims.labels), out_keys, target_times, aims.input_phases,
                        aims.source_phases, timing.target, warp, method, aims.source_frames,
                        input_cycle.motion.fps, mirrored, aims.dropped, warp_kind=timing.warp_kind,
                        warnings=timing.warnings, reordered=aims.reordered, guard=timing.guard, rhythm=timing.chosen)
