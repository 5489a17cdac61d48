"""Locomotion along a ground path with a schedule of timing sources (paper V-2, plus foot locking).

Every timing source gives a loop cycle. Each cycle is made *in place*: its root keeps only
the sway and bob about the cycle's mean travel line (heading drift removed linearly), and
its forward progress is kept as a curve. Cycles share a canonical phase (piecewise linear
through common key times), so the output runs on one continuous phase U (cycles walked);
phase lengths and poses blend across a hand-over window. The root is then put at the arc
length walked so far, turned with the path tangent, and planted feet are held with IK.
"""
from __future__ import annotations

from typing import Callable, Sequence

import numpy as np
from scipy.spatial.transform import Rotation

from locomotion.core.kinematics import ancestors, global_pose
from locomotion.core.ops import smoothstep
from locomotion.core.quat import continuous, slerp
from locomotion.core.skeleton import Motion
from locomotion.errors import PathError, ScheduleError
from locomotion.gait.cycle import Cycle, parent_transform
from locomotion.gait.footlock import lock_path
from locomotion.gait.rig import find_rig, measure_body, signed_angle
from locomotion.path._json import finite_number
from locomotion.path.geometry import GroundPath, make_path, path_points  # noqa: F401  (service/budget.py)
from locomotion.path.inplace import common_knots, make_in_place, sample_cycle, with_knots
from locomotion.path.report import synthesis_report
from locomotion.path.schedule import Segment, parse_schedule
from locomotion.path.sources import CycleSource, retimed_cycles


# -------------------------------------------------------------------------------------- synthesis

def _segment_weights(bounds: np.ndarray, u: np.ndarray, half: float) -> np.ndarray:
    """(S, len(u)) partition of unity over segments with smooth hand-overs of half-width `half` (cycles)."""
    def up(x):
        return smoothstep((x + half) / (2 * half)) if half > 0 else (x >= 0).astype(float)
    starts = [up(u - b) for b in bounds[1:-1]]
    rises = [np.ones_like(u)] + starts
    falls = starts + [np.zeros_like(u)]
    return np.array([a - b for a, b in zip(rises, falls)])


def synthesize(input_motion: Motion, path: GroundPath | dict, schedule: list | Sequence[Segment],
               timing_clips: dict[str, Motion], *, foot_lock: bool = True, end: str = "finish",
               handover: float = 0.25, progress: Callable[[float, str], None] | None = None,
               cycle_source: CycleSource | None = None) -> tuple[Motion, dict]:
    """Walk `input_motion`'s skeleton along `path` with the schedule's timing sources; returns motion, report."""
    def tell(fraction: float, message: str) -> None:
        if progress is not None:
            progress(fraction, message)

    if end not in ("finish", "trim"):
        raise PathError(f"end must be 'finish' or 'trim', got {end!r}")
    if not (finite_number(handover) and handover >= 0):
        raise PathError(f"handover must be a non-negative number of seconds, got {handover!r}")
    tell(0.0, "reading path and schedule")
    rig = find_rig(input_motion.skeleton)
    in_pose = global_pose(input_motion)
    body = measure_body(input_motion, rig, in_pose)
    ground_path = path if isinstance(path, GroundPath) else make_path(path, body)
    segments = list(schedule) if schedule and isinstance(schedule[0], Segment) else parse_schedule(
        schedule, list(timing_clips))
    source = cycle_source or retimed_cycles(input_motion, timing_clips)

    tell(0.05, "loop cycles")
    mixes = [source(seg) for seg in segments]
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
    mix_matrix = np.zeros((len(segments), len(inplace)))
    for s, mix in enumerate(mixes):
        for cycle, w in mix.cycles:
            mix_matrix[s, index_of[id(cycle)]] += w
    strides = np.array([c.stride for c in inplace])
    frames_per_cycle = np.array([c.frames for c in inplace], dtype=float)
    seg_stride = mix_matrix @ strides
    if np.any(seg_stride <= 1e-6 * body.leg_length):
        bad = int(np.flatnonzero(seg_stride <= 1e-6 * body.leg_length)[0])
        raise ScheduleError(f"schedule segment {bad}: its timing cycle does not travel, so it cannot follow a path")

    # Segment bounds on the phase U (cycles walked), from each segment's own stride.
    length = ground_path.length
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
    half = min(0.5 * handover * input_motion.fps / float(frames_per_cycle.mean()),
               0.5 * float(np.min(np.diff(bounds)[:-1])) if len(segments) > 1 else 0.0)
    half = max(half, 0.0)

    def weights_at(u: np.ndarray) -> np.ndarray:
        return (_segment_weights(bounds_arr, u, half).T @ mix_matrix).T   # (C, len(u))

    tell(0.15, "time warp")
    total_u = bounds[-1] + 1.5
    cycles_count = int(np.ceil(total_u))
    u_knots = (np.arange(cycles_count)[:, None] + canonical[None, :-1]).ravel()
    u_knots = np.append(u_knots, float(cycles_count))
    piece_frames = np.array([np.diff(k) for k in knots])                      # (C, K-1)
    mid = 0.5 * (u_knots[:-1] + u_knots[1:])
    w_mid = weights_at(mid)
    piece_index = np.arange(mid.size) % piece_frames.shape[1]
    durations = np.sum(w_mid * piece_frames[:, piece_index], axis=0)
    t_knots = np.concatenate([[0.0], np.cumsum(durations)])
    t = np.arange(int(np.floor(t_knots[-1])) + 1, dtype=float)
    u = np.interp(t, t_knots, u_knots)
    whole = np.floor(u)
    frac = u - whole
    weights = weights_at(u)                                                   # (C, F)
    x = np.array([np.interp(frac, canonical, k) for k in knots])              # (C, F) cycle frames
    progress_c = np.array([whole * c.stride + np.interp(xc, np.arange(c.frames + 1), c.forward)
                           for c, xc in zip(inplace, x)])
    step = np.sum(weights[:, 1:] * np.diff(progress_c, axis=1), axis=0)
    s = np.concatenate([[0.0], np.cumsum(step)])

    # End: a whole cycle (finish) or a stance boundary (trim) nearest to where s reaches the path length.
    u_reach = float(np.interp(length, s, u)) if s[-1] >= length else float(u[-1])
    if end == "finish":
        u_end = max(1.0, float(np.round(u_reach)))
    else:
        boundaries = (np.arange(cycles_count)[:, None] + np.array([0.0] + [
            canonical[i] for i, lab in enumerate(_knot_labels(distinct[0], starts[0], knots[0]))
            if lab.startswith("SS_")])[None]).ravel()
        boundaries = boundaries[boundaries > 0]
        u_end = float(boundaries[np.argmin(np.abs(boundaries - u_reach))])
    count = int(np.searchsorted(u, u_end + 1e-9))
    count = max(min(count, u.size), 2)
    u, frac, weights, x, s = u[:count], frac[:count], weights[:, :count], x[:, :count], s[:count]

    tell(0.3, "blending poses")
    blended = None
    acc = np.zeros(count)
    lock = np.zeros((2, count))
    for c, (cycle, xc) in enumerate(zip(inplace, x)):
        wc = weights[c]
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

    tell(0.45, "placing on the path")
    up = body.up
    canonical_axis = np.zeros(3)
    canonical_axis[body.ground_axes[1]] = 1.0
    heading = signed_angle(np.broadcast_to(canonical_axis, (count, 3)), ground_path.tangent(s), up)
    turn = Rotation.from_rotvec(np.outer(heading, up))
    root_global_mat = turn.as_matrix() @ Rotation.from_quat(root_q).as_matrix()
    root_global_pos = turn.apply(root_p) + ground_path.position(s)
    r = distinct[0].root_joint
    parent_rot, parent_pos = parent_transform(input_motion, r)
    rotations = np.array(local)
    translations = np.array(local_trans)
    above = ancestors(input_motion.skeleton, r)
    rotations[:, above] = np.array(input_motion.rotations)[0, above]
    translations[:, above] = np.array(input_motion.translations)[0, above]
    rotations[:, r] = Rotation.from_matrix(parent_rot.T @ root_global_mat).as_quat()
    translations[:, r] = (root_global_pos - parent_pos) @ parent_rot
    rotations = continuous(rotations, axis=0)

    name = f"{input_motion.name}_path" if input_motion.name else "path"
    unlocked = Motion.from_pose(input_motion.skeleton, input_motion.frame_time, rotations, translations, name=name)
    tell(0.6, "foot locking")
    motion = unlocked
    if foot_lock:
        locked = lock_path(input_motion.skeleton, rig, body, rotations, translations, lock, heading)
        motion = Motion.from_pose(input_motion.skeleton, input_motion.frame_time, locked, translations, name=name)

    tell(0.8, "measuring")
    t_bounds = np.interp(np.minimum(bounds_arr, u[-1]), u, np.arange(count))
    qualities: list[dict] = []   # each distinct re-timed cycle's, in order of first use
    for mix in mixes:
        if mix.quality is not None and not any(q is mix.quality for q in qualities):
            qualities.append(mix.quality)
    report = synthesis_report(input_motion, motion, unlocked, foot_lock, rig, body, ground_path, segments, t_bounds,
                              timing_clips, frames_per_cycle, half, input_motion.fps, u_end, s, distinct, qualities)
    tell(1.0, "done")
    return motion, report


def _knot_labels(cycle: Cycle, start: int, knots: np.ndarray) -> list[str]:
    by_frame = {(k.frame - start) % cycle.frames: k.label for k in cycle.keytimes}
    return [by_frame.get(int(round(f)), "") if 0 < f < cycle.frames else "SS_start" for f in knots]
