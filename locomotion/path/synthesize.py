"""Locomotion along a ground path with a schedule of timing sources (paper V-2, plus foot locking).

Every timing source gives a loop cycle. Each cycle is made *in place*: its root keeps only
the sway and bob about the cycle's mean travel line (heading drift removed linearly), and
its forward progress is kept as a curve. Cycles share a canonical phase (piecewise linear
through common key times), so the output runs on one continuous phase U (cycles walked);
phase lengths and poses blend across a hand-over window. The root is then put at the arc
length walked so far, turned with the path tangent, and planted feet are held with IK.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable, Sequence

import numpy as np
from scipy.ndimage import uniform_filter1d
from scipy.spatial.transform import Rotation

from locomotion.core.ik import solve_leg
from locomotion.core.kinematics import forward_kinematics, global_pose
from locomotion.core.ops import smoothstep
from locomotion.core.quat import continuous, slerp
from locomotion.core.skeleton import Motion
from locomotion.errors import PathError, ScheduleError
from locomotion.gait.cycle import Cycle, parent_transform
from locomotion.gait.keytimes import Stance, detect_keytimes
from locomotion.gait.loop import build_cycle
from locomotion.gait.rig import SIDES, BodyMeasures, Rig, find_rig, measure_body, signed_angle
from locomotion.quality.measures import frame_moves as frame_jumps
from locomotion.quality.skate import distance_to_track, foot_skate

CORNER_RADIUS = 2.0       # leg lengths: polyline corners are rounded at this radius where segments allow
HEEL_OFF = 0.015           # leg lengths the ankle rises above its landing height before the foot turns on the toe
SAMPLE_SPACING = 0.02     # leg lengths between dense path samples


# ---------------------------------------------------------------------------------------------- path

@dataclass(frozen=True)
class GroundPath:
    """A ground-plane curve by dense samples: `samples` (M, 3) with the up component 0, `arc` (M,) cumulative
    arc length from 0 to `length`, clip units. Beyond the ends it continues straight along the end tangents."""

    samples: np.ndarray
    arc: np.ndarray
    up_axis: int

    @property
    def length(self) -> float:
        return float(self.arc[-1])

    def _end_tangents(self) -> tuple[np.ndarray, np.ndarray]:
        t = np.gradient(self.samples, self.arc, axis=0)
        return _unit(t[0]), _unit(t[-1])

    def tangent(self, s: np.ndarray) -> np.ndarray:
        """(N, 3) unit tangents at arc lengths s (N,)."""
        s = np.clip(np.asarray(s, dtype=float), 0.0, self.length)
        t = np.gradient(self.samples, self.arc, axis=0)
        out = np.stack([np.interp(s, self.arc, t[:, a]) for a in range(3)], axis=-1)
        return _unit(out)

    def position(self, s: np.ndarray) -> np.ndarray:
        """(N, 3) points at arc lengths s (N,), extrapolated straight past the ends."""
        s = np.asarray(s, dtype=float)
        inside = np.clip(s, 0.0, self.length)
        out = np.stack([np.interp(inside, self.arc, self.samples[:, a]) for a in range(3)], axis=-1)
        first, last = self._end_tangents()
        out += np.minimum(s, 0.0)[:, None] * first + np.maximum(s - self.length, 0.0)[:, None] * last
        return out


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def _catmull_rom(points: np.ndarray, spacing: float) -> np.ndarray:
    """Centripetal Catmull-Rom through (P, 2) points (ends padded by reflection), densely sampled."""
    padded = np.vstack([2 * points[0] - points[1], points, 2 * points[-1] - points[-2]])
    pieces = []
    for i in range(1, len(padded) - 2):
        p0, p1, p2, p3 = padded[i - 1:i + 3]
        t0 = 0.0
        t1 = t0 + np.linalg.norm(p1 - p0) ** 0.5
        t2 = t1 + np.linalg.norm(p2 - p1) ** 0.5
        t3 = t2 + np.linalg.norm(p3 - p2) ** 0.5
        count = max(8, int(np.ceil(np.linalg.norm(p2 - p1) / spacing)))
        t = np.linspace(t1, t2, count, endpoint=False)[:, None]
        a1 = (t1 - t) / (t1 - t0) * p0 + (t - t0) / (t1 - t0) * p1
        a2 = (t2 - t) / (t2 - t1) * p1 + (t - t1) / (t2 - t1) * p2
        a3 = (t3 - t) / (t3 - t2) * p2 + (t - t2) / (t3 - t2) * p3
        b1 = (t2 - t) / (t2 - t0) * a1 + (t - t0) / (t2 - t0) * a2
        b2 = (t3 - t) / (t3 - t1) * a2 + (t - t1) / (t3 - t1) * a3
        pieces.append((t2 - t) / (t2 - t1) * b1 + (t - t1) / (t2 - t1) * b2)
    pieces.append(points[-1:])
    return np.vstack(pieces)


def _rounded_polyline(points: np.ndarray, radius: float, spacing: float) -> np.ndarray:
    """Polyline through (P, 2) points with each corner replaced by a circular arc of `radius`, shrunk so
    that an arc takes at most half of either neighbouring segment."""
    lengths = np.linalg.norm(np.diff(points, axis=0), axis=1)
    out = [points[:1]]
    for i in range(1, len(points) - 1):
        into = (points[i] - points[i - 1]) / lengths[i - 1]
        out_of = (points[i + 1] - points[i]) / lengths[i]
        turn = float(np.arctan2(into[0] * out_of[1] - into[1] * out_of[0], np.dot(into, out_of)))
        if abs(turn) < 1e-6:
            continue
        half = np.tan(abs(turn) / 2)
        reach = min(radius * half, 0.5 * lengths[i - 1], 0.5 * lengths[i])
        r = reach / half
        start = points[i] - into * reach
        normal = np.array([-into[1], into[0]]) * np.sign(turn)
        centre = start + normal * r
        count = max(4, int(np.ceil(r * abs(turn) / spacing)))
        angles = np.linspace(0.0, turn, count + 1)
        offset = start - centre
        cos, sin = np.cos(angles)[:, None], np.sin(angles)[:, None]
        arc = centre + cos * offset + sin * np.stack([-offset[1], offset[0]])[None]
        out.append(arc)
    out.append(points[-1:])
    return _densify(np.vstack(out), spacing)


def _densify(points: np.ndarray, spacing: float) -> np.ndarray:
    """The (P, 2) polyline with its long straight pieces cut into steps of at most `spacing`."""
    steps = np.maximum(np.ceil(np.linalg.norm(np.diff(points, axis=0), axis=1) / spacing).astype(int), 1)
    pieces = [points[k] + (points[k + 1] - points[k]) * (np.arange(n) / n)[:, None] for k, n in enumerate(steps)]
    return np.vstack(pieces + [points[-1:]])


def _finite_float(value) -> bool:
    """A JSON number that is a finite float (not a bool, NaN, infinity or an integer past float range)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return bool(np.isfinite(float(value)))
    except OverflowError:
        return False


def path_points(spec: dict) -> tuple[np.ndarray, str, bool]:
    """The (P, 2) points, units and smoothing of path JSON, validated (PathError says what is wrong)."""
    if not isinstance(spec, dict):
        raise PathError(f"path must be an object with 'points', got {type(spec).__name__}")
    unknown = set(spec) - {"points", "units", "smooth"}
    if unknown:
        raise PathError(f"path: unknown field(s) {', '.join(sorted(map(str, unknown)))}")
    raw = spec.get("points")
    if not isinstance(raw, list) or len(raw) < 2:
        raise PathError("path 'points' must be a list of at least two [a, b] pairs")
    for k, p in enumerate(raw):
        if not isinstance(p, (list, tuple)) or len(p) != 2 or not all(_finite_float(v) for v in p):
            raise PathError(f"path point {k}: expected [a, b] with two finite numbers, got {p!r}"[:200])
    units = spec.get("units", "clip")
    if units not in ("clip", "leg"):
        raise PathError(f"path 'units' must be 'clip' or 'leg', got {units!r}")
    smooth = spec.get("smooth", False)
    if not isinstance(smooth, bool):
        raise PathError(f"path 'smooth' must be true or false, got {smooth!r}")
    return np.asarray(raw, dtype=float).reshape(-1, 2), units, smooth


def make_path(spec: dict, body: BodyMeasures, corner_radius: float = CORNER_RADIUS) -> GroundPath:
    """A GroundPath from path JSON {"points": [[a, b], ...], "units": "clip"|"leg", "smooth": bool}."""
    raw, units, smooth = path_points(spec)
    points = raw * (body.leg_length if units == "leg" else 1.0)
    keep = np.concatenate([[True], np.linalg.norm(np.diff(points, axis=0), axis=1) > 1e-9 * body.leg_length])
    points = points[keep]
    if len(points) < 2:
        raise PathError("path has zero length: all points coincide")
    spacing = SAMPLE_SPACING * body.leg_length
    dense = _catmull_rom(points, spacing) if smooth else _rounded_polyline(points, corner_radius * body.leg_length,
                                                                           spacing)
    samples = np.zeros((len(dense), 3))
    a, b = body.ground_axes
    samples[:, a], samples[:, b] = dense[:, 0], dense[:, 1]
    steps = np.linalg.norm(np.diff(samples, axis=0), axis=1)
    samples = samples[np.concatenate([[True], steps > 1e-12])]
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(samples, axis=0), axis=1))])
    return GroundPath(samples, arc, body.up_axis)


# ------------------------------------------------------------------------------------------ schedule

@dataclass(frozen=True)
class Segment:
    """One schedule segment: timing clips with weights, and either `cycles` or `until` (path fraction)."""

    timing: tuple[tuple[str, float], ...]
    cycles: float | None = None
    until: float | None = None
    stretch: dict | None = None

    def label(self) -> str:
        if len(self.timing) == 1:
            return self.timing[0][0]
        return " + ".join(f"{w:g} {c}" for c, w in self.timing)


def _number(value) -> bool:
    return _finite_float(value)


def parse_schedule(spec, clips: Sequence[str] | None = None) -> list[Segment]:
    """Validate schedule JSON (list of {"timing", "cycles"|"until", optional "stretch"}) into Segments."""
    if isinstance(spec, dict) and "segments" in spec:
        spec = spec["segments"]
    if not isinstance(spec, list) or not spec:
        raise ScheduleError("schedule must be a non-empty list of segments")
    segments = []
    last_until = 0.0
    for k, row in enumerate(spec):
        where = f"schedule segment {k}"
        if not isinstance(row, dict):
            raise ScheduleError(f"{where}: expected an object, got {type(row).__name__}")
        unknown = set(row) - {"timing", "cycles", "until", "stretch"}
        if unknown:
            raise ScheduleError(f"{where}: unknown field(s) {', '.join(sorted(map(str, unknown)))}")
        if "timing" not in row:
            raise ScheduleError(f"{where}: missing 'timing'")
        timing = row["timing"]
        if isinstance(timing, str):
            entries = [(timing, 1.0)]
        elif isinstance(timing, list) and timing:
            entries = []
            for j, item in enumerate(timing):
                if not isinstance(item, dict) or not isinstance(item.get("clip"), str):
                    raise ScheduleError(f"{where}: 'timing' blend entry {j} needs a 'clip' string")
                weight = item.get("weight", 1.0)
                if not _number(weight) or weight < 0:
                    raise ScheduleError(f"{where}: 'timing' blend entry {j}: 'weight' must be a non-negative "
                                        f"number, got {weight!r}")
                entries.append((item["clip"], float(weight)))
            total = sum(w for _, w in entries)
            if total <= 0:
                raise ScheduleError(f"{where}: 'timing' blend weights sum to zero")
            entries = [(c, w / total) for c, w in entries if w > 0]
        else:
            raise ScheduleError(f"{where}: 'timing' must be a clip name or a list of {{'clip', 'weight'}}")
        if clips is not None:
            for clip, _ in entries:
                if clip not in clips:
                    raise ScheduleError(f"{where}: 'timing' clip {clip!r} is not loaded "
                                        f"(have: {', '.join(sorted(clips)) or 'none'})")
        has_cycles, has_until = "cycles" in row, "until" in row
        if has_cycles and has_until:
            raise ScheduleError(f"{where}: give 'cycles' or 'until', not both")
        if not has_cycles and not has_until and k < len(spec) - 1:
            raise ScheduleError(f"{where}: needs 'cycles' or 'until' (only the last segment may omit both)")
        cycles = until = None
        if has_cycles:
            cycles = row["cycles"]
            if not _number(cycles) or cycles <= 0:
                raise ScheduleError(f"{where}: 'cycles' must be a positive number, got {cycles!r}")
            cycles = float(cycles)
        if has_until:
            until = row["until"]
            if not _number(until) or not 0 < until <= 1:
                raise ScheduleError(f"{where}: 'until' must be a fraction of the path in (0, 1], got {until!r}")
            if until <= last_until:
                raise ScheduleError(f"{where}: 'until' {until} must be later than the previous one ({last_until})")
            until = last_until = float(until)
        stretch = row.get("stretch")
        if stretch is not None and not (isinstance(stretch, dict) and all(_number(v) and v > 0
                                                                           for v in stretch.values())):
            raise ScheduleError(f"{where}: 'stretch' must map key-time labels to positive factors, got {stretch!r}")
        segments.append(Segment(tuple(entries), cycles, until, stretch))
    return segments


# ------------------------------------------------------------------------------------ cycle sources

# A cycle source turns a segment into weighted loop cycles (their stances relative to the cycle start).
CycleSource = Callable[[Segment], list[tuple[Cycle, float]]]


def plain_cycles(timing_clips: dict[str, Motion], input_motion: Motion | None = None) -> CycleSource:
    """Each timing clip's own (un-retimed) loop cycle; a blend becomes a weighted mixture of cycles.

    The clips' poses are walked, so they must share the skeleton layout (of `input_motion`, if given).
    """
    reference = input_motion if input_motion is not None else next(iter(timing_clips.values()), None)
    for name, clip in timing_clips.items():
        if reference is not None and not clip.skeleton.same_layout(reference.skeleton):
            raise PathError(f"timing clip {name!r} has a different skeleton layout from the input: plain cycles "
                             f"walk the clips' own poses, so they must share one skeleton")
    cache: dict[str, Cycle] = {}

    def source(segment: Segment) -> list[tuple[Cycle, float]]:
        out = []
        for clip, weight in segment.timing:
            if clip not in cache:
                motion = timing_clips[clip]
                rig = find_rig(motion.skeleton)
                pose = global_pose(motion)
                body = measure_body(motion, rig, pose)
                keytimes = detect_keytimes(motion, rig, body, pose=pose)
                cache[clip] = build_cycle(motion, keytimes, rig, body, pose=pose)
            out.append((cache[clip], weight))
        return out

    return source


def retimed_cycles(input_motion: Motion, timing_clips: dict[str, Motion], method: str = "ratio",
                   mirror_half: bool = False, succession: str = "natural") -> CycleSource:
    """The input's loop cycle re-timed by each segment's timing: global transfer (timing.retime) and the
    upper-body succession of its sources (coordination.upper_body, `succession` by name). The quality
    block of each distinct re-timed cycle is kept in the returned function's `qualities` (a list)."""
    from locomotion.quality.report import quality_of_transfer
    from locomotion.errors import TransferError
    from locomotion.transfer.retime import retime
    from locomotion.transfer.transfer import analyse
    from locomotion.transfer.upper_body import upper_body

    target = analyse(input_motion, what="input", mirror_half=mirror_half)
    analyses: dict[str, object] = {}
    cache: dict[tuple, Cycle] = {}

    def analysed(clip: str):
        if clip not in analyses:
            try:
                analyses[clip] = analyse(timing_clips[clip], foot=target.cycle.foot, what=f"timing {clip!r}",
                                                mirror_half=mirror_half)
            except TransferError:
                analyses[clip] = analyse(timing_clips[clip], what=f"timing {clip!r}", mirror_half=mirror_half)
        return analyses[clip]

    def source(segment: Segment) -> list[tuple[Cycle, float]]:
        key = (segment.timing, tuple(sorted((segment.stretch or {}).items())))
        if key not in cache:
            weighted = [(analysed(c), w) for c, w in segment.timing]
            sources = [(a.cycle, a.rig, a.body, w) for a, w in weighted]
            result = retime(target.cycle, target.rig, target.body, sources, method=method,
                                   stretch=segment.stretch, fps=input_motion.fps)
            # The upper body takes the segment's succession too (legs untouched: the path locks them).
            upper = upper_body(result, target, weighted, method=succession)
            result = replace(result, motion=upper.motion, cycle=upper.cycle)
            source.qualities.append(quality_of_transfer(target, [a for a, _ in weighted], upper.cycle,
                                                        result.phase_factors(), list(result.warnings)))
            # Stances of the input cycle, carried through the time warp onto the re-timed frames.
            out_times = np.arange(result.warp.size, dtype=float)
            n_in = target.cycle.frames

            def to_out(frame: int) -> int:
                wraps, inside = divmod(frame, n_in)
                return int(round(np.interp(inside, result.warp, out_times))) + wraps * (result.warp.size - 1)

            stances = [Stance(s.foot, *(to_out(getattr(s, f)) for f in ("ss", "ff", "ms", "ho", "es")), s.strike)
                       for s in target.cycle.stances]
            c = result.cycle
            cache[key] = Cycle(c.motion, c.foot, c.start, c.end, c.keytimes, c.transform, c.root_joint,
                               c.stance_index, c.dtw_cost, stances)
        return [(cache[key], 1.0)]

    source.qualities = []   # type: ignore[attr-defined]
    return source


# ---------------------------------------------------------------------------------- in-place cycles

@dataclass(frozen=True)
class InPlace:
    """A loop cycle walking on the spot along the canonical forward axis.

    root_rot (N, 4) and root_pos (N, 3) global root-motion joint (sway and bob only); local (N, J, 4)
    and local_trans (N, J, 3) every joint's local channels; forward (N + 1,) progress along the
    travel line (forward[N] = stride); knots (K,) key-time frames of the canonical phase knots
    (0 ... N); lock (2, N) foot-lock weight per side.
    """

    root_rot: np.ndarray
    root_pos: np.ndarray
    local: np.ndarray
    local_trans: np.ndarray
    forward: np.ndarray
    knots: np.ndarray
    lock: np.ndarray
    frames: int
    stride: float
    label: str


def _lock_curve(stances: list[Stance], foot: str, frames: int, fps: float) -> np.ndarray:
    """(frames,) periodic lock weight: up from SS to FF, 1 through push off to ES, down to 0 early in the swing."""
    t = np.arange(frames, dtype=float)
    out = np.zeros(frames)
    ramp = max(2.0, 0.05 * fps)
    for s in stances:
        if s.foot != foot:
            continue
        for shift in (-frames, 0, frames):
            x = t - shift
            rise = smoothstep((x - s.ss + 1) / max(s.ff - s.ss + 1, ramp))
            # Held through push off (the foot turns on its toe then) up to the last frame in contact, and
            # released over the first `ramp` frames of the swing, when the toe is off the ground.
            fall = 1.0 - smoothstep((x - s.es) / (ramp + 1))
            inside = (x >= s.ss) & (x < s.es + ramp + 1)
            out = np.maximum(out, np.where(inside, np.minimum(rise, fall), 0.0))
    return out


def make_in_place(cycle: Cycle, body: BodyMeasures, start_label: str | None = None) -> InPlace:
    """The cycle on the spot (see InPlace), optionally rolled to start at key time `start_label`."""
    motion = cycle.motion
    n = cycle.frames
    up = body.up
    rotations = continuous(np.array(motion.rotations), axis=0)
    translations = np.array(motion.translations)
    r = cycle.root_joint
    parent_rot, parent_pos = parent_transform(motion, r)
    root_pos = parent_pos + translations[:, r] @ parent_rot.T
    root_mat = parent_rot @ Rotation.from_quat(rotations[:, r]).as_matrix()
    ground = body.horizontal(root_pos)
    end = cycle.transform.apply(root_pos[:1])[0]
    travel = body.horizontal(end - root_pos[0])
    stride = float(np.linalg.norm(travel))
    direction = _unit(travel) if stride > 1e-9 * body.leg_length else body.forward
    lateral_axis = np.cross(up, direction)
    rel = ground - ground[0]
    forward = np.append(rel @ direction, stride)
    lateral = rel @ lateral_axis
    lateral -= lateral.mean()
    drift = float(cycle.transform.rotation.as_rotvec() @ up)
    canonical = np.zeros(3)
    canonical[body.ground_axes[1]] = 1.0
    to_canonical = float(signed_angle(direction, canonical, up))
    turn = Rotation.from_rotvec(np.outer(to_canonical - drift * np.arange(n) / n, up))
    new_rot = turn.as_matrix() @ root_mat
    height = root_pos - ground
    new_pos = height + np.outer(lateral, np.cross(up, canonical))
    knots = np.array([0.0, float(n)])
    lock = np.stack([_lock_curve(cycle.stances, side, n, motion.fps) for side in SIDES])
    inplace = InPlace(continuous(Rotation.from_matrix(new_rot).as_quat(), axis=0), new_pos, rotations, translations,
                      forward, knots, lock, n, stride, motion.name)
    if start_label is not None and start_label != f"SS_{cycle.foot[0].upper()}":
        frame = next((k.frame for k in cycle.keytimes if k.label == start_label), None)
        if frame:
            inplace = _roll(inplace, int(frame) % n)
    return inplace


def _roll(c: InPlace, k: int) -> InPlace:
    """The same in-place cycle starting at its frame k."""
    n = c.frames
    order = (np.arange(n) + k) % n
    f = c.forward
    ahead = np.arange(n + 1) + k
    forward = np.where(ahead <= n, f[np.minimum(ahead, n)], f[np.clip(ahead - n, 0, n)] + c.stride) - f[k]
    return InPlace(continuous(c.root_rot[order], axis=0), c.root_pos[order], c.local[order], c.local_trans[order],
                   forward, c.knots, c.lock[:, order], n, c.stride, c.label)


def _with_knots(c: InPlace, knots: np.ndarray) -> InPlace:
    return InPlace(c.root_rot, c.root_pos, c.local, c.local_trans, c.forward, knots, c.lock, c.frames, c.stride,
                   c.label)


def _common_knots(cycles: list[Cycle], starts: list[int]) -> list[np.ndarray]:
    """Per cycle, the frames (after rolling by `starts`) of key times all cycles share, in one order."""
    rolled = []
    for cycle, k in zip(cycles, starts):
        n = cycle.frames
        rolled.append({kt.label: (kt.frame - k) % n for kt in cycle.keytimes})
    labels = [lab for lab, _ in sorted(rolled[0].items(), key=lambda item: item[1])]
    labels = [lab for lab in labels if all(lab in r for r in rolled)]
    kept: list[str] = []
    for lab in labels:
        if all(0 < r[lab] and all(r[lab] > r[x] for x in kept) for r in rolled):
            kept.append(lab)
    return [np.array([0.0] + [float(r[lab]) for lab in kept] + [float(c.frames)]) for r, c in zip(rolled, cycles)]


def _sample(c: InPlace, x: np.ndarray):
    """Root rotation/position, locals, forward progress and lock weights at fractional frames x in [0, N]."""
    low = np.floor(x).astype(int)
    w = x - low
    lo, hi = low % c.frames, (low + 1) % c.frames
    root_rot = slerp(c.root_rot[lo], c.root_rot[hi], w)
    root_pos = c.root_pos[lo] + (c.root_pos[hi] - c.root_pos[lo]) * w[:, None]
    local = slerp(c.local[lo], c.local[hi], np.broadcast_to(w[:, None], (w.size, c.local.shape[1])))
    local_trans = c.local_trans[lo] + (c.local_trans[hi] - c.local_trans[lo]) * w[:, None, None]
    forward = np.interp(x, np.arange(c.frames + 1), c.forward)
    lock = c.lock[:, lo] + (c.lock[:, hi] - c.lock[:, lo]) * w
    return root_rot, root_pos, local, local_trans, forward, lock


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
    if not (_number(handover) and handover >= 0):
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
        for cycle, _ in mix:
            if id(cycle) not in index_of:
                index_of[id(cycle)] = len(distinct)
                distinct.append(cycle)
    start_label = f"SS_{distinct[0].foot[0].upper()}"
    starts = [0 if c.foot == distinct[0].foot else
              next((k.frame for k in c.keytimes if k.label == start_label), 0) for c in distinct]
    knots = _common_knots(distinct, starts)
    inplace = [_with_knots(make_in_place(c, body, start_label), k) for c, k in zip(distinct, knots)]
    canonical = np.mean([k / k[-1] for k in knots], axis=0)
    # (S, C) how much each distinct cycle drives each segment.
    mix_matrix = np.zeros((len(segments), len(inplace)))
    for s, mix in enumerate(mixes):
        for cycle, w in mix:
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
        sample = _sample(cycle, xc)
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
    above = _ancestors(input_motion, r)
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
        locked = _lock_feet(input_motion.skeleton, rig, body, rotations, translations, lock, heading)
        motion = Motion.from_pose(input_motion.skeleton, input_motion.frame_time, locked, translations, name=name)

    tell(0.8, "measuring")
    t_bounds = np.interp(np.minimum(bounds_arr, u[-1]), u, np.arange(count))
    report = _report(input_motion, motion, unlocked, foot_lock, rig, body, ground_path, segments, t_bounds, timing_clips,
                     frames_per_cycle, half, input_motion.fps, u_end, s, distinct)
    qualities = getattr(source, "qualities", None)
    if qualities:
        from locomotion.quality.report import merge_quality
        report["quality"] = merge_quality(qualities)
    tell(1.0, "done")
    return motion, report


def _knot_labels(cycle: Cycle, start: int, knots: np.ndarray) -> list[str]:
    by_frame = {(k.frame - start) % cycle.frames: k.label for k in cycle.keytimes}
    return [by_frame.get(int(round(f)), "") if 0 < f < cycle.frames else "SS_start" for f in knots]


def _ancestors(motion: Motion, joint: int) -> list[int]:
    out = []
    parent = int(motion.skeleton.parents[joint])
    while parent >= 0:
        out.append(parent)
        parent = int(motion.skeleton.parents[parent])
    return out


def _lock_feet(skeleton, rig: Rig, body: BodyMeasures, rotations: np.ndarray, translations: np.ndarray,
               lock: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """Hold each planted ankle at its landing spot (horizontally) and its landing yaw, by two-bone IK."""
    pose = forward_kinematics(skeleton, rotations, translations)
    up = body.up
    frames = np.arange(rotations.shape[0])
    for k, side in enumerate(SIDES):
        weight = lock[k]
        ankle = rig[f"{side}_ankle"]
        active = weight > 1e-6
        if not active.any():
            continue
        run_start = active & ~np.concatenate([[False], active[:-1]])
        run_id = np.cumsum(run_start) - 1
        # The landing frame of each stance: the first frame where its lock weight is (nearly) full.
        full = active & (weight >= 0.999)
        first_full = np.full(run_id.max() + 1, -1)
        hits = np.flatnonzero(full)
        ids = run_id[hits]
        order = np.unique(ids, return_index=True)
        first_full[order[0]] = hits[order[1]]
        peak = np.zeros(run_id.max() + 1)
        np.maximum.at(peak, run_id[active], weight[active])
        missing = first_full < 0
        if missing.any():
            # Stances that never reach full weight land at their heaviest frame.
            for rid in np.flatnonzero(missing):
                members = frames[active & (run_id == rid)]
                first_full[rid] = members[np.argmax(weight[members])]
        landing = np.where(active, first_full[np.maximum(run_id, 0)], frames)
        position = pose.positions[:, ankle]
        target = body.horizontal(position[landing]) + (position - body.horizontal(position))
        unturn = Rotation.from_rotvec(np.outer(heading[landing] - heading, up)).as_matrix()
        target_rotation = unturn @ pose.rotations[:, ankle]
        target = _pivot_on_toe(skeleton, rig, body, side, pose, translations, target, target_rotation, active,
                               run_id, landing, frames)
        rotations = solve_leg(skeleton, rotations, translations, rig[f"{side}_hip"], rig[f"{side}_knee"], ankle,
                              target, np.where(active, weight, 0.0), target_rotation)
    return rotations


def _pivot_on_toe(skeleton, rig: Rig, body: BodyMeasures, side: str, pose, translations: np.ndarray,
                  target: np.ndarray, target_rotation: np.ndarray, active: np.ndarray, run_id: np.ndarray,
                  landing: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """Once the heel rises (push off), the foot turns about the toe, not the ankle: from then on place the
    ankle so that the toe stays where it was when the heel left the ground."""
    ankle, toe = rig[f"{side}_ankle"], rig[f"{side}_toe"]
    if toe is not None and skeleton.parents[toe] == ankle:
        toe_offset = translations[:, toe]
    elif toe is None and skeleton.end_site_of(ankle) is not None:
        toe_offset = np.broadcast_to(skeleton.end_site_of(ankle), translations[:, ankle].shape)
    else:
        return target  # toe not directly on the ankle: keep the ankle pivot
    height = body.height(pose.positions[:, ankle])
    heel_up = active & (frames >= landing) & (height - height[landing] > HEEL_OFF * body.leg_length)
    if not heel_up.any():
        return target
    first_up = np.full(run_id.max() + 1, frames.size)
    np.minimum.at(first_up, run_id[heel_up], frames[heel_up])
    pivot = first_up[np.maximum(run_id, 0)]
    toe_rel = np.einsum("fij,fj->fi", target_rotation, toe_offset)
    on_toe = active & (frames >= pivot)
    pivot_frame = np.minimum(pivot, frames.size - 1)
    toe_spot = body.horizontal(target[pivot_frame] + toe_rel[pivot_frame])
    moved = toe_spot - body.horizontal(toe_rel) + (target - body.horizontal(target))
    return np.where(on_toe[:, None], moved, target)


def _report(input_motion: Motion, motion: Motion, unlocked: Motion, foot_lock: bool, rig: Rig, body: BodyMeasures, path: GroundPath,
            segments: Sequence[Segment], t_bounds: np.ndarray, timing_clips: dict[str, Motion],
            frames_per_cycle: np.ndarray, half: float, fps: float, u_end: float, s: np.ndarray,
            cycles: list[Cycle]) -> dict:
    leg = body.leg_length
    pose = global_pose(motion)
    root = pose.positions[:, cycles[0].root_joint]
    track = body.horizontal(root)
    window = int(round(float(np.median(frames_per_cycle))))
    averaged = uniform_filter1d(track, window, axis=0, mode="nearest")
    edge = window // 2 + 1
    inner = averaged[edge:len(averaged) - edge] if len(averaged) > 2 * edge + 2 else averaged
    tangent = path.tangent(np.array([0.0, path.length]))
    margin = 2.0 * leg
    extended = np.vstack([path.samples[0] - tangent[0] * margin, path.samples, path.samples[-1] + tangent[1] * margin])
    error = distance_to_track(inner, extended) / leg
    stride = float(np.median([c.displacement @ c.displacement for c in cycles]) ** 0.5)
    end_distance = float(np.linalg.norm(track[-1] - path.samples[-1]))
    jumps = frame_jumps(pose, rig["pelvis"])
    median = max(float(np.median(jumps)), 1e-12)
    handover_jumps = []
    for b in t_bounds[1:-1]:
        lo, hi = int(max(b - half * window - 1, 0)), int(min(b + half * window + 2, jumps.size))
        if hi > lo:
            handover_jumps.append(round(float(jumps[lo:hi].max()) / median, 4))
    skate_before = foot_skate(unlocked, rig, body)
    skate_after = foot_skate(motion, rig, body, pose) if foot_lock else skate_before
    input_skate = foot_skate(input_motion, rig, body)
    used = {c for seg in segments for c, _ in seg.timing}
    source_skate = {}
    for name, clip in timing_clips.items():
        if name in used:  # each source in its own rig and leg lengths (it may be another skeleton)
            clip_rig = find_rig(clip.skeleton)
            source_skate[name] = round(foot_skate(clip, clip_rig, measure_body(clip, clip_rig)), 5)
    rows = []
    for k, seg in enumerate(segments):
        start, stop = int(round(t_bounds[k])), int(round(t_bounds[k + 1]))
        rows.append({"index": k, "timing": seg.label(), "sources": [{"clip": c, "weight": round(w, 4)}
                                                                     for c, w in seg.timing],
                     "frames": [start, stop], "seconds": round((stop - start) / fps, 4),
                     "used": stop > start})
    return {"frames": motion.frame_count, "seconds": round(motion.frame_count / fps, 4), "cycles": u_end,
            "path_length_legs": round(path.length / leg, 4), "walked_legs": round(float(s[-1]) / leg, 4),
            "segments": rows,
            "path_error": {"mean_legs": round(float(error.mean()), 5), "max_legs": round(float(error.max()), 5),
                           "averaged_over_frames": window},
            "end_distance_legs": round(end_distance / leg, 5),
            "end_distance_strides": round(end_distance / max(stride, 1e-12), 5),
            "foot_skate": {"before_lock": round(skate_before, 5), "after_lock": round(skate_after, 5),
                           "input": round(input_skate, 5),
                           "sources": source_skate, "units": "leg lengths per second"},
            "seam_jumps": {"max_over_median": round(float(jumps.max()) / median, 4),
                           "handovers_over_median": handover_jumps},
            "foot_lock": foot_lock,
            # For plots: the path asked for, in clip units (every few samples).
            "ground_path": {"points": [[round(float(v), 5) for v in path.samples[k]]
                                       for k in np.unique(np.linspace(0, len(path.samples) - 1, 201).astype(int))]}}
