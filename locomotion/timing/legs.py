from __future__ import annotations

from dataclasses import dataclass, replace
from typing import NamedTuple, Sequence

import numpy as np
from scipy.interpolate import PchipInterpolator

from locomotion.core.kinematics import joints_below
from locomotion.core.ops import sample_track, with_rotations
from locomotion.core.quat import circular_mean, wrapped
from locomotion.gait.analysis import Analysis
from locomotion.gait.contact import KeyTimeParams, Span, held_flags, planted_flags, planted_on_warp, span_mask
from locomotion.gait.cycle import (
    Cycle,
    KeyTime,
    cycle_spans,
    looped_at,
    looped_feet,
    looped_rotations_at,
    read_only,
    repeat,
    side_of,
    with_wrap,
)
from locomotion.gait.footlock import FootPlan, lock_feet
from locomotion.gait.rig import SIDES, BodyMeasures, Rig, foot_positions, leg_joints
from locomotion.quality.measures import cycle_moves, frame_moves, pop_ratio
from locomotion.quality.skate import foot_skate
from locomotion.timing.match import match_keytimes
from locomotion.timing.types import TimingResult
from locomotion.timing.warp import POP_GUARD, output_time, played_moves

SKATE_GUARD = 1.1   # legs on warps of their own keep the locked output's foot skate within this x the input cycle's


SKATE_FLOOR = 0.02  # ... or within this many leg lengths per second (a clean input slides not at all; 1.8 cm/s at 1 m)


LEG_BOUND = 1.5          # a leg's stance or swing runs at most this much faster or slower than the body's warp


STRENGTHS = (1.0, 0.75, 0.5, 0.25, 0.0)   # how far toward the plan the legs go, tried in turn by the guards


SHIFT_BOUND = 0.1        # leg lengths: the most a foot may be moved from where its leg's own pose puts it


def _legs_pop_guard(cycle: Cycle, rig: Rig, body: BodyMeasures, sources: Sequence[Analysis]) -> tuple[dict, float]:
    """contact.retime_legs's pop guard: the input cycle's per-frame moves (N,) of each leg's joints and of the rest
    of the body relative to the pelvis, and POP_GUARD x the largest frame-change ratio of input and sources.
    Each cycle's share is kept in its memo (Cycle.memoised): a preview re-times the same Analyses again."""
    moves = cycle.memoised("legs_pop_moves", lambda: _leg_moves(cycle, rig), rig, body)
    allowed = POP_GUARD * max([_pop_ratio(cycle, rig, body)] + [_pop_ratio(s.cycle, s.rig, s.body) for s in sources])
    return moves, allowed


def _leg_moves(cycle: Cycle, rig: Rig) -> dict:
    """The input cycle's per-frame moves (N,) relative to the pelvis of each leg's joints and of the rest."""
    pelvis = rig["pelvis"]
    below = [j for j in joints_below(cycle.motion.skeleton, pelvis) if j != pelvis]
    legs = {side: leg_joints(rig, cycle.motion.skeleton, side) for side in SIDES}
    rest = [j for j in below if not any(j in joints for joints in legs.values())]
    return {name: frame_moves(cycle.pose, pelvis, joints, cyclic=True)
            for name, joints in [*legs.items(), ("body", rest or [pelvis])]}


def _pop_ratio(cycle: Cycle, rig: Rig, body: BodyMeasures) -> float:
    """pop_ratio of a cycle's frame moves, once per cycle (its memo)."""
    return cycle.memoised("pop_ratio", lambda: pop_ratio(cycle_moves(cycle, rig)[0]), rig, body)


def _spans(cycle: Cycle, rig: Rig, body: BodyMeasures) -> dict:
    """cycle_spans, once per cycle (its memo; the dict is shared: read only)."""
    return cycle.memoised("cycle_spans", lambda: cycle_spans(cycle, rig, body), rig, body)


def _planted_feet(cycle: Cycle, rig: Rig, body: BodyMeasures) -> dict:
    """The input cycle's planted (ankle, toe) flags (N,) each per side, read on the middle of three copies; once
    per cycle."""
    n = cycle.frames

    def flags(side: str) -> tuple[np.ndarray, np.ndarray]:
        ankle, toe = planted_flags(looped_feet(cycle, rig, side), body, cycle.motion.fps, KeyTimeParams())
        return ankle[n:2 * n], toe[n:2 * n]
    return cycle.memoised("feet_planted", lambda: {side: flags(side) for side in SIDES}, rig, body)


def input_skate(cycle: Cycle, rig: Rig, body: BodyMeasures) -> float:
    """foot_skate of three copies of the input cycle (what the locked output's skate is held to); once per cycle."""
    return cycle.memoised("foot_skate_3", lambda: foot_skate(repeat(cycle, 3), rig, body), rig, body)


class _LegSetup(NamedTuple):
    """What contact.retime_legs reads that does not depend on how far the legs go: each foot's span in the input
    and on the output as planned, the input's planted (ankle, toe) flags, each leg's swing-peak anchor, the input's
    rotation track (N + 1, J, 4) and the pop guard."""

    input_spans: dict
    planned: dict
    planted: dict
    anchors: dict
    track: np.ndarray
    pop_guard: tuple


def _leg_setup(result: TimingResult, target: Analysis, analysed: Sequence[Analysis], weights: np.ndarray) -> _LegSetup:
    """The sources' contact spans planned on the output cycle (contact.planned_spans) and the rest of _LegSetup."""
    cycle, rig, body = target.cycle, target.rig, target.body
    n_out = result.motion.frame_count
    spans, maps = [], []
    for source in analysed:
        matched = match_keytimes(cycle, source.cycle)
        found = _spans(source.cycle, source.rig, source.body)
        spans.append({"left": found["right"], "right": found["left"]} if matched.mirrored else found)
        by_label = dict(zip(matched.labels, matched.source_frames))
        shared = [k for k, x in enumerate(result.labels) if x in by_label]
        maps.append(key_map(np.array([by_label[result.labels[k]] for k in shared]), result.target_times[shared],
                            source.cycle.frames, n_out))
    input_spans = _spans(cycle, rig, body)
    planned = planned_spans(spans, maps, [s.cycle.frames for s in analysed], weights / weights.sum(), n_out)
    flags = _planted_feet(cycle, rig, body)
    body_times = dict(zip(result.labels, result.target_times))
    # MS is the other foot's swing peak: each leg's swing peak stays where the body's warp puts it.
    anchors = {side: body_times.get(f"MS_{'R' if side == 'left' else 'L'}") for side in SIDES}
    track = cycle.memoised("wrap_rotations", lambda: read_only(with_wrap(cycle)[0]))
    return _LegSetup(input_spans, planned, flags, anchors, track, _legs_pop_guard(cycle, rig, body, analysed))


def retime_legs_to_sources(result: TimingResult, target: Analysis, setup: _LegSetup,
                           strengths: Sequence[float] = STRENGTHS) -> tuple[TimingResult, dict | None]:
    """Each leg on its own warp so each foot's contact span takes the sources' share and place (contact.py), and
    each foot's FootPlan for the foot lock (the result unchanged and None when a foot has no clear contact span
    in the input or a source). `strengths`: how far toward the sources' timing the legs may go, tried in turn."""
    cycle, rig, body = target.cycle, target.rig, target.body
    n_in, n_out = cycle.frames, result.motion.frame_count
    input_spans, planned = setup.input_spans, setup.planned
    legs = retime_legs(cycle, rig, body, result.motion.rotations, setup.track, result.warp, input_spans, planned,
                       setup.planted, setup.pop_guard, setup.anchors, strengths)
    if legs is None:
        return result, None
    joints = leg_joints(rig, cycle.motion.skeleton)
    motion = with_rotations(result.motion, joints, legs.rotations)
    keys = {k.label: k for k in cycle.keytimes}
    times = np.array([output_time(legs.warps[side_of(x)], n_in, keys[x].frame) for x in result.labels])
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


def legs_locked(result: TimingResult, target: Analysis, analysed: Sequence[tuple[Analysis, float]]
                 ) -> tuple[TimingResult, TimingResult, dict, dict | None]:
    """retime_legs_to_sources, then the foot lock; where the locked cycle's foot skate passes SKATE_GUARD x the
    input cycle's (and SKATE_FLOOR), the legs go less far toward the sources (the next STRENGTHS). The locked
    and unlocked results, the lock's report and the feet's plans (None: one warp)."""
    setup = _leg_setup(result, target, [a for a, _ in analysed], np.array([w for _, w in analysed], dtype=float))
    rig, body = target.rig, target.body
    allowed = max(SKATE_GUARD * input_skate(target.cycle, rig, body), SKATE_FLOOR)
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
        shift = circular_mean(offsets, period=n_output, near_first=True)
        for side in SIDES:
            plans[side].append((spans[side].centre * scale + shift, spans[side].length * scale))
    out = {}
    for side in SIDES:
        centres = np.array([c for c, _ in plans[side]])
        centre = circular_mean(centres, weights, n_output, near_first=True)
        length = float(np.dot(weights, [length for _, length in plans[side]]))
        out[side] = Span((centre - 0.5 * length) % n_output, length)
    return out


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
    centre += strength * float(wrapped(np.array([planned.centre - centre]), n_output)[0])
    wanted = np.clip(length + strength * (planned.length - length), length / LEG_BOUND, length * LEG_BOUND)
    swing = np.clip(n_output - wanted, (n_output - length) / LEG_BOUND, (n_output - length) * LEG_BOUND)
    wanted = n_output - swing
    reached = Span((centre - 0.5 * wanted) % n_output, float(wanted))
    # The copy of the body-warp span nearest the planned one, so the correction stays a small shift.
    start += n_output * round((reached.centre - (start + 0.5 * length)) / n_output)
    x, y = [reached.start, reached.start + wanted], [start, start + length]
    correction = None
    if anchor is not None:
        # The copy of the anchor after the span's end; kept only if it lies in both swings, and only if the
        # correction through it stays within LEG_BOUND (an anchor next to the span's end would make the leg
        # whip through the start of its swing: a knee snapping in one frame).
        at = reached.start + wanted + (anchor - reached.start - wanted) % n_output
        if start + length < at < start + n_output and at < reached.start + n_output:
            anchored = _periodic(np.array(x + [at]), np.array(y + [at]), n_output, n_output)
            slopes = anchored.derivative()(np.linspace(0.0, n_output, 4 * int(n_output) + 1))
            if slopes.max() <= LEG_BOUND and slopes.min() >= 1.0 / LEG_BOUND:
                correction = anchored
    if correction is None:
        correction = _periodic(np.array(x), np.array(y), n_output, n_output)
    body = _periodic(out_times[:-1], body_warp[:-1], n_output, n_input)
    return body(correction(out_times)), reached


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
              reached: Span, planted: tuple[np.ndarray, np.ndarray]) -> FootPlan:
    """One foot's FootPlan on its leg's warp `leg` (N_out + 1,); `planted` the input cycle's (ankle, toe) planted
    flags (N,) each."""
    ankle, toe = foot_positions(cycle.motion, cycle.pose, rig, side)
    times = leg[:-1]
    frames = body_warp.size - 1
    held_ankle, held_toe = held_flags(reached, planted_on_warp(planted[0], leg), planted_on_warp(planted[1], leg),
                                      frames)
    _, shift = _contact_offset(cycle, rig, body, leg, reached, body_warp)
    rotations = looped_rotations_at(cycle.pose.rotations[:, rig[f"{side}_ankle"]], cycle, times)
    return FootPlan(held_ankle, held_toe, looped_at(ankle, cycle, times) + shift, looped_at(toe, cycle, times) + shift,
                    rotations)


def retime_legs(cycle: Cycle, rig: Rig, body: BodyMeasures, body_rotations: np.ndarray, track: np.ndarray,
                body_warp: np.ndarray, input_spans: dict[str, Span | None], planned: dict[str, Span | None],
                planted: dict[str, tuple[np.ndarray, np.ndarray]], pop_guard: tuple[dict, float] | None = None,
                anchors: dict[str, float | None] | None = None,
                strengths: Sequence[float] = STRENGTHS) -> LegTiming | None:
    """Each leg of the input loop cycle on its own warp (see leg_warp): `body_rotations` (N_out, J, 4) sampled on
    the body's warp, `track` (N + 1, J, 4) the input cycle's local rotations with its wrap frame, `planted`
    the input cycle's planted (ankle, toe) flags (N,) per side. `pop_guard`: the input cycle's frame moves relative to
    the pelvis (N,) of each leg's joints and of the rest ("left", "right", "body"), and the largest frame change
    over its median allowed: the legs go only as far toward the plan (STRENGTHS) as keeps within it. `anchors`:
    per side, the output time of its swing peak on the body's warp (see leg_warp); `strengths`: those tried,
    in order (the last is taken if none keeps the guards). None when
    a foot has no span in the input or the plan."""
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
        joints = leg_joints(rig, cycle.motion.skeleton, side)
        sampled, _ = sample_track(track[:, joints], np.zeros((track.shape[0], len(joints), 3)),
                                  np.mod(warp[:-1], n_input))
        rotations[:, joints] = sampled
        flags[side] = foot_plan(cycle, rig, body, side, warp, body_warp, reached[side], planted[side])
    return LegTiming(rotations, warps, dict(planned), reached, flags, strength)


def _predicted_pop(moves: dict[str, np.ndarray], warps: dict[str, np.ndarray], body_warp: np.ndarray) -> float:
    """The largest frame change over its median that legs on `warps` and the body on `body_warp` will show."""
    frame = np.maximum.reduce([played_moves(moves["body"], body_warp)]
                              + [played_moves(moves[s], warps[s]) for s in SIDES])
    return pop_ratio(frame)


