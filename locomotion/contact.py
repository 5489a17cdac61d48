"""Each foot's ground contact at the timing source's share: a time warp of its own per leg.

One time warp for the whole body puts the input's key times where the source has them, yet the
span over which a foot is down (low and still) begins and ends a few frames from SS and ES, and by
a different few frames in every walk, so the output's contact and double-support shares stay
mostly the input's. Here each leg (the hip and every joint below it) is sampled on the body's warp
composed with a small monotone correction that puts the input's contact span where the source
has its own: the source's share of the cycle, and the source's offset between the two feet.
Each leg's swing peak (the other foot's MS) stays where the body's warp puts it. The foot lock
then moves each foot as the input's moved at its leg's time and holds it over its new span
(FootPlan, footlock.py).

A foot is down, for the spans here, while its ankle or its toe is within CONTACT_HEIGHT leg
lengths of that joint's planted level (its 5th-percentile height) and slower than CONTACT_SPEED
leg lengths per second, with a CONTACT_SMOOTHING median filter: the rule issue 9 judges by.

No stance is stretched or squeezed by the correction past LEG_BOUND times what the body's warp
gives it (nor its swing); where the source's span would need more, the span goes as far as the
bound lets it. The legs go toward the plan only as far (STRENGTHS) as keeps the predicted pop
within the pop guard and every foot within SHIFT_BOUND of where its leg's own pose puts it under
the body: a longer stance with the body travelling as before stretches the leg into a lunge.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
from scipy.interpolate import PchipInterpolator
from scipy.ndimage import median_filter
from scipy.spatial.transform import Rotation

from .cycle import Cycle, looped_track
from .kinematics import joints_below
from .rig import SIDES, BodyMeasures, Rig, foot_positions
from .warp import played_moves, pop_ratio

CONTACT_HEIGHT = 0.03    # leg lengths above the joint's planted level
CONTACT_SPEED = 0.2      # leg lengths per second
CONTACT_SMOOTHING = 0.1  # seconds, median filter
LEG_BOUND = 1.5          # a leg's stance or swing runs at most this much faster or slower than the body's warp
STRENGTHS = (1.0, 0.75, 0.5, 0.25, 0.0)   # how far toward the plan the legs go, tried in turn by the guards
SHIFT_BOUND = 0.1        # leg lengths: the most a foot may be moved from where its leg's own pose puts it


@dataclass(frozen=True)
class Span:
    """A foot's contact on a loop cycle: it starts at frame `start` in [0, N) and lasts `length` frames
    (it may wrap past the cycle's end)."""

    start: float
    length: float

    @property
    def centre(self) -> float:
        return self.start + 0.5 * self.length


def looped_feet(cycle: Cycle, rig: Rig, side: str, copies: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Ankle and toe positions (copies x N, 3) of a loop cycle laid `copies` times end to end."""
    ankle, toe = foot_positions(cycle.motion, cycle.pose, rig, side)
    return looped_track(ankle, cycle.transform, copies), looped_track(toe, cycle.transform, copies)


def contact_mask(ankle: np.ndarray, toe: np.ndarray, body: BodyMeasures, fps: float) -> np.ndarray:
    """(F,) True where the foot is down: its ankle or toe (each (F, 3)) low and slow (see the module text)."""
    down = np.zeros(ankle.shape[0], dtype=bool)
    for track in (ankle, toe):
        height = body.height(track)
        level = np.percentile(height, 5)
        speed = np.linalg.norm(np.gradient(track, axis=0), axis=1) * fps / body.leg_length
        down |= (height - level < CONTACT_HEIGHT * body.leg_length) & (speed < CONTACT_SPEED)
    window = max(1, int(round(CONTACT_SMOOTHING * fps))) | 1
    return median_filter(down.astype(np.uint8), size=window, mode="wrap").astype(bool)


def longest_run(mask: np.ndarray) -> Span | None:
    """The longest run of True in a cyclic mask (N,) as a Span; None if it is all False or all True."""
    n = mask.size
    if mask.all() or not mask.any():
        return None
    shift = int(np.flatnonzero(~mask)[0])    # start the scan on a False frame so no run wraps
    rolled = np.roll(mask, -shift).astype(np.int8)
    edges = np.diff(np.concatenate([[0], rolled, [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    best = int(np.argmax(stops - starts))
    return Span(float((starts[best] + shift) % n), float(stops[best] - starts[best]))


def cycle_spans(cycle: Cycle, rig: Rig, body: BodyMeasures) -> dict[str, Span | None]:
    """Each foot's contact span on a loop cycle (read on the middle of three copies, so a stance over the
    seam is one span)."""
    n = cycle.frames
    spans = {}
    for side in SIDES:
        ankle, toe = looped_feet(cycle, rig, side)
        spans[side] = longest_run(contact_mask(ankle, toe, body, cycle.motion.fps)[n:2 * n])
    return spans


def _periodic(x: np.ndarray, y: np.ndarray, x_period: float, y_period: float) -> PchipInterpolator:
    """Monotone C1 map through increasing knots (x, y), extended by two whole periods either side (so over the
    period and its neighbours it is periodic: PCHIP's one-sided end slopes lie further out)."""
    laps = np.arange(-2, 3)[:, None]
    return PchipInterpolator((x[None] + laps * x_period).ravel(), (y[None] + laps * y_period).ravel())


def key_map(source_frames: np.ndarray, output_frames: np.ndarray, n_source: float,
            n_output: float) -> PchipInterpolator:
    """Source-cycle time -> output time through matched key times (K,) each: piecewise monotone, periodic."""
    order = np.argsort(output_frames)
    y = np.asarray(output_frames, dtype=float)[order]
    x = np.asarray(source_frames, dtype=float)[order] % n_source
    x = x[0] + np.concatenate([[0.0], np.cumsum(np.diff(x) % n_source)])
    keep = np.concatenate([[True], (np.diff(x) > 1e-9) & (np.diff(y) > 1e-9)])
    x, y = x[keep], y[keep]
    # Linear between key times: the plan only needs where a source frame falls among them.
    dense = np.linspace(0.0, 1.0, 8, endpoint=False)
    xs = np.concatenate([x[k] + dense * (np.append(x, x[0] + n_source)[k + 1] - x[k]) for k in range(x.size)])
    ys = np.concatenate([y[k] + dense * (np.append(y, y[0] + n_output)[k + 1] - y[k]) for k in range(y.size)])
    return _periodic(xs, ys, n_source, n_output)


def planned_spans(source_spans: Sequence[dict[str, Span | None]], key_maps: Sequence[PchipInterpolator],
                  source_lengths: Sequence[float], weights: np.ndarray, n_output: float) -> dict[str, Span | None]:
    """Where each foot's contact goes on the output cycle: every source's spans scaled to the output's length
    (so their shares and the offset between the feet stay the source's), shifted together to sit where the
    key times put them, then averaged by weight. A foot missing in any source gets None."""
    plans: dict[str, list] = {side: [] for side in SIDES}
    for spans, mapping, n_source in zip(source_spans, key_maps, source_lengths):
        if any(spans[side] is None for side in SIDES):
            return {side: None for side in SIDES}
        scale = n_output / n_source
        offsets = [float(mapping(spans[side].centre)) - spans[side].centre * scale for side in SIDES]
        shift = _circular_mean(np.array(offsets), n_output)
        for side in SIDES:
            plans[side].append((spans[side].centre * scale + shift, spans[side].length * scale))
    out = {}
    for side in SIDES:
        centres = np.array([c for c, _ in plans[side]])
        centre = centres[0] + float(np.dot(weights, _wrapped(centres - centres[0], n_output)))
        length = float(np.dot(weights, [length for _, length in plans[side]]))
        out[side] = Span((centre - 0.5 * length) % n_output, length)
    return out


def _wrapped(values: np.ndarray, period: float) -> np.ndarray:
    return (values + 0.5 * period) % period - 0.5 * period


def _circular_mean(values: np.ndarray, period: float) -> float:
    return float(values[0] + np.mean(_wrapped(values - values[0], period)))


def leg_warp(body_warp: np.ndarray, n_input: float, input_span: Span, planned: Span,
             strength: float = 1.0, anchor: float | None = None) -> tuple[np.ndarray, Span]:
    """One leg's warp (N_out + 1,): input-cycle time of every output frame, the body's warp (N_out + 1,)
    composed with a monotone C1 correction that moves the input's contact span onto `planned` (its stance
    and swing each within LEG_BOUND of the body's; `strength` < 1 goes that share of the way), and the span
    it reached. `anchor`: an output time in the swing the correction leaves where it is (the swing peak, which
    is the other foot's MS key time, stays where the body's warp puts it)."""
    n_output = float(body_warp.size - 1)
    out_times = np.arange(body_warp.size, dtype=float)
    to_output = _periodic(body_warp[:-1], out_times[:-1], n_input, n_output)
    start = float(to_output(input_span.start))
    length = float(to_output(input_span.start + input_span.length)) - start   # the span on the body's warp
    centre = start + 0.5 * length
    centre += strength * float(_wrapped(np.array([planned.centre - centre]), n_output)[0])
    wanted = np.clip(length + strength * (planned.length - length), length / LEG_BOUND, length * LEG_BOUND)
    swing = np.clip(n_output - wanted, (n_output - length) / LEG_BOUND, (n_output - length) * LEG_BOUND)
    wanted = n_output - swing
    reached = Span((centre - 0.5 * wanted) % n_output, float(wanted))
    # The copy of the body-warp span nearest the planned one, so the correction stays a small shift.
    start += n_output * round((reached.centre - (start + 0.5 * length)) / n_output)
    x, y = [reached.start, reached.start + wanted], [start, start + length]
    if anchor is not None:
        # The copy of the anchor after the span's end; kept only if it lies in both swings.
        at = reached.start + wanted + (anchor - reached.start - wanted) % n_output
        if start + length < at < start + n_output and at < reached.start + n_output:
            x.append(at)
            y.append(at)
    correction = _periodic(np.array(x), np.array(y), n_output, n_output)
    body = _periodic(out_times[:-1], body_warp[:-1], n_output, n_input)
    return body(correction(out_times)), reached


def span_mask(span: Span, frames: int) -> np.ndarray:
    """(frames,) True on the frames a span covers (cyclic)."""
    t = np.arange(frames, dtype=float)
    return (t - span.start) % frames < span.length


def planted_on_warp(flags: np.ndarray, warp: np.ndarray) -> np.ndarray:
    """(N_out,) planted flags of an input loop cycle (N,) read at a warp's times (N_out + 1,), nearest frame."""
    n = flags.size
    return flags[np.rint(np.asarray(warp[:-1], dtype=float)).astype(np.int64) % n]


@dataclass(frozen=True)
class FootPlan:
    """What the foot lock does with one foot of the re-timed cycle: the planted ankle and toe flags (N_out,) it
    holds, and where the foot goes: the input's ankle and toe (N_out, 3 each) and ankle orientation
    (N_out, 3, 3) at the leg's time, moved on the ground by the pelvis's mean offset over the contact between
    the body's time and the leg's (so the foot moves over the ground as the input's did, and the leg reaches it
    as well at the contact's start as at its end)."""

    ankle_planted: np.ndarray
    toe_planted: np.ndarray
    ankle: np.ndarray
    toe: np.ndarray
    ankle_rotation: np.ndarray


@dataclass(frozen=True)
class LegTiming:
    """The legs re-timed: local rotations (N_out, J, 4) with each leg's joints on its own warp, the warps
    (side -> (N_out + 1,)), the planned and reached spans, each foot's FootPlan for the foot lock, and how far
    toward the plan the guards let the legs go (STRENGTHS)."""

    rotations: np.ndarray
    warps: dict
    planned: dict
    reached: dict
    plans: dict
    strength: float = 1.0


def looped_at(track: np.ndarray, cycle: Cycle, times: np.ndarray) -> np.ndarray:
    """Positions (T, 3) of a loop cycle's track (N, 3) at fractional frames (T,) of any cycle: frame N + t is
    frame t moved by the cycle's ground transform, frame t - N by its inverse; linear between frames."""
    n = track.shape[0]
    times = np.asarray(times, dtype=float)
    wrapped = np.vstack([track, cycle.transform.apply(track[:1])])
    laps = np.floor(times / n).astype(np.int64)
    local = times - laps * n
    low = np.minimum(np.floor(local).astype(np.int64), n - 1)
    weight = (local - low)[:, None]
    out = wrapped[low] * (1.0 - weight) + wrapped[low + 1] * weight
    for lap in np.unique(laps[laps != 0]):
        step = cycle.transform if lap > 0 else cycle.transform.inverse()
        moved = out[laps == lap]
        for _ in range(abs(int(lap))):
            moved = step.apply(moved)
        out[laps == lap] = moved
    return out


def looped_rotations_at(rotations: np.ndarray, cycle: Cycle, times: np.ndarray) -> np.ndarray:
    """Global orientations (T, 3, 3) of a loop cycle's joint (N, 3, 3) at fractional frames of any cycle
    (turned by the ground transform's rotation per lap), slerped between frames."""
    n = rotations.shape[0]
    times = np.asarray(times, dtype=float)
    turn = cycle.transform.rotation
    wrap = (turn * Rotation.from_matrix(rotations[0])).as_matrix()[None]
    frames = Rotation.from_matrix(np.concatenate([rotations, wrap]))
    laps = np.floor(times / n).astype(np.int64)
    local = times - laps * n
    low = np.minimum(np.floor(local).astype(np.int64), n - 1)
    step = (frames[low].inv() * frames[low + 1]).as_rotvec() * (local - low)[:, None]
    out = frames[low] * Rotation.from_rotvec(step)
    laps_turn = Rotation.from_rotvec(turn.as_rotvec()[None] * laps[:, None])
    return (laps_turn * out).as_matrix()


def _pelvis_offset(cycle: Cycle, rig: Rig, body: BodyMeasures, leg: np.ndarray, body_warp: np.ndarray) -> np.ndarray:
    """(N_out, 3) ground-plane offset of the pelvis at the body's time from the pelvis at the leg's time."""
    pelvis = cycle.pose.positions[:, rig["pelvis"]]
    return body.horizontal(looped_at(pelvis, cycle, body_warp[:-1]) - looped_at(pelvis, cycle, leg[:-1]))


def _contact_offset(cycle: Cycle, rig: Rig, body: BodyMeasures, leg: np.ndarray, reached: Span,
                    body_warp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The pelvis offset (N_out, 3) between the body's time and the leg's, and its mean (3,) over the contact
    (over the whole cycle for an empty one): the shift the foot's track carries (see foot_plan)."""
    offset = _pelvis_offset(cycle, rig, body, leg, body_warp)
    inside = span_mask(reached, offset.shape[0])
    return offset, (offset[inside].mean(axis=0) if inside.any() else offset.mean(axis=0))


def foot_shift(cycle: Cycle, rig: Rig, body: BodyMeasures, leg: np.ndarray, reached: Span,
               body_warp: np.ndarray) -> float:
    """How far (leg lengths) the foot lock moves a foot from where its leg's pose on its own warp puts it
    under the body: the largest departure of the pelvis offset (body's time against leg's) from its mean
    over the contact, the offset the foot's track carries (see foot_plan). Past SHIFT_BOUND the leg would
    stretch or fold visibly (a lunge): the legs then go less far toward the plan."""
    offset, mean = _contact_offset(cycle, rig, body, leg, reached, body_warp)
    return float(np.linalg.norm(offset - mean, axis=1).max() / body.leg_length)


def foot_plan(cycle: Cycle, rig: Rig, body: BodyMeasures, side: str, leg: np.ndarray, body_warp: np.ndarray,
              reached: Span, ankle_planted: np.ndarray) -> FootPlan:
    """One foot's FootPlan on its leg's warp `leg` (N_out + 1,); `ankle_planted` (N,) the input cycle's flags."""
    ankle, toe = foot_positions(cycle.motion, cycle.pose, rig, side)
    times = leg[:-1]
    frames = body_warp.size - 1
    held_ankle, held_toe = _held(reached, planted_on_warp(ankle_planted, leg), frames)
    _, shift = _contact_offset(cycle, rig, body, leg, reached, body_warp)
    rotations = looped_rotations_at(cycle.pose.rotations[:, rig[f"{side}_ankle"]], cycle, times)
    return FootPlan(held_ankle, held_toe, looped_at(ankle, cycle, times) + shift, looped_at(toe, cycle, times) + shift,
                    rotations)


def leg_joints(cycle: Cycle, rig: Rig, side: str) -> list[int]:
    """The hip of one side and every joint below it."""
    return joints_below(cycle.motion.skeleton, rig[f"{side}_hip"]).tolist()


def retime_legs(cycle: Cycle, rig: Rig, body: BodyMeasures, body_rotations: np.ndarray, track: np.ndarray,
                body_warp: np.ndarray, input_spans: dict[str, Span | None], planned: dict[str, Span | None],
                ankle_planted: dict[str, np.ndarray], pop_guard: tuple[dict, float] | None = None,
                anchors: dict[str, float | None] | None = None,
                strengths: Sequence[float] = STRENGTHS) -> LegTiming | None:
    """Each leg of the input loop cycle on its own warp (see leg_warp): `body_rotations` (N_out, J, 4) sampled on
    the body's warp, `track` (N + 1, J, 4) the input cycle's local rotations with its wrap frame, `ankle_planted`
    the input cycle's planted-ankle flags (N,) per side. `pop_guard`: the input cycle's frame moves relative to
    the pelvis (N,) of each leg's joints and of the rest ("left", "right", "body"), and the largest frame change
    over its median allowed: the legs go only as far toward the plan (STRENGTHS) as keeps within it. `anchors`:
    per side, the output time of its swing peak on the body's warp (see leg_warp); `strengths`: those tried,
    in order (the last is taken if none keeps the guards). None when
    a foot has no span in the input or the plan."""
    from .ops import sample_track

    if any(input_spans[s] is None or planned[s] is None for s in SIDES):
        return None
    n_input = float(cycle.frames)
    rotations = np.array(body_rotations, copy=True)
    warps, reached, flags = {}, {}, {}
    for strength in strengths:
        for side in SIDES:
            warps[side], reached[side] = leg_warp(body_warp, n_input, input_spans[side], planned[side], strength,
                                                  (anchors or {}).get(side))
        within_reach = all(foot_shift(cycle, rig, body, warps[s], reached[s], body_warp) <= SHIFT_BOUND for s in SIDES)
        if within_reach and (pop_guard is None or _predicted_pop(pop_guard[0], warps, body_warp) <= pop_guard[1]):
            break
    for side in SIDES:
        warp = warps[side]
        joints = leg_joints(cycle, rig, side)
        sampled, _ = sample_track(track[:, joints], np.zeros((track.shape[0], len(joints), 3)),
                                  np.mod(warp[:-1], n_input))
        rotations[:, joints] = sampled
        flags[side] = foot_plan(cycle, rig, body, side, warp, body_warp, reached[side], ankle_planted[side])
    return LegTiming(rotations, warps, dict(planned), reached, flags, strength)


def _held(span: Span, ankle_planted: np.ndarray, frames: int) -> tuple[np.ndarray, np.ndarray]:
    """The foot lock's ankle and toe flags (frames,) over a span: the ankle held from the span's first frame to
    the last one the input's ankle is planted on (heel strike included: the leg is on its own time, so a foot
    left free before its heel is planted would slide), the toe over the whole span. A frame next to the span
    moves, so a central difference there reads the foot as moving: one frame either side is held too."""
    inside = span_mask(Span(span.start - 1.0, span.length + 2.0), frames)
    first = int(np.floor(span.start - 1.0)) % frames   # rolled to start there, the span does not wrap
    held = held_through(np.roll(inside, -first), np.roll(ankle_planted & inside, -first))
    return np.roll(held, first), inside


def held_through(contact: np.ndarray, ankle_planted: np.ndarray) -> np.ndarray:
    """(F,) in each run of `contact`, True from its first frame through its last frame in `ankle_planted`."""
    padded = np.concatenate([[False], contact, [False]]).astype(np.int8)
    out = np.zeros_like(contact)
    for start, stop in np.flatnonzero(np.diff(padded)).reshape(-1, 2):
        planted = np.flatnonzero(ankle_planted[start:stop])
        if planted.size:
            out[start:start + planted[-1] + 1] = True
    return out


def _predicted_pop(moves: dict[str, np.ndarray], warps: dict[str, np.ndarray], body_warp: np.ndarray) -> float:
    """The largest frame change over its median that legs on `warps` and the body on `body_warp` will show."""
    frame = np.maximum.reduce([played_moves(moves["body"], body_warp)]
                              + [played_moves(moves[s], warps[s]) for s in SIDES])
    return pop_ratio(frame)


def output_time(warp: np.ndarray, n_input: float, input_frame: float) -> float:
    """Output time (in [0, N_out)) at which a warp (N_out + 1,) plays an input-cycle frame."""
    n_output = warp.size - 1
    frame = warp[0] + (float(input_frame) - warp[0]) % n_input
    return float(np.interp(frame, warp, np.arange(warp.size, dtype=float))) % n_output
