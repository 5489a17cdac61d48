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

from typing import Sequence

import numpy as np

from locomotion.core.ops import sample_track
from locomotion.core.skeleton import Motion
from locomotion.errors import TransferError
from locomotion.gait.cycle import Cycle, KeyTime, with_wrap
from locomotion.gait.rig import BodyMeasures, Rig
from locomotion.quality.measures import cycle_moves, pop_ratio
from locomotion.transfer.match import match_keytimes, untied
from locomotion.transfer.phases import (
    arclength_warp,
    cumulative_arc,
    parse_stretch,
    phase_lengths,
    ratio_phases,
)
from locomotion.transfer.rhythm import rhythm_choice
from locomotion.transfer.options import METHODS, WARPS
from locomotion.transfer.types import TimingResult
from locomotion.transfer.warp import (
    PACE_SHARE,
    POP_GUARD,
    WarpSetup,
    cyclic_arc,
    guarded_warp,
    phase_warp,
)


def retime(input_cycle: Cycle, input_rig: Rig, input_body: BodyMeasures,
           sources: Sequence[tuple[Cycle, Rig, BodyMeasures, float]] = (), *, method: str = "rhythm",
           stretch: dict[str, float] | None = None, fps: float | None = None, warp: str = "paced") -> TimingResult:
    """Re-time the input loop cycle with the (weighted) timing of source cycles, then apply phase edits.

    With no source the input's own phase lengths are the target (phase edits only). method: "rhythm"
    (default: of blends of "shares" and "ratio", the one whose rhythm is most the source's, see rhythm.py),
    "shares" (the source's phase durations), "ratio" (the paper's Eq. 1) or "arclength" (the baseline).
    `warp`: "paced" (default: "smooth", paced inside each phase by the source's pelvis speed), "smooth"
    (monotone C1 through the key times, the phase shares bounded: see warp.py) or "linear" (Eq. 2:
    piecewise linear through the key times, unbounded).
    """
    if method not in METHODS:
        raise TransferError(f"unknown method {method!r}; use one of {', '.join(METHODS)}")
    if warp not in WARPS:
        raise TransferError(f"unknown warp {warp!r}; use one of {', '.join(WARPS)}")
    warp_kind = warp
    warnings: tuple[str, ...] = ()
    input_fps = input_cycle.motion.fps
    output_fps = float(fps) if fps else input_fps
    if not output_fps > 0:
        raise TransferError(f"output fps must be positive, got {fps!r}")
    weights = np.array([float(w) for *_, w in sources])
    if len(sources) and (not np.all(np.isfinite(weights)) or np.any(weights < 0) or weights.sum() <= 0):
        raise TransferError(f"timing weights must be non-negative with a positive sum, got {weights.tolist()}")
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
    if sources:
        targets, totals, source_phase_list, ratio_targets = [], [], [], []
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

    factors = parse_stretch(stretch, labels)
    n_out = max(int(round(total)), 2)
    out_times = np.arange(n_out + 1, dtype=float)
    input_knots = np.append(input_frames, float(n_in))
    reordered = tuple(x for x in labels if any(x in c.reordered for c in correspondences))
    guard: tuple[float | None, float] = (None, 0.0)
    chosen: dict = {}
    if method in ("rhythm", "ratio", "shares") or not sources:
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
        setup = WarpSetup(labels, input_phases, source_phase_list if sources else [], reordered, input_knots,
                           arc_of(input_arc), [(knots, arc_of(arc), weight) for knots, arc, weight in paces],
                           warp_kind, pop_check)
        if method == "rhythm" and sources:
            chosen, best = rhythm_choice(targets, ratio_targets, w, sources, correspondences, input_cycle, input_arc,
                                          [arc for _, arc, _ in paces], setup)
        else:
            best = guarded_warp(np.sum([wk * t for wk, t in zip(w, targets)], axis=0), PACE_SHARE, setup,
                                 None if guarded else factors)
        warnings, guard, target, warp = best.warnings, best.guard, best.target, best.warp
        target_knots, out_times = best.knots, best.out_times
        if guarded and not np.allclose(factors, 1.0):
            # The pop guard judges the sources' timing alone; phase edits, the caller's own wish, come after it.
            target, target_knots, out_times, warp = phase_warp(best.phases, factors, input_knots, setup.input_arc,
                                                                setup.paces, warp_kind, guard[1])
        n_out = out_times.size - 1
    else:
        warp_kind = "linear"   # the arc-length baseline is its own warp
        warp = arclength_warp(input_arc, sources, w, n_out)
        if not np.allclose(factors, 1.0):
            # Phase edits on top of the baseline: stretch the phases it produced.
            produced = np.diff(np.interp(input_knots, warp, out_times))
            target = produced * factors
            n_out = max(int(round(target.sum())), 2)
            target = target * n_out / target.sum()
            out_times = np.arange(n_out + 1, dtype=float)
            warp = np.interp(out_times, np.concatenate([[0.0], np.cumsum(target)]), input_knots)
        target_knots = np.interp(input_knots, warp, np.arange(warp.size, dtype=float))
        target = np.diff(target_knots)

    rotations, translations = with_wrap(input_cycle)
    rot, trans = sample_track(rotations, translations, warp[:-1])
    name = f"{input_cycle.motion.name}_retimed" if input_cycle.motion.name else "retimed"
    motion = Motion.from_pose(input_cycle.motion.skeleton, 1.0 / output_fps, rot, trans, name=name)
    target_times = target_knots[:-1]
    keys = {k.label: k for k in input_cycle.keytimes}
    out_keys = [KeyTime(keys[x].kind, keys[x].foot, int(round(t)) % n_out) for x, t in zip(labels, target_times)]
    out_cycle = Cycle(motion, input_cycle.foot, 0, n_out, out_keys, input_cycle.transform, input_cycle.root_joint, 0)
    mirrored = any(c.mirrored for c in correspondences)
    return TimingResult(motion, out_cycle, tuple(labels), out_keys, target_times, input_phases, source_phases,
                        target, warp, method, source_frames_total, input_fps, mirrored, dropped,
                        warp_kind=warp_kind, warnings=warnings, reordered=reordered, guard=guard, rhythm=chosen)


