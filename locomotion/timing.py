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

from dataclasses import dataclass, field, replace
from typing import Callable, NamedTuple, Sequence

import numpy as np
from scipy.optimize import isotonic_regression

from . import analysis
from .analysis import Analysis
from .contact import LEG_BOUND, SHIFT_BOUND, STRENGTHS, leg_joints, output_time
from .cycle import Cycle, KeyTime, mirrored_label, move_root, parent_transform, repeat, repeated_pose
from .footlock import lock_feet
from .keytimes import detect_keytimes
from .kinematics import Pose, joints_below
from .ops import sample_track
from .quat import continuous
from .rig import SIDES, BodyMeasures, Rig, RigError
from .skeleton import Motion
from .rhythm import BLENDS, PACE_SHARES, blend, cycle_rhythm, preference, rhythm
from .warp import (GUARD_STEPS, PACE_SHARE, POP_GUARD, WARPS, activity, check_phases, cyclic_arc, paced_warp,
                   pop_ratio, predicted_pop, smooth_warp, speed_range)

IN_PLACE_SPEED = 0.15   # leg lengths per second: below this a phase counts as walking on the spot
METHODS = ("rhythm", "shares", "ratio", "arclength")
LEG_METHODS = ("rhythm", "shares")   # the methods whose legs carry the source's contact timing (contact.py)


class TransferError(ValueError):
    """A transfer cannot be done; the message names the clip and what is wrong."""


@dataclass(frozen=True)
class Correspondence:
    """Matched key times: labels (input naming), frames in the input and the source cycle, each (K,)."""

    labels: tuple[str, ...]
    input_frames: np.ndarray
    source_frames: np.ndarray
    mirrored: bool = False
    dropped_input: tuple[str, ...] = ()
    dropped_source: tuple[str, ...] = ()
    reordered: tuple[str, ...] = ()   # key times whose order differs in the source: they meet halfway


@dataclass(frozen=True)
class TimingResult:
    """The re-timed loop cycle and its bookkeeping (phase lengths in frames of each clip's own fps).

    phase i runs from key time `labels[i]` to `labels[i + 1]` (the last one wraps to the cycle end).
    warp: (N_out + 1,) input-cycle time of every output frame (the last entry is the wrap).
    """

    motion: Motion
    cycle: Cycle
    labels: tuple[str, ...]
    keytimes: list[KeyTime]
    target_times: np.ndarray
    input_phases: np.ndarray
    source_phases: np.ndarray | None
    target_phases: np.ndarray
    warp: np.ndarray
    method: str
    source_frames: int | None
    input_fps: float
    mirrored: bool = False
    dropped: tuple[str, ...] = ()
    measured: dict = field(default_factory=dict)
    warp_kind: str = "linear"
    reordered: tuple[str, ...] = ()
    warnings: tuple[str, ...] = ()
    guard: tuple = (None, 0.0)   # (phase bound, pace share) the pop guard settled on (see warp.GUARD_STEPS)
    rhythm: dict = field(default_factory=dict)   # method "rhythm": the candidate chosen and its predicted rhythm
    leg_warps: dict = field(default_factory=dict)   # side -> (N_out + 1,) each leg's own warp (contact.py), if any
    contact: dict | None = None   # the feet's contact spans: input, planned and reached (contact.py)

    def report(self) -> dict:
        """JSON-ready summary: phases, frame counts, and key times measured on the output."""
        def rounded(values):
            return None if values is None else [round(float(v), 4) for v in values]
        measured = self.measured or {}
        return {"method": self.method, "labels": list(self.labels), "mirrored": self.mirrored,
                "dropped_keytimes": list(self.dropped), "reordered_keytimes": list(self.reordered),
                "input_phases": rounded(self.input_phases), "source_phases": rounded(self.source_phases),
                "target_phases": rounded(self.target_phases),
                "target_keytimes": rounded(self.target_times),
                "output_phases": measured.get("phases"), "output_keytimes": measured.get("keytimes"),
                "output_keytime_errors": measured.get("errors"),
                "expected_keytimes": measured.get("expected_keytimes"),
                "expected_keytime_errors": measured.get("errors_expected"),
                "output_frames": self.motion.frame_count, "source_frames": self.source_frames,
                "output_fps": round(self.motion.fps, 6),
                "warp": {"kind": self.warp_kind, "phase_bound": self.guard[0],
                         "pace_share": self.guard[1] if self.warp_kind == "paced" else None,
                         "speed_range": [round(v, 4) for v in speed_range(self.warp)]},
                "timing_warnings": list(self.warnings), "rhythm": self.rhythm or None, "contact": self.contact}

    def phase_factors(self) -> dict[str, float]:
        """Output phase length over input phase length (in seconds), by the label each phase starts at."""
        out_fps = self.motion.fps
        factors = {}
        for label, out, given in zip(self.labels, self.target_phases, self.input_phases):
            factors[label] = float(out / out_fps / max(given / self.input_fps, 1e-12))
        return factors


def analyse(motion: Motion, foot: str | None = None, what: str = "clip", mirror_half: bool = False) -> Analysis:
    """The clip's analysis with a loop cycle (on `foot` if given; from a mirrored half cycle where the clip
    holds no whole one and `mirror_half` is set), or TransferError naming `what`."""
    label = f"{what} {motion.name!r}" if motion.name else what
    try:
        result = analysis.analyse(motion, foot=foot, mirror_half=mirror_half)
    except (RigError, KeyError, ValueError) as error:
        raise TransferError(f"{label}: {error}") from None
    if result.cycle is None:
        raise TransferError(f"{label}: {result.cycle_error}")
    return result


TIE_SPREAD = 0.25   # frames between key times that fall on one frame, so the warp's knots stay apart


def _ties_ordered(keys: list, other_order: list[str], label_of) -> list:
    """`keys` (sorted by frame) with each run on one frame in the order its labels have in `other_order`."""
    rank = {label: k for k, label in enumerate(other_order)}
    return sorted(keys, key=lambda key: (key.frame, rank.get(label_of(key), len(rank))))


def _untied(frames: np.ndarray, cycle_frames: float) -> np.ndarray:
    """Frames (K,) starting at 0 with equal neighbours spread TIE_SPREAD apart, all kept before the cycle end."""
    out = np.asarray(frames, dtype=float).copy()
    for k in range(1, out.size):
        out[k] = max(out[k], out[k - 1] + TIE_SPREAD)
    for k in range(out.size - 1, 0, -1):
        upper = (cycle_frames if k == out.size - 1 else out[k + 1]) - TIE_SPREAD
        out[k] = max(min(out[k], upper), 0.0)
    return out


def _in_input_order(input_frames: np.ndarray, n_in: int, source_frames: np.ndarray, n_src: int) -> np.ndarray:
    """The source's key frames (K,) as a non-decreasing sequence in the input's key-time order.

    Each source frame is taken one cycle earlier or later where that puts it nearer its input key
    time's place in the cycle, then projected onto the nearest non-decreasing sequence (isotonic
    regression): key times whose order differs between the cycles meet halfway instead of being dropped.
    """
    unwrapped = _unwrapped(input_frames, n_in, source_frames, n_src)
    return np.clip(isotonic_regression(unwrapped).x, 0.0, float(n_src))


def _unwrapped(input_frames: np.ndarray, n_in: int, source_frames: np.ndarray, n_src: int) -> np.ndarray:
    """Source frames (K,), each a cycle earlier or later where that is nearer its input key time's place."""
    expected = np.asarray(input_frames, dtype=float) / max(n_in, 1) * n_src
    candidates = np.asarray(source_frames, dtype=float)[:, None] + n_src * np.array([-1.0, 0.0, 1.0])
    unwrapped = candidates[np.arange(candidates.shape[0]), np.argmin(np.abs(candidates - expected[:, None]), axis=1)]
    unwrapped[0] = 0.0
    return unwrapped


def match_keytimes(input_cycle: Cycle, source_cycle: Cycle) -> Correspondence:
    """Match the two cycles' key times by label; feet mirrored when the cycles start on different feet.

    Every key time both cycles have is kept. Where their orders differ (an ES of one foot before
    the other foot's SS in one cycle, after it in the other: double support in one, none in the
    other), a monotonic time warp cannot keep both orders: those key times take one output time,
    halfway between where the source puts them (see `_in_input_order`), and are listed as reordered.
    """
    mirrored = input_cycle.foot != source_cycle.foot
    input_keys, source_keys = list(input_cycle.keytimes), list(source_cycle.keytimes)
    if not input_keys or not source_keys:
        raise TransferError("a cycle has no key times")
    named = (lambda key: mirrored_label(key.label)) if mirrored else (lambda key: key.label)
    # Key times on one frame (an ES on the other foot's SS: no double support) have no order of their
    # own: take the other cycle's.
    input_keys = _ties_ordered(input_keys, [named(k) for k in source_keys], lambda key: key.label)
    source_keys = _ties_ordered(source_keys, [k.label for k in input_keys], named)
    a = [k.label for k in input_keys]
    b_raw = [k.label for k in source_keys]
    b = [mirrored_label(x) for x in b_raw] if mirrored else b_raw
    if a[0] != b[0]:
        raise TransferError(f"key times cannot be matched: the input cycle starts at {a[0]}, the source cycle at "
                            f"{b_raw[0]}{' (mirrored: ' + b[0] + ')' if mirrored else ''}; both must start at "
                            "the same key kind")
    source_frame = {label: key.frame for label, key in zip(b, source_keys)}
    kept = [k for k, label in enumerate(a) if label in source_frame]
    labels = [a[k] for k in kept]
    other_ss = f"SS_{'R' if a[0].endswith('L') else 'L'}"
    if other_ss in a and other_ss in b and other_ss not in labels or len(labels) < 2:
        raise TransferError(f"key times cannot be matched: input order {' '.join(a)} vs source order "
                            f"{' '.join(b)}{' (feet mirrored)' if mirrored else ''} share too few key times")
    input_frames = np.array([input_keys[k].frame for k in kept], dtype=float)
    raw = np.array([source_frame[label] for label in labels], dtype=float)
    ordered = _in_input_order(input_frames, input_cycle.frames, raw, source_cycle.frames)
    moved = np.abs(ordered - raw) % source_cycle.frames
    moved = np.minimum(moved, source_cycle.frames - moved) > 1e-6
    # A key time held at the cycle's end meets the next cycle's first one.
    moved[0] = bool(np.any(moved & (ordered >= source_cycle.frames - 1e-9)))
    reordered = tuple(label for label, flag in zip(labels, moved) if flag)
    dropped_a = tuple(x for x in a if x not in labels)
    dropped_b = tuple(raw_label for raw_label, label in zip(b_raw, b) if label not in labels)
    return Correspondence(tuple(labels), _untied(input_frames, input_cycle.frames),
                          _untied(ordered, source_cycle.frames), mirrored, dropped_a, dropped_b, reordered)


def phase_lengths(key_frames: np.ndarray, cycle_frames: int) -> np.ndarray:
    """(K,) frames between consecutive key times, the last wrapping to the cycle end."""
    return np.diff(np.append(np.asarray(key_frames, dtype=float), float(cycle_frames)))


def _extended_track(cycle: Cycle) -> tuple[np.ndarray, np.ndarray]:
    """Local rotations (N + 1, J, 4) and translations (N + 1, J, 3): the cycle plus its wrap frame."""
    motion = cycle.motion
    rotations = np.array(motion.rotations)
    translations = np.array(motion.translations)
    wrap_rot, wrap_trans = move_root(rotations[:1], translations[:1], cycle.root_joint,
                                     parent_transform(motion, cycle.root_joint), cycle.transform)
    rotations = continuous(np.concatenate([rotations, wrap_rot]), axis=0)
    return rotations, np.concatenate([translations, wrap_trans])


def cumulative_arc(cycle: Cycle, rig: Rig, body: BodyMeasures, pose: Pose | None = None) -> np.ndarray:
    """(N + 1,) pelvis ground-plane arc length from the cycle start, in leg lengths (last entry: the wrap)."""
    pose = cycle.pose if pose is None else pose
    pelvis = pose.positions[:, rig["pelvis"]]
    pelvis = np.vstack([pelvis, cycle.transform.apply(pelvis[:1])])
    steps = np.linalg.norm(np.diff(body.horizontal(pelvis), axis=0), axis=1) / body.leg_length
    return np.concatenate([[0.0], np.cumsum(steps)])


def arc_between(arc: np.ndarray, key_frames: np.ndarray) -> np.ndarray:
    """(K,) arc length of each phase from a cumulative arc (N + 1,) and key frames (K,)."""
    knots = np.append(np.asarray(key_frames, dtype=float), arc.size - 1.0)
    return np.diff(np.interp(knots, np.arange(arc.size), arc))


def ratio_phases(input_frames: np.ndarray, input_arc: np.ndarray, input_fps: float,
                 source_frames: np.ndarray, source_arc: np.ndarray, source_fps: float,
                 source_cycle_frames: int, output_fps: float) -> np.ndarray:
    """Eq. (1): target phase lengths ê (K,) in output frames.

    input_frames/source_frames: matched key frames (K,); *_arc: cumulative pelvis arc
    (N + 1,) in leg lengths; the output lasts the source cycle's duration.
    """
    e = phase_lengths(input_frames, input_arc.size - 1)
    o = arc_between(input_arc, input_frames)
    e_src = phase_lengths(source_frames, source_cycle_frames) / source_fps * output_fps
    o_src = arc_between(source_arc, source_frames)
    seconds_src = np.maximum(e_src / output_fps, 1e-9)
    seconds_in = np.maximum(e / input_fps, 1e-9)
    in_place = (o_src / seconds_src < IN_PLACE_SPEED) | (o / seconds_in < IN_PLACE_SPEED)
    e_hat = np.where(in_place, e_src, o * e_src / np.where(in_place, 1.0, o_src))
    total_frames = source_cycle_frames / source_fps * output_fps
    return total_frames * e_hat / max(float(e_hat.sum()), 1e-12)


def parse_stretch(stretch: dict[str, float] | None, labels: Sequence[str]) -> np.ndarray:
    """(K,) factors for the phases between consecutive labels from {"MS-ES": 1.5, "MS_L-ES_R": 2, ...}.

    "A-B" spans from key time A to the next key time B (cyclically), over as many phases as lie
    between; a kind without a foot ("MS-ES") means the same foot at both ends, for each foot.
    """
    factors = np.ones(len(labels))
    if not stretch:
        return factors
    count = len(labels)
    for spec, factor in stretch.items():
        parts = [part.strip().upper() for part in str(spec).split("-")]
        if len(parts) != 2 or not all(parts):
            raise TransferError(f"phase edit {spec!r}: expected START-END such as 'MS-ES' or 'MS_L-ES_R'")
        try:
            factor = float(factor)
        except (TypeError, ValueError):
            factor = float("nan")
        if not (np.isfinite(factor) and factor > 0):
            raise TransferError(f"phase edit {spec!r}: factor must be a positive number, got {factor!r}")
        start, end = parts
        if "_" in start and "_" in end:
            ends = [(start, end)]
        elif "_" not in start and "_" not in end:
            ends = [(f"{start}_{f}", f"{end}_{f}") for f in ("L", "R")]
        else:
            raise TransferError(f"phase edit {spec!r}: give a foot at both ends ('MS_L-ES_R') or at neither ('MS-ES')")
        mask = np.zeros(count, dtype=bool)
        for a, b in ends:
            if a not in labels or b not in labels:
                continue
            i = labels.index(a)
            for step in range(count):
                mask[(i + step) % count] = True
                if labels[(i + step + 1) % count] == b:
                    break
        if not mask.any():
            raise TransferError(f"phase edit {spec!r}: no such span in this cycle; its key times are "
                                f"{' '.join(labels)}")
        factors[mask] *= factor
    return factors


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
        input_frames = _untied(np.array([k.frame for k in input_cycle.keytimes], dtype=float), n_in)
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
            moves = _cycle_moves(input_cycle, input_rig)
            allowed = POP_GUARD * max([pop_ratio(m) for m in moves] +
                                      [pop_ratio(m) for s in sources for m in _cycle_moves(s[0], s[1])])
            pop_check = (moves, allowed)
        # A paced warp reads the arcs as interpolants: built once for the several warps the guard (and
        # "rhythm") may try.
        arc_of = cyclic_arc if warp_kind == "paced" else (lambda arc: arc)
        setup = _WarpSetup(labels, input_phases, source_phase_list if sources else [], reordered, input_knots,
                           arc_of(input_arc), [(knots, arc_of(arc), weight) for knots, arc, weight in paces],
                           warp_kind, pop_check)
        if method == "rhythm" and sources:
            chosen, best = _rhythm_choice(targets, ratio_targets, w, sources, correspondences, input_cycle, input_arc,
                                          [arc for _, arc, _ in paces], setup)
        else:
            best = _guarded_warp(np.sum([wk * t for wk, t in zip(w, targets)], axis=0), PACE_SHARE, setup,
                                 None if guarded else factors)
        warnings, guard, target, warp = best.warnings, best.guard, best.target, best.warp
        target_knots, out_times = best.knots, best.out_times
        if guarded and not np.allclose(factors, 1.0):
            # The pop guard judges the sources' timing alone; phase edits, the caller's own wish, come after it.
            target, target_knots, out_times, warp = _phase_warp(best.phases, factors, input_knots, setup.input_arc,
                                                                setup.paces, warp_kind, guard[1])
        n_out = out_times.size - 1
    else:
        warp_kind = "linear"   # the arc-length baseline is its own warp
        warp = _arclength_warp(input_arc, sources, w, n_out)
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

    rotations, translations = _extended_track(input_cycle)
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


@dataclass(frozen=True)
class _WarpSetup:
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


class _Warp(NamedTuple):
    """One guarded warp: the bounded target phases (K,) before phase edits, their warnings, the (bound, pace
    share) used, and `_phase_warp`'s target phases, knots (K + 1,), output times and warp (N_out + 1,)."""

    phases: np.ndarray
    warnings: tuple[str, ...]
    guard: tuple
    target: np.ndarray
    knots: np.ndarray
    out_times: np.ndarray
    warp: np.ndarray


def _guarded_warp(unbounded: np.ndarray, pace: float, setup: _WarpSetup, factors: np.ndarray | None) -> _Warp:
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
        target, knots, out_times, warp = _phase_warp(base, edit, setup.input_knots, setup.input_arc, setup.paces,
                                                     setup.warp_kind, share)
        if check is None or max(predicted_pop(m, warp) for m in check[0]) <= check[1]:
            break
    return _Warp(base, warnings, (bound, share), target, knots, out_times, warp)


def _rhythm_choice(targets: list, ratio_targets: list, w: np.ndarray, sources: Sequence, correspondences: Sequence,
                   input_cycle: Cycle, input_arc: np.ndarray, source_arcs: list,
                   setup: _WarpSetup) -> tuple[dict, _Warp]:
    """Method "rhythm": of the blends of the source's shares and Eq. (1) (with the default pacing), then of the
    pacing strengths for the best blend, the guarded warp whose predicted rhythm is most clearly the source's
    (see rhythm.py); its report entry and the warp."""
    shares = np.sum([wk * t for wk, t in zip(w, targets)], axis=0)
    ratio = np.sum([wk * t for wk, t in zip(w, ratio_targets)], axis=0)
    source = np.sum([wk * cycle_rhythm(s[0], arc, c.mirrored)
                     for wk, s, c, arc in zip(w, sources, correspondences, source_arcs)], axis=0)
    given = cycle_rhythm(input_cycle, input_arc)
    frames = np.arange(input_arc.size, dtype=float)
    best: tuple | None = None

    def consider(name: str, weight: float, pace: float) -> None:
        nonlocal best
        candidate = _guarded_warp(blend(shares, ratio, weight), pace, setup, None)
        predicted = rhythm(setup.labels, candidate.knots, np.interp(candidate.warp, frames, input_arc))
        score = preference(predicted, source, given)
        if best is None or score < best[0]:
            best = (score, candidate, {"blend": name, "pace": pace, "input": _listed(given),
                                       "source": _listed(source), "output": _listed(predicted)})

    for name, weight in BLENDS:
        consider(name, weight, PACE_SHARE)
    if setup.warp_kind == "paced":
        name = best[2]["blend"]
        for pace in PACE_SHARES:
            if pace != PACE_SHARE:
                consider(name, dict(BLENDS)[name], pace)
    return best[2], best[1]


def _listed(features: np.ndarray) -> list:
    """Rhythm features for a report (NaN as None)."""
    return [None if not np.isfinite(v) else round(float(v), 4) for v in features]


def _phase_warp(target: np.ndarray, factors: np.ndarray, input_knots: np.ndarray, input_arc: np.ndarray,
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


def _cycle_moves(cycle: Cycle, rig: Rig) -> tuple[np.ndarray, np.ndarray]:
    """(N,) per frame of a loop cycle (the last to the wrap included): the largest move of a joint below the
    pelvis relative to it, and the pelvis's own step (what quality.frame_change_ratio reads)."""
    motion = cycle.motion
    positions = cycle.pose.positions
    pelvis = rig["pelvis"]
    below = joints_below(motion.skeleton, pelvis)
    relative = positions[:, below] - positions[:, pelvis:pelvis + 1]
    track = np.vstack([positions[:, pelvis], cycle.transform.apply(positions[:1, pelvis])])
    return activity(relative), np.linalg.norm(np.diff(track, axis=0), axis=1)


def _arclength_warp(input_arc: np.ndarray, sources, weights: np.ndarray, n_out: int) -> np.ndarray:
    """Fig. 3/7 baseline: output frame with normalised source arc s samples the input where its arc is s."""
    out = np.arange(n_out + 1, dtype=float) / n_out
    s = np.zeros(n_out + 1)
    for (cycle, rig, body, _), wk in zip(sources, weights):
        arc = cumulative_arc(cycle, rig, body)
        s += wk * np.interp(out * (arc.size - 1), np.arange(arc.size), _normalised(arc))
    frames = np.arange(input_arc.size, dtype=float)
    return np.interp(s, _normalised(input_arc), frames)


def _normalised(arc: np.ndarray) -> np.ndarray:
    """Arc length scaled to [0, 1], strictly increasing (uniform time where the root stands still)."""
    uniform = np.linspace(0.0, 1.0, arc.size)
    if arc[-1] < 1e-6:
        return uniform
    return 0.99 * arc / arc[-1] + 0.01 * uniform


def _detected_events(cycle: Cycle, rig: Rig, body: BodyMeasures) -> dict[str, np.ndarray]:
    """Key times detected on three copies of a loop cycle, label -> frames relative to the middle copy."""
    # The copies' pose follows from the cycle's own by the ground transform: one cycle of kinematics, not three
    # (and the cycle's own, which the foot lock or the arc lengths have computed already).
    pose = repeated_pose(cycle, cycle.pose, 3)
    # Detection reads that pose; of the motion it needs only the skeleton, frame rate, length and the toes'
    # local offsets, which all copies share: tiled channels stand in for repeat(cycle, 3), whose Euler
    # round trip of the root-motion joint cost a third of the detection.
    tripled = cycle.motion.with_channels(np.tile(cycle.motion.channels, (3, 1)))
    keytimes = detect_keytimes(tripled, rig, body, pose=pose)
    events: dict[str, list[int]] = {}
    for s in keytimes.stances:
        for kind, frame in (("SS", s.ss), ("MS", s.ms), ("ES", s.es)):
            events.setdefault(f"{kind}_{s.foot[0].upper()}", []).append(frame - cycle.frames)
    return {label: np.array(frames, dtype=float) for label, frames in events.items()}


def _nearest(events: dict[str, np.ndarray], labels: Sequence[str], targets: Sequence[float],
             frames: int) -> list[float | None]:
    found = []
    for label, target in zip(labels, targets):
        candidates = events.get(label, np.zeros(0))
        if candidates.size == 0:
            found.append(None)
            continue
        # Cyclic distance: a key time on the seam may be detected a frame before the cycle's end.
        offsets = (candidates - target + 0.5 * frames) % frames - 0.5 * frames
        best = float(offsets[np.argmin(np.abs(offsets))])
        found.append(round(target + best, 6) if abs(best) <= 0.25 * frames else None)
    return found


def measure_output(result: TimingResult, input_cycle: Cycle, rig: Rig, body: BodyMeasures,
                   input_events: dict[str, np.ndarray] | None = None) -> dict:
    """Key times detected on the looped output, against Eq. (1)'s targets and against the key times
    detected the same way on the looped input cycle carried through the time warp (`expected`):
    the latter cancels what the detector itself moves when a cycle is looped. `input_events`
    (`_detected_events` of the input cycle) saves detecting them again."""
    n = result.motion.frame_count
    found = _nearest(_detected_events(result.cycle, rig, body), result.labels, result.target_times, n)
    input_keys = {k.label: k.frame for k in input_cycle.keytimes}
    if input_events is None:
        input_events = _detected_events(input_cycle, rig, body)
    input_found = _nearest(input_events, result.labels, [input_keys[x] for x in result.labels], input_cycle.frames)
    out_frames = np.arange(result.warp.size, dtype=float)
    expected = [None if f is None else
                (output_time(result.leg_warps[_side_of(x)], input_cycle.frames, f) if result.leg_warps else
                 float(np.interp(f % input_cycle.frames, result.warp, out_frames)))
                for x, f in zip(result.labels, input_found)]
    phases = None
    if all(f is not None for f in found):
        phases = [round(float(v), 4) for v in phase_lengths(np.array(found), n)]
    return {"keytimes": found, "phases": phases,
            "expected_keytimes": [None if e is None else round(e, 4) for e in expected],
            "errors": [None if f is None else round(f - t, 4) for f, t in zip(found, result.target_times)],
            "errors_expected": [None if f is None or e is None else round(f - e, 4) for f, e in zip(found, expected)]}


def _side_of(label: str) -> str:
    """The leg whose motion places a key time: its own foot's, but MS is the other foot's swing peak."""
    left = label.endswith("_L") != label.startswith("MS")
    return "left" if left else "right"


def _legs_pop_guard(cycle: Cycle, rig: Rig, sources: Sequence[Analysis]) -> tuple[dict, float]:
    """contact.retime_legs's pop guard: the input cycle's per-frame moves (N,) of each leg's joints and of the rest
    of the body relative to the pelvis, and POP_GUARD x the largest frame-change ratio of input and sources."""
    positions = cycle.pose.positions
    pelvis = rig["pelvis"]
    below = [j for j in joints_below(cycle.motion.skeleton, pelvis) if j != pelvis]
    legs = {side: leg_joints(cycle, rig, side) for side in SIDES}
    rest = [j for j in below if not any(j in joints for joints in legs.values())]
    moves = {name: activity(positions[:, joints] - positions[:, pelvis:pelvis + 1])
             for name, joints in [*legs.items(), ("body", rest or [pelvis])]}
    allowed = POP_GUARD * max([pop_ratio(_cycle_moves(cycle, rig)[0])]
                              + [pop_ratio(_cycle_moves(s.cycle, s.rig)[0]) for s in sources])
    return moves, allowed


class _LegSetup(NamedTuple):
    """What contact.retime_legs reads that does not depend on how far the legs go: each foot's span in the input
    and on the output as planned, the input's planted-ankle flags, each leg's swing-peak anchor, the input's
    rotation track (N + 1, J, 4) and the pop guard."""

    input_spans: dict
    planned: dict
    ankle_planted: dict
    anchors: dict
    track: np.ndarray
    pop_guard: tuple


def _leg_setup(result: TimingResult, target: Analysis, analysed: Sequence[Analysis], weights: np.ndarray) -> _LegSetup:
    """The sources' contact spans planned on the output cycle (contact.planned_spans) and the rest of _LegSetup."""
    from .contact import cycle_spans, key_map, looped_feet, planned_spans
    from .keytimes import KeyTimeParams, planted_flags

    cycle, rig, body = target.cycle, target.rig, target.body
    n_in, n_out = cycle.frames, result.motion.frame_count
    spans, maps = [], []
    for source in analysed:
        matched = match_keytimes(cycle, source.cycle)
        found = cycle_spans(source.cycle, source.rig, source.body)
        spans.append({"left": found["right"], "right": found["left"]} if matched.mirrored else found)
        by_label = dict(zip(matched.labels, matched.source_frames))
        shared = [k for k, x in enumerate(result.labels) if x in by_label]
        maps.append(key_map(np.array([by_label[result.labels[k]] for k in shared]), result.target_times[shared],
                            source.cycle.frames, n_out))
    input_spans = cycle_spans(cycle, rig, body)
    planned = planned_spans(spans, maps, [s.cycle.frames for s in analysed], weights / weights.sum(), n_out)
    flags = {side: planted_flags(looped_feet(cycle, rig, side), body, cycle.motion.fps,
                                 KeyTimeParams())[0][n_in:2 * n_in] for side in SIDES}
    body_times = dict(zip(result.labels, result.target_times))
    # MS is the other foot's swing peak: each leg's swing peak stays where the body's warp puts it.
    anchors = {side: body_times.get(f"MS_{'R' if side == 'left' else 'L'}") for side in SIDES}
    return _LegSetup(input_spans, planned, flags, anchors, _extended_track(cycle)[0],
                     _legs_pop_guard(cycle, rig, analysed))


def retime_legs_to_sources(result: TimingResult, target: Analysis, setup: _LegSetup,
                           strengths: Sequence[float] = STRENGTHS) -> tuple[TimingResult, dict | None]:
    """Each leg on its own warp so each foot's contact span takes the sources' share and place (contact.py), and
    each foot's FootPlan for the foot lock (the result unchanged and None when a foot has no clear contact span
    in the input or a source). `strengths`: how far toward the sources' timing the legs may go, tried in turn."""
    from .contact import retime_legs
    from .succession import with_rotations

    cycle, rig, body = target.cycle, target.rig, target.body
    n_in, n_out = cycle.frames, result.motion.frame_count
    input_spans, planned = setup.input_spans, setup.planned
    legs = retime_legs(cycle, rig, body, result.motion.rotations, setup.track, result.warp, input_spans, planned,
                       setup.ankle_planted, setup.pop_guard, setup.anchors, strengths)
    if legs is None:
        return result, None
    joints = sorted({j for side in SIDES for j in leg_joints(cycle, rig, side)})
    motion = with_rotations(result.motion, joints, legs.rotations)
    keys = {k.label: k for k in cycle.keytimes}
    times = np.array([output_time(legs.warps[_side_of(x)], n_in, keys[x].frame) for x in result.labels])
    out_keys = [KeyTime(keys[x].kind, keys[x].foot, int(round(t)) % n_out) for x, t in zip(result.labels, times)]
    out_cycle = replace(result.cycle, motion=motion, keytimes=out_keys)

    def listed(found: dict) -> dict:
        return {side: None if span is None else [round(span.start, 3), round(span.length, 3)]
                for side, span in found.items()}
    contact = {"input": listed(input_spans), "planned": listed(planned), "reached": listed(legs.reached),
               "frames": n_out, "strength": legs.strength}
    warnings = []
    if legs.strength < 1.0:
        warnings.append(f"legs: each leg went {legs.strength:.0%} of the way to the source's contact timing (the "
                        f"guards: a pop, a foot more than {SHIFT_BOUND:g} leg lengths from its leg's own pose, or "
                        "foot skate)")
    for side in SIDES:
        if legs.strength == 1.0 and abs(legs.reached[side].length - planned[side].length) > 1.0:
            warnings.append(f"legs: the {side} foot is down {legs.reached[side].length:.0f} of {n_out} frames where "
                            f"the source's share gives {planned[side].length:.0f} (a leg's stance or swing changes "
                            f"at most {LEG_BOUND:g}x against the body's warp)")
    return replace(result, motion=motion, cycle=out_cycle, keytimes=out_keys, target_times=times,
                   leg_warps=legs.warps, contact=contact, warnings=result.warnings + tuple(warnings)), legs.plans


SKATE_GUARD = 1.1   # legs on warps of their own keep the locked output's foot skate within this x the input cycle's
SKATE_FLOOR = 0.02  # ... or within this many leg lengths per second (a clean input slides not at all; 1.8 cm/s at 1 m)


def _legs_locked(result: TimingResult, target: Analysis, analysed: Sequence[tuple[Analysis, float]]
                 ) -> tuple[TimingResult, TimingResult, dict, dict | None]:
    """retime_legs_to_sources, then the foot lock; where the locked cycle's foot skate passes SKATE_GUARD x the
    input cycle's (and SKATE_FLOOR), the legs go less far toward the sources (the next STRENGTHS). The locked
    and unlocked results, the lock's report and the feet's plans (None: one warp)."""
    from .metrics import foot_skate

    setup = _leg_setup(result, target, [a for a, _ in analysed], np.array([w for _, w in analysed], dtype=float))
    rig, body = target.rig, target.body
    allowed = max(SKATE_GUARD * foot_skate(repeat(target.cycle, 3), rig, body), SKATE_FLOOR)
    strengths = STRENGTHS
    while True:
        legged, plans = retime_legs_to_sources(result, target, setup, strengths)
        locked, foot_lock = lock_feet(legged.cycle, rig, body, plans)
        done = replace(legged, motion=locked, cycle=replace(legged.cycle, motion=locked))
        strength = legged.contact["strength"] if plans is not None else 0.0
        if plans is None or strength == 0.0 or foot_skate(repeat(done.cycle, 3), rig, body) <= allowed:
            return done, legged, foot_lock, plans
        strengths = tuple(s for s in STRENGTHS if s < strength)
        note = (f"legs: at {strength:.0%} of the way to the source's contact timing the feet skated past "
                f"{SKATE_GUARD:g}x the input's")
        result = replace(result, warnings=result.warnings + (note,))


def transfer(input_motion: Motion, sources: list[tuple[Motion, float]], *, method: str = "rhythm",
             shift: bool = True, scale: bool = True, cycles: int = 1, stretch: dict[str, float] | None = None,
             fps: float | None = None, progress: Callable[[float, str], None] | None = None,
             measure: bool = True, lock: bool = True, succession: str = "natural",
             warp: str = "paced", mirror_half: bool = False, legs: bool = True) -> tuple[Motion, dict]:
    """Re-time `input_motion` with the weighted timing of `sources`: global then upper-body transfer, repeated.

    succession: "natural" (coordination.py) or "paper" (succession.py, Eq. 3-4 read literally);
    method and warp: see retime; mirror_half: clips without a whole gait cycle loop a half cycle
    and its mirror, with a warning; legs (methods rhythm and shares, smooth or paced warp, no phase edits):
    each leg on a warp of its own so each foot's contact takes the sources' share (contact.py). The
    report's `quality` block judges the output (None when `measure` is False).
    """
    from .coordination import SUCCESSION_METHODS, upper_body
    from .quality import quality_of_transfer

    def tell(fraction: float, message: str) -> None:
        if progress is not None:
            progress(fraction, message)

    if cycles < 1:
        raise TransferError(f"cycles must be at least 1, got {cycles}")
    if succession not in SUCCESSION_METHODS:
        raise TransferError(f"unknown succession {succession!r}; use one of {', '.join(SUCCESSION_METHODS)}")
    tell(0.0, "analysing the input")
    target = analyse(input_motion, what="input", mirror_half=mirror_half)
    analysed = []
    for k, (motion, weight) in enumerate(sources):
        tell(0.1 + 0.4 * k / max(len(sources), 1), f"analysing timing source {k + 1}")
        what = f"timing source {k + 1}"
        try:
            analysis = analyse(motion, foot=target.cycle.foot, what=what, mirror_half=mirror_half)
        except TransferError:
            analysis = analyse(motion, what=what, mirror_half=mirror_half)   # other foot only: mirrored feet
        analysed.append((analysis, weight))
    tell(0.5, "global timing transfer")
    result = retime(target.cycle, target.rig, target.body,
                    [(a.cycle, a.rig, a.body, w) for a, w in analysed], method=method, stretch=stretch, fps=fps,
                    warp=warp)
    plans = None
    foot_lock = None
    unlocked = result
    # The legs carry the sources' contact shares: not under phase edits (the caller's own timing) nor unlocked.
    if legs and lock and analysed and method in LEG_METHODS and result.warp_kind != "linear" and not stretch:
        tell(0.6, "re-timing the legs and locking planted feet")
        result, unlocked, foot_lock, plans = _legs_locked(result, target, analysed)
    elif lock:
        tell(0.6, "locking planted feet")
        locked, foot_lock = lock_feet(result.cycle, target.rig, target.body)
        result = replace(result, motion=locked, cycle=replace(result.cycle, motion=locked))
    tell(0.7, "upper-body timing transfer")
    upper = upper_body(result, target, [(a, w) for a, w in analysed], method=succession, shift=shift, scale=scale)
    cycle = upper.cycle
    global_errors = None
    if measure:
        tell(0.85, "measuring the output")
        try:
            input_events = _detected_events(target.cycle, target.rig, target.body)
            measured = measure_output(result, target.cycle, target.rig, target.body, input_events)
            # The foot lock holds ankles still, which can move where the detector sees a foot lift:
            # the time warp itself is judged before it, unless the legs are on warps of their own, which only
            # the lock makes whole.
            global_errors = (measure_output(unlocked, target.cycle, target.rig, target.body, input_events)["errors"]
                             if lock and plans is None else measured["errors"])
        except (ValueError, IndexError) as error:
            measured = {"keytimes": None, "phases": None, "error": str(error)}
        result = replace(result, measured=measured)
    output = repeat(cycle, cycles) if cycles > 1 else cycle.motion
    report = result.report()
    report["upper_body"] = upper.report
    report["succession"] = succession
    # The quality block measures the output like the key times do: measure=False (speed runs) skips both.
    report["quality"] = (quality_of_transfer(target, [a for a, _ in analysed], cycle, result.phase_factors(),
                                             list(result.warnings)) if measure else None)
    report["global_keytime_errors"] = global_errors
    report["cycles"] = cycles
    report["foot_lock"] = foot_lock
    report["input_cycle"] = target.cycle.to_dict()
    report["source_cycles"] = [a.cycle.to_dict() for a, _ in analysed]
    report["weights"] = [float(w) for _, w in analysed]
    # For plots: the clips' frame rates, the input-cycle frame every output frame samples (+ the wrap),
    # and the output cycle's ground transform (to lay copies of it end to end).
    report["input_fps"] = round(input_motion.fps, 6)
    report["source_fps"] = [round(a.motion.fps, 6) for a, _ in analysed]
    report["time_warp"] = [round(float(v), 4) for v in result.warp]
    # Each leg's own warp (contact.py), the same way: the input-cycle time its joints play at every output frame.
    report["leg_warps"] = {side: [round(float(v), 4) for v in warp] for side, warp in result.leg_warps.items()} or None
    report["loop_transform"] = {"root_joint": input_motion.skeleton.names[cycle.root_joint],
                                "rotation_vector": [round(float(v), 8) for v in cycle.transform.rotation.as_rotvec()],
                                "pivot": [round(float(v), 6) for v in cycle.transform.pivot],
                                "shift": [round(float(v), 6) for v in cycle.transform.shift]}
    report["warnings"] = [f"{what}: {cycle.reason}" for what, cycle in
                          [("input", target.cycle)] + [(f"timing source {k + 1}", a.cycle)
                                                       for k, (a, _) in enumerate(analysed)] if cycle.mirrored]
    tell(1.0, "done")
    return output, report
