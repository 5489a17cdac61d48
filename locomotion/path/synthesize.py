"""Locomotion along a ground path with a schedule of timing sources (paper V-2, plus foot locking).

Every timing source gives a loop cycle. Each cycle is made *in place*: its root keeps only
the sway and bob about the cycle's mean travel line (heading drift removed linearly), and
its forward progress is kept as a curve. Cycles share a canonical phase (piecewise linear
through common key times), so the output runs on one continuous phase U (cycles walked);
phase lengths and poses blend across a hand-over window. The root is then put at the arc
length walked so far, turned with the path tangent, and planted feet are held with IK.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable, Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from locomotion.core.kinematics import ancestors, global_pose
from locomotion.core.ops import smoothstep
from locomotion.core.quat import continuous, slerp
from locomotion.core.skeleton import Motion
from locomotion.errors import ScheduleError
from locomotion.gait.cycle import Cycle, parent_transform
from locomotion.gait.footlock import lock_path
from locomotion.gait.rig import BodyMeasures, Rig, find_rig, measure_body, signed_angle
from locomotion.path.geometry import GroundPath, make_path, path_points  # noqa: F401  (service/budget.py)
from locomotion.path.inplace import InPlace, common_knots, make_in_place, sample_cycle, with_knots
from locomotion.path.options import SynthesisOptions
from locomotion.path.report import synthesis_report
from locomotion.path.schedule import Segment, parse_schedule
from locomotion.path.sources import CycleSource, SegmentCycles, retimed_cycles


def synthesize(input_motion: Motion, path: GroundPath | dict, schedule: list | Sequence[Segment],
               timing_clips: dict[str, Motion], options: SynthesisOptions | None = None, *,
               progress: Callable[[float, str], None] | None = None, cycle_source: CycleSource | None = None,
               **changes: Any) -> tuple[Motion, dict]:
    """Walk `input_motion`'s skeleton along `path` with the schedule's timing sources; returns motion, report.

    path: a GroundPath or path JSON (geometry.make_path); schedule: Segments or schedule JSON naming clips of
    `timing_clips` (schedule.parse_schedule). options: the synthesis's choices (default SynthesisOptions());
    `changes` (foot_lock=, end=, handover=, mirror_half=) change some of them. cycle_source: the cycles each
    segment walks (sources.py; default the input's cycle re-timed by the segment's timing, mirror_half as
    the options say).
    """
    options = SynthesisOptions() if options is None else options
    if changes:
        options = options.with_(**changes)

    def tell(fraction: float, message: str) -> None:
        if progress is not None:
            progress(fraction, message)

    tell(0.0, "reading path and schedule")
    rig = find_rig(input_motion.skeleton)
    in_pose = global_pose(input_motion)
    body = measure_body(input_motion, rig, in_pose)
    ground_path = path if isinstance(path, GroundPath) else make_path(path, body)
    segments = list(schedule) if schedule and isinstance(schedule[0], Segment) else parse_schedule(
        schedule, list(timing_clips))
    source = cycle_source or retimed_cycles(input_motion, timing_clips, mirror_half=options.mirror_half)

    tell(0.05, "loop cycles")
    cycles = _distinct_cycles([source(seg) for seg in segments], body)
    phase = _segment_bounds(segments, cycles, ground_path.length, body, options.handover, input_motion.fps)
    tell(0.15, "time warp")
    walk = _ended(_time_warp(cycles, phase), cycles, phase, ground_path.length, options.end)
    tell(0.3, "blending poses")
    root_q, root_p, local, local_trans, lock = _blend_poses(cycles.inplace, walk)
    tell(0.45, "placing on the path")
    rotations, translations, heading = _place_on_path(input_motion, body, ground_path, cycles.distinct[0].root_joint,
                                                      root_q, root_p, local, local_trans, walk.s)
    tell(0.6, "foot locking")
    unlocked, motion = _locked(input_motion, rig, body, rotations, translations, lock, heading, options.foot_lock)
    tell(0.8, "measuring")
    t_bounds = np.interp(np.minimum(phase.bounds, walk.u[-1]), walk.u, np.arange(walk.u.size))
    report = synthesis_report(input_motion, motion, unlocked, options.foot_lock, rig, body, ground_path, segments,
                              t_bounds, timing_clips, cycles.frames_per_cycle, phase.half, input_motion.fps,
                              walk.u_end, walk.s, cycles.distinct, cycles.qualities)
    tell(1.0, "done")
    return motion, report


@dataclass(frozen=True)
class _Cycles:
    """The schedule's distinct loop cycles (in order of first use), made in place on one canonical phase.

    starts: the frame each cycle starts at (the first cycle's start foot landing); knots: per cycle, the frames
    of the key times all share (K,); canonical (K,): their mean place in a cycle, 0 ... 1; mix (S, C): how much
    each distinct cycle drives each segment; qualities: the re-timed cycles' quality blocks, in order of first use.
    """

    distinct: list[Cycle]
    starts: list[int]
    knots: list[np.ndarray]
    inplace: list[InPlace]
    canonical: np.ndarray
    mix: np.ndarray
    qualities: list[dict]

    @property
    def frames_per_cycle(self) -> np.ndarray:
        return np.array([c.frames for c in self.inplace], dtype=float)


def _distinct_cycles(mixes: list[SegmentCycles], body: BodyMeasures) -> _Cycles:
    """The distinct cycles of the segments' mixes, in place and rolled to start where the first one does."""
    distinct: list[Cycle] = []
    index_of: dict[int, int] = {}
    for mix in mixes:
        for cycle, _ in mix.cycles:
            if id(cycle) not in index_of:
                index_of[id(cycle)] = len(distinct)
                distinct.append(cycle)
    start_label = f"SS_{distinct[0].foot[0].upper()}"
    starts = [0 if c.foot == distinct[0].foot else
              next((k.frame for k in c.keytimes if k.label == start_label), 0) for c in distinct]
    knots = common_knots(distinct, starts)
    inplace = [with_knots(make_in_place(c, body, start_label), k) for c, k in zip(distinct, knots)]
    canonical = np.mean([k / k[-1] for k in knots], axis=0)
    # (S, C) how much each distinct cycle drives each segment.
    mix_matrix = np.zeros((len(mixes), len(inplace)))
    for s, mix in enumerate(mixes):
        for cycle, w in mix.cycles:
            mix_matrix[s, index_of[id(cycle)]] += w
    qualities: list[dict] = []
    for mix in mixes:
        if mix.quality is not None and not any(q is mix.quality for q in qualities):
            qualities.append(mix.quality)
    return _Cycles(distinct, starts, knots, inplace, canonical, mix_matrix, qualities)


@dataclass(frozen=True)
class _Phase:
    """Where the segments lie on the phase U (cycles walked): bounds (S + 1,) the segments' starts, the last
    np.inf (the last segment runs on); total: the cycles the schedule walks; half: the hand-over half-width
    (cycles); mix (S, C) as in _Cycles."""

    bounds: np.ndarray
    total: float
    half: float
    mix: np.ndarray

    @property
    def cycles_count(self) -> int:
        """The whole cycles the time warp lays out: 1.5 past the schedule's end, so that the end can be chosen."""
        return int(np.ceil(self.total + 1.5))

    def weights_at(self, u: np.ndarray) -> np.ndarray:
        """(C, len(u)) how much each distinct cycle drives phase u."""
        return (_segment_weights(self.bounds, u, self.half).T @ self.mix).T


def _segment_bounds(segments: Sequence[Segment], cycles: _Cycles, length: float, body: BodyMeasures,
                    handover: float, fps: float) -> _Phase:
    """Segment bounds on the phase U (cycles walked), from each segment's own stride, and the hand-over
    half-width: half of `handover` seconds, at most half the shortest segment but the last."""
    strides = np.array([c.stride for c in cycles.inplace])
    seg_stride = cycles.mix @ strides
    if np.any(seg_stride <= 1e-6 * body.leg_length):
        bad = int(np.flatnonzero(seg_stride <= 1e-6 * body.leg_length)[0])
        raise ScheduleError(f"schedule segment {bad}: its timing cycle does not travel, so it cannot follow a path")
    bounds = [0.0]
    walked = 0.0
    for s, seg in enumerate(segments):
        if seg.cycles is not None:
            count = seg.cycles
        elif seg.until is not None:
            count = max((seg.until * length - walked) / seg_stride[s], 0.0)
        else:
            count = max((length - walked) / seg_stride[s], 0.0)
        if s == len(segments) - 1:
            count = max(count, (length - walked) / seg_stride[s])
        walked += count * seg_stride[s]
        bounds.append(bounds[-1] + count)
    bounds_arr = np.array(bounds)
    bounds_arr[-1] = np.inf
    half = min(0.5 * handover * fps / float(cycles.frames_per_cycle.mean()),
               0.5 * float(np.min(np.diff(bounds)[:-1])) if len(segments) > 1 else 0.0)
    return _Phase(bounds_arr, bounds[-1], max(half, 0.0), cycles.mix)


def _segment_weights(bounds: np.ndarray, u: np.ndarray, half: float) -> np.ndarray:
    """(S, len(u)) partition of unity over segments with smooth hand-overs of half-width `half` (cycles)."""
    def up(x):
        return smoothstep((x + half) / (2 * half)) if half > 0 else (x >= 0).astype(float)
    starts = [up(u - b) for b in bounds[1:-1]]
    rises = [np.ones_like(u)] + starts
    falls = starts + [np.zeros_like(u)]
    return np.array([a - b for a, b in zip(rises, falls)])


@dataclass(frozen=True)
class _Walk:
    """The output's frames on the phase: u (F,) the cycles walked at each frame, weights (C, F) each distinct
    cycle's share, x (C, F) the frame of each cycle there, s (F,) the arc length walked; u_end: the cycles
    walked in all (once the end is chosen)."""

    u: np.ndarray
    weights: np.ndarray
    x: np.ndarray
    s: np.ndarray
    u_end: float = 0.0


def _time_warp(cycles: _Cycles, phase: _Phase) -> _Walk:
    """The time warp from output frames to the phase: each piece between phase knots lasts the blend of the
    cycles' frames for it; the arc length walked is the blend of the cycles' forward progress."""
    canonical, knots = cycles.canonical, cycles.knots
    cycles_count = phase.cycles_count
    u_knots = (np.arange(cycles_count)[:, None] + canonical[None, :-1]).ravel()
    u_knots = np.append(u_knots, float(cycles_count))
    piece_frames = np.array([np.diff(k) for k in knots])                      # (C, K-1)
    mid = 0.5 * (u_knots[:-1] + u_knots[1:])
    w_mid = phase.weights_at(mid)
    piece_index = np.arange(mid.size) % piece_frames.shape[1]
    durations = np.sum(w_mid * piece_frames[:, piece_index], axis=0)
    t_knots = np.concatenate([[0.0], np.cumsum(durations)])
    t = np.arange(int(np.floor(t_knots[-1])) + 1, dtype=float)
    u = np.interp(t, t_knots, u_knots)
    whole = np.floor(u)
    frac = u - whole
    weights = phase.weights_at(u)                                             # (C, F)
    x = np.array([np.interp(frac, canonical, k) for k in knots])              # (C, F) cycle frames
    progress_c = np.array([whole * c.stride + np.interp(xc, np.arange(c.frames + 1), c.forward)
                           for c, xc in zip(cycles.inplace, x)])
    step = np.sum(weights[:, 1:] * np.diff(progress_c, axis=1), axis=0)
    s = np.concatenate([[0.0], np.cumsum(step)])
    return _Walk(u, weights, x, s)


def _ended(walk: _Walk, cycles: _Cycles, phase: _Phase, length: float, end: str) -> _Walk:
    """The walk cut at its end: a whole cycle (finish) or a stance boundary (trim) nearest to where s reaches
    the path length (at least two frames)."""
    u, s = walk.u, walk.s
    u_reach = float(np.interp(length, s, u)) if s[-1] >= length else float(u[-1])
    if end == "finish":
        u_end = max(1.0, float(np.round(u_reach)))
    else:
        canonical = cycles.canonical
        boundaries = (np.arange(phase.cycles_count)[:, None] + np.array([0.0] + [
            canonical[i] for i, lab in enumerate(_knot_labels(cycles.distinct[0], cycles.starts[0], cycles.knots[0]))
            if lab.startswith("SS_")])[None]).ravel()
        boundaries = boundaries[boundaries > 0]
        u_end = float(boundaries[np.argmin(np.abs(boundaries - u_reach))])
    count = int(np.searchsorted(u, u_end + 1e-9))
    count = max(min(count, u.size), 2)
    return _Walk(u[:count], walk.weights[:, :count], walk.x[:, :count], s[:count], u_end)


def _knot_labels(cycle: Cycle, start: int, knots: np.ndarray) -> list[str]:
    by_frame = {(k.frame - start) % cycle.frames: k.label for k in cycle.keytimes}
    return [by_frame.get(int(round(f)), "") if 0 < f < cycle.frames else "SS_start" for f in knots]


def _blend_poses(inplace: list[InPlace], walk: _Walk) -> tuple[np.ndarray, ...]:
    """Root rotation and position, local rotations and translations, and foot-lock weights (2, F) at every
    output frame: the cycles' samples blended by their weights (rotations by slerp, one cycle at a time)."""
    count = walk.u.size
    blended = None
    acc = np.zeros(count)
    lock = np.zeros((2, count))
    for c, (cycle, xc) in enumerate(zip(inplace, walk.x)):
        wc = walk.weights[c]
        if not np.any(wc > 0):
            continue
        sample = sample_cycle(cycle, xc)
        lock += wc * sample[5]
        if blended is None:
            blended = list(sample[:4])
            acc = wc.copy()
            continue
        share = np.where(acc + wc > 0, wc / np.maximum(acc + wc, 1e-12), 0.0)
        blended[0] = slerp(blended[0], sample[0], share)
        blended[1] = blended[1] + (sample[1] - blended[1]) * share[:, None]
        blended[2] = slerp(blended[2], sample[2], np.broadcast_to(share[:, None], sample[2].shape[:2]))
        blended[3] = blended[3] + (sample[3] - blended[3]) * share[:, None, None]
        acc = acc + wc
    root_q, root_p, local, local_trans = blended
    return root_q, root_p, local, local_trans, lock


def _place_on_path(input_motion: Motion, body: BodyMeasures, ground_path: GroundPath, r: int, root_q: np.ndarray,
                   root_p: np.ndarray, local: np.ndarray, local_trans: np.ndarray,
                   s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Local rotations (F, J, 4) and translations (F, J, 3) of the walk on the path, and its heading (F,): the
    in-place root (joint r) turned with the path tangent and put at arc length s; the joints above it kept at
    the input's first frame."""
    count = s.size
    up = body.up
    canonical_axis = np.zeros(3)
    canonical_axis[body.ground_axes[1]] = 1.0
    heading = signed_angle(np.broadcast_to(canonical_axis, (count, 3)), ground_path.tangent(s), up)
    turn = Rotation.from_rotvec(np.outer(heading, up))
    root_global_mat = turn.as_matrix() @ Rotation.from_quat(root_q).as_matrix()
    root_global_pos = turn.apply(root_p) + ground_path.position(s)
    parent_rot, parent_pos = parent_transform(input_motion, r)
    rotations = np.array(local)
    translations = np.array(local_trans)
    above = ancestors(input_motion.skeleton, r)
    rotations[:, above] = np.array(input_motion.rotations)[0, above]
    translations[:, above] = np.array(input_motion.translations)[0, above]
    rotations[:, r] = Rotation.from_matrix(parent_rot.T @ root_global_mat).as_quat()
    translations[:, r] = (root_global_pos - parent_pos) @ parent_rot
    rotations = continuous(rotations, axis=0)
    return rotations, translations, heading


def _locked(input_motion: Motion, rig: Rig, body: BodyMeasures, rotations: np.ndarray, translations: np.ndarray,
            lock: np.ndarray, heading: np.ndarray, foot_lock: bool) -> tuple[Motion, Motion]:
    """The walk before the foot lock and after it (the same Motion when `foot_lock` is off)."""
    name = f"{input_motion.name}_path" if input_motion.name else "path"
    unlocked = Motion.from_pose(input_motion.skeleton, input_motion.frame_time, rotations, translations, name=name)
    motion = unlocked
    if foot_lock:
        locked = lock_path(input_motion.skeleton, rig, body, rotations, translations, lock, heading)
        motion = Motion.from_pose(input_motion.skeleton, input_motion.frame_time, locked, translations, name=name)
    return unlocked, motion
