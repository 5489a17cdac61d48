"""Seamless loop cycles (paper III-2).

A cycle spans SS of stance i to SS of the next stance of the same foot. Stance i and
stance i+1 are aligned by dynamic time warping over root-relative joint positions;
the start of the cycle is replaced by a blend that begins on stance i+1's poses
(moved back by one cycle's root displacement and heading change) and ends on stance
i's, so that copies laid end to end have no seam. Stance i+1 may be cut by the clip's end:
the alignment and blend then use as much of it as the clip holds, down to MIN_BLEND seconds.
The cycle comes from the most regular run of steady stances (steadiness.assess).

The cycle as data, and laying it end to end, is cycle.py; the blend's foot lock is footlock.py's.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Sequence

import numpy as np
from scipy.spatial.distance import cdist
from scipy.spatial.transform import Rotation

from locomotion.core.kinematics import (
    Pose,
    ancestors,
    end_site_positions,
    forward_kinematics,
    global_pose,
    root_relative,
)
from locomotion.core.ops import sample_track, smoothstep
from locomotion.core.quat import continuous, slerp
from locomotion.core.skeleton import Motion
from locomotion.errors import CycleError
from locomotion.gait.contact import KeyTimeParams, foot_signals, planted_speeds, track_planted_speeds
from locomotion.gait.cycle import (
    Cycle,
    GroundTransform,
    KeyTime,
    looped_track,
    move_root,
    parent_transform,
)
from locomotion.gait.footlock import lock_blended_feet
from locomotion.gait.keytimes import KeyTimes, PartialStance, Stance
from locomotion.gait.rig import SIDES, BodyMeasures, Rig, facing, foot_positions, signed_angle
from locomotion.gait.steadiness import Steadiness, assess, body_relative

# The least of the next stance a loop cycle blends over, seconds: a take that ends this soon after
# the cycle's closing SS still has a cycle (0.1 s after it is typical of short style takes).
MIN_BLEND = 0.05


def root_motion_joint(motion: Motion, rig: Rig) -> int:
    """The highest joint above (or at) the pelvis whose transform changes over the clip."""
    for joint in reversed([rig["pelvis"]] + ancestors(motion.skeleton, rig["pelvis"])):
        start = motion.skeleton.channel_starts[joint]
        stop = motion.skeleton.channel_starts[joint + 1]
        if stop > start and np.ptp(motion.channels[:, start:stop], axis=0).max() > 1e-9:
            return joint
    return rig["pelvis"]


def ground_transform(motion: Motion, pose: Pose, rig: Rig, body: BodyMeasures, first: Stance,
                     second: Stance, landing: int = 0, straight: bool = False) -> GroundTransform:
    """The ground-plane motion of one cycle: the pelvis heading change from SS of `first` to SS of `second`,
    and the shift that lays the planted foot of `first` onto the planted foot of `second` (so a blend
    between the two stances does not slide the support foot). `landing` > 0: the clip ends before
    `second`'s foot is flat for long, so both stances are compared over their first `landing` frames:
    the joint that struck first for the shift, the pelvis facing for the heading. `straight`: no heading
    change (a mirrored loop, whose halves turn either way)."""
    ankle, toe = (body.horizontal(track) for track in foot_positions(motion, pose, rig, first.foot))
    if landing > 0:
        struck = toe if second.strike == "toe" else ankle
        frames_a = slice(first.ss, first.ss + landing)
        frames_b = slice(second.ss, second.ss + landing)
        heading = facing(pose, rig, body)
        angle = 0.0 if straight else float(signed_angle(heading[frames_a].mean(axis=0),
                                                        heading[frames_b].mean(axis=0), body.up))
        rotation = Rotation.from_rotvec(angle * body.up)
        pivot = body.horizontal(pose.positions[first.ss, rig["pelvis"]])
        shift = struck[frames_b].mean(axis=0) - pivot - rotation.apply(struck[frames_a].mean(axis=0) - pivot)
        return GroundTransform(rotation, pivot, shift)

    def planted(track: np.ndarray, stance: Stance) -> np.ndarray:
        return track[stance.ff:max(stance.ho, stance.ff + 1)].mean(axis=0)

    # Heading from the planted foot itself, so the whole foot (heel and toe) lands on its twin.
    angle = 0.0 if straight else float(signed_angle(planted(toe, first) - planted(ankle, first),
                                                    planted(toe, second) - planted(ankle, second), body.up))
    rotation = Rotation.from_rotvec(angle * body.up)
    pivot = body.horizontal(pose.positions[first.ss, rig["pelvis"]])
    shift = planted(ankle, second) - pivot - rotation.apply(planted(ankle, first) - pivot)
    return GroundTransform(rotation, pivot, shift)


def dtw_path(cost: np.ndarray) -> tuple[np.ndarray, float]:
    """Dynamic time warping over an (A, B) cost matrix: for each row, the mean matched column; mean path cost."""
    return dtw_paths([cost])[0]


def dtw_paths(costs: Sequence[np.ndarray]) -> list[tuple[np.ndarray, float]]:
    """dtw_path of several cost matrices at once.

    The accumulated costs are filled one anti-diagonal at a time for all matrices together (each padded
    with inf to the largest, which leaves its own cells as they are), so the Python loop runs A + B times
    for all of a clip's candidate cycles, not for each: its per-step overhead is what DTW costs here.
    """
    rows = max(cost.shape[0] for cost in costs)
    cols = max(cost.shape[1] for cost in costs)
    padded = np.full((len(costs), rows, cols), np.inf)
    for k, cost in enumerate(costs):
        padded[k, :cost.shape[0], :cost.shape[1]] = cost
    # Skewed layout: skew[:, d, i] is total[i, d - i], so each anti-diagonal and both of its predecessors
    # are contiguous slices (no fancy indexing in the loop).
    skew = np.full((len(costs), rows + cols + 1, rows + 1), np.inf)
    skew[:, 0, 0] = 0.0
    flat = padded.reshape(len(costs), -1)
    for diagonal in range(2, rows + cols + 1):
        lo, hi = max(1, diagonal - cols), min(rows, diagonal - 1)
        # cost[i - 1, j - 1] with j = diagonal - i, for i = lo..hi: a strided slice of the flat matrix.
        first = (lo - 1) * cols + (diagonal - lo - 1)
        local = flat[:, first:first + (hi - lo) * (cols - 1) + 1:cols - 1] if hi > lo else flat[:, first:first + 1]
        best = np.minimum(np.minimum(skew[:, diagonal - 2, lo - 1:hi], skew[:, diagonal - 1, lo - 1:hi]),
                          skew[:, diagonal - 1, lo:hi + 1])
        skew[:, diagonal, lo:hi + 1] = local + best
    return [_walk_back(skew[k, :cost.shape[0] + cost.shape[1] + 1, :cost.shape[0] + 1], *cost.shape)
            for k, cost in enumerate(costs)]


def _walk_back(skew: np.ndarray, rows: int, cols: int) -> tuple[np.ndarray, float]:
    """The optimal path through a skewed accumulated-cost table: mean matched column per row, mean cost."""
    table = skew.tolist()  # the walk back is scalar work: plain floats are several times faster
    i, j = rows, cols
    matched: list[list[int]] = [[] for _ in range(rows)]
    steps = 0
    while i > 0 and j > 0:
        matched[i - 1].append(j - 1)
        steps += 1
        d = i + j
        diagonal, up, left = table[d - 2][i - 1], table[d - 1][i - 1], table[d - 1][i]
        if diagonal <= up and diagonal <= left:
            i, j = i - 1, j - 1
        elif up <= left:
            i -= 1
        else:
            j -= 1
    # Column indices are small integers: their float sum is exact, so this equals np.mean.
    mapping = np.array([sum(m) / len(m) if m else 0.0 for m in matched])
    return mapping, float(table[rows + cols][rows] / max(steps, 1))


def _events(stances: list[Stance], start: int, end: int, partial: list[PartialStance] = ()) -> list[KeyTime]:
    """Key times in [start, end), completed by events one period later where missing (the known key
    times of stances the clip cuts count too)."""
    period = end - start
    events: dict[tuple[str, str], int] = {}
    all_events = [((kind, s.foot), frame) for s in stances for kind, frame in (("SS", s.ss), ("MS", s.ms), ("ES", s.es))]
    all_events += [((kind, p.foot), frame) for p in partial
                   for kind, frame in (("SS", p.ss), ("MS", p.ms), ("ES", p.es)) if frame is not None]
    for key, frame in all_events:
        if start <= frame < end:
            events.setdefault(key, frame - start)
    for key, frame in all_events:
        if key not in events and end <= frame < end + period:
            events[key] = frame - end
        elif key not in events and start - period <= frame < start:
            events[key] = frame - start + period
    ordered = sorted(events.items(), key=lambda item: (item[1], item[0][0] != "SS"))
    return [KeyTime(kind, foot, frame) for (kind, foot), frame in ordered]


@dataclass(frozen=True)
class Candidate:
    """A possible loop cycle: stance `index` of keytimes.stances (`first`) to the next stance of the same
    foot (`second`); `cut`: the clip ends during `second`, whose HO and ES then stand at the last frame."""

    index: int
    first: Stance
    second: Stance
    cut: bool = False

    @property
    def period(self) -> int:
        return self.second.ss - self.first.ss

    def window(self, frames: int) -> int:
        """Frames of `second` the alignment and blend can use."""
        available = frames - self.second.ss if self.cut else self.second.es - self.second.ss
        return int(min(self.first.es - self.first.ss, available, self.period))


def _as_next_stance(partial: PartialStance, frames: int, signals) -> Stance:
    """A stance the clip's end cuts, as the closing stance of a cycle (unseen key times at the last frame)."""
    last = frames - 1
    ff = partial.ff if partial.ff is not None else partial.ss
    strike = "toe" if signals is not None and not signals.ankle_at_spot[partial.ss] else "heel"
    return Stance(partial.foot, partial.ss, ff, partial.ms if partial.ms is not None else ff, last, last, strike)


def candidate_cycles(keytimes: KeyTimes) -> list[Candidate]:
    """Consecutive stances of one foot, and each foot's last complete stance with the stance the clip's end cuts."""
    out = []
    for foot in SIDES:
        indexed = [(k, s) for k, s in enumerate(keytimes.stances) if s.foot == foot]
        out.extend(Candidate(k, a, b) for (k, a), (_, b) in zip(indexed[:-1], indexed[1:]))
        if indexed:
            k, last = indexed[-1]
            cut = [p for p in keytimes.partial if p.foot == foot and p.cut == "end" and p.ss > last.es]
            if cut:
                out.append(Candidate(k, last, _as_next_stance(cut[0], keytimes.frames, keytimes.signals.get(foot)),
                                     True))
    return sorted(out, key=lambda c: c.first.ss)


def infer_start_stances(keytimes: KeyTimes, skeleton, pose: Pose, rig: Rig, body: BodyMeasures) -> KeyTimes:
    """A take cut at a foot's SS starts with that foot already down, so the detector cannot see the strike.
    Such a contact (under way at the first frame, flat and lifting inside the clip) becomes a complete
    stance with SS at frame 0 when the clip's first leg pose matches the leg pose at that foot's next SS
    (within 0.04 s; searched over 0.1 s either side): the take then starts at that gait phase, and its SS
    is at most about that late. Where the clip ends before the match is found, the other foot's SS in
    between must lie half way (within the same 0.04 s) instead."""
    fps = keytimes.fps
    found, rest = [], []
    relative = None
    for partial in keytimes.partial:
        later = [s.ss for s in keytimes.stances if s.foot == partial.foot and s.ss > partial.last]
        later += [p.ss for p in keytimes.partial if p.foot == partial.foot and p.cut == "end" and p.ss > partial.last]
        if partial.cut != "start" or partial.first > 0 or partial.ff is None or partial.ho is None or not later:
            rest.append(partial)
            continue
        following = min(later)
        if relative is None:
            # The legs alone: they carry the gait phase, while arms and head vary with style and gesture.
            legs = [rig[f"{side}_{role}"] for side in SIDES for role in ("hip", "knee", "ankle", "toe")
                    if rig[f"{side}_{role}"] is not None]
            forward = facing(pose, rig, body)
            relative = body_relative(pose.positions, forward, skeleton, rig, body, joints=[rig["pelvis"]] + legs)
            relative = relative.reshape(relative.shape[0], -1)
        reach = max(2, int(round(0.1 * fps)))
        tolerance = max(1, int(round(0.04 * fps)))
        after = min(reach, keytimes.frames - 1 - following)
        offsets = np.arange(-min(reach, following), after + 1)
        distance = np.linalg.norm(relative[following + offsets] - relative[0], axis=1)
        best = int(offsets[int(np.argmin(distance))])
        if best < after:
            phased = abs(best) <= tolerance
        else:
            # Still nearing at the end of the search: the pose cannot tell, so ask the other foot's SS in between,
            # which lies half a cycle from both (a first step can differ in pose, not in rhythm).
            between = [s.ss for s in keytimes.stances if s.foot != partial.foot and 0 < s.ss < following]
            between += [p.ss for p in keytimes.partial if p.foot != partial.foot and p.cut == "end"
                        and 0 < p.ss < following]
            phased = bool(between) and abs(2 * min(between) - following) <= tolerance
        if not phased:
            rest.append(partial)
            continue
        signals = keytimes.signals.get(partial.foot)
        strike = "toe" if signals is not None and not signals.ankle_at_spot[0] else "heel"
        ms = partial.ms if partial.ms is not None else (partial.ff + partial.ho) // 2
        found.append(Stance(partial.foot, 0, partial.ff, ms, partial.ho, partial.es, strike))
    if not found:
        return keytimes
    return replace(keytimes, stances=sorted(keytimes.stances + found, key=lambda s: s.ss), partial=rest)


def _count(number: int, word: str) -> str:
    names = {1: "a", 2: "two", 3: "three", 4: "four"}
    return f"{names.get(number, str(number))} {word}{'s' if number != 1 else ''}"


def holdings(keytimes: KeyTimes) -> str:
    """What the clip holds, in words: "a left stance (frames 79-156) and two partial right stances (...)"."""
    parts = []
    for side in SIDES:
        complete = keytimes.of_foot(side)
        cut = [p for p in keytimes.partial if p.foot == side]
        if complete:
            frames = ", ".join(f"{s.ss}-{s.es}" for s in complete)
            parts.append(f"{_count(len(complete), side + ' stance')} (frames {frames})")
        if cut:
            frames = ", ".join(f"{p.first}-{p.last}" for p in cut)
            parts.append(f"{_count(len(cut), 'partial ' + side + ' stance')} (frames {frames})")
    if not parts:
        return "no stance"
    return parts[0] if len(parts) == 1 else ", ".join(parts[:-1]) + " and " + parts[-1]


def _shortfall(keytimes: KeyTimes, min_window: int) -> float | None:
    """About how many seconds more than the clip holds a loop cycle needs (None when it cannot be told)."""
    known = [(s.foot, s.ss) for s in keytimes.stances] + [(p.foot, p.ss) for p in keytimes.partial if p.ss is not None]
    durations = [s.es - s.ss for s in keytimes.stances]
    best = None
    for foot, ss in known:
        other = [o for f, o in known if f != foot and o > ss]
        if other:
            period = 2.0 * (min(other) - ss)            # a half cycle, doubled
        elif durations:
            period = float(np.mean(durations)) / 0.6    # stance is about 60% of a walking cycle
        else:
            continue
        if not any(p.foot == foot and p.cut == "end" and p.ss >= ss for p in keytimes.partial):
            period = max(period, keytimes.frames - ss)   # the foot is still in the air when the clip ends
        more = (ss + period + min_window - 1 - (keytimes.frames - 1)) / keytimes.fps
        best = more if best is None else min(best, more)
    return None if best is None else max(best, 0.0)


def missing_message(keytimes: KeyTimes, foot: str | None = None, short: list[Candidate] = (),
                    min_window: int = 2) -> str:
    """Why no loop cycle can be built: what the clip holds and what a cycle needs."""
    if not keytimes.stances and keytimes.reason.endswith("not locomotion"):
        return keytimes.reason
    which = f" of the {foot} foot" if foot else ""
    if short:
        c = short[0]
        held = (keytimes.frames - c.second.ss) / keytimes.fps
        return (f"the next {c.second.foot} stance starts at frame {c.second.ss}, {held:.2f} s before the clip ends; "
                f"a loop cycle needs at least {MIN_BLEND:.2f} s of it to blend over")
    text = (f"the clip holds {holdings(keytimes)}; a loop cycle needs SS of one foot{which} and that foot's next "
            f"SS, with the start of the stance after it")
    more = _shortfall(keytimes, min_window)
    if more is not None and more > 0:
        text += f", about {more:.1f} s more than the clip holds"
    if keytimes.reason and not keytimes.stances:
        text += f" ({keytimes.reason})"
    return text


def _spanned(candidate: Candidate, stances: list[Stance]) -> tuple[int, int]:
    """First and last index of the complete stances a candidate cycle spans: up to its closing stance, whose
    SS closes the cycle but whose length does not matter (a take that stops ends on a long stance)."""
    last = max((k for k, s in enumerate(stances) if s.ss < candidate.second.ss), default=candidate.index)
    return candidate.index, last


def _steady_candidates(candidates: list[Candidate], keytimes: KeyTimes,
                       steadiness: Steadiness) -> tuple[list[Candidate], str]:
    """The candidates inside the most regular run of steady stances, and why; all of them when none is."""
    summary = steadiness.summary(keytimes.stances, keytimes.fps)
    if steadiness.run is None:
        return candidates, f"{summary}: the steady part is too short to tell, so the cycle uses the stances there are"
    last = len(keytimes.stances) - 1

    def inside(c: Candidate, run: tuple[int, int], margin: int) -> bool:
        first, final = _spanned(c, keytimes.stances)
        closing = final + 1   # the closing stance (or the one the clip cuts, after the last)
        return (run[0] <= first and final <= run[1] and not (c.cut and run[1] < last)
                and (closing <= run[1] - margin or run[1] == last and not c.cut or c.cut))

    # Runs longest first; one that overlaps a longer one by more than a stance bridges two gaits (a join,
    # a change of speed) and is left out, so that no cycle straddles the change.
    runs: list[tuple[int, int]] = []
    for run in steadiness.runs:
        if all(min(run[1], kept[1]) - max(run[0], kept[0]) < 1 for kept in runs):
            runs.append(run)
    # Inside some regular run; the closing stance's start is blended, and where a run ends before the
    # clip does the gait changes after its last stance, so that one had better not close the cycle.
    chosen = ([c for c in candidates if any(inside(c, run, 1) for run in runs)]
              or [c for c in candidates if any(inside(c, run, 0) for run in runs)])
    if chosen:
        return chosen, summary
    return candidates, (f"{summary}; that steady part is too short for a loop cycle, so the cycle uses stances "
                        f"that are not steady")


def build_cycle(motion: Motion, keytimes: KeyTimes, rig: Rig, body: BodyMeasures, start_stance: int | None = None,
                foot: str | None = None, pose: Pose | None = None, params: KeyTimeParams = KeyTimeParams(),
                shortlist: int = 3, steadiness: Steadiness | None = None, straight: bool = False) -> Cycle:
    """The loop cycle starting at stance `start_stance` (index into keytimes.stances, after
    `infer_start_stances`), or else the best of the `shortlist` most regular ones inside the most regular
    run of steady stances (lowest DTW cost, typical period, complete key times, least loop skate).
    `straight`: the cycle keeps no heading change (for a mirrored loop)."""
    pose = global_pose(motion) if pose is None else pose
    if steadiness is None:   # a caller with the clip's steadiness (analysis.analyse) has inferred them already
        keytimes = infer_start_stances(keytimes, motion.skeleton, pose, rig, body)
    min_window = max(2, int(np.ceil(MIN_BLEND * keytimes.fps - 1e-9)))
    candidates = candidate_cycles(keytimes)
    if foot is not None:
        candidates = [c for c in candidates if c.first.foot == foot]
    short = [c for c in candidates if c.window(keytimes.frames) < min_window]
    candidates = [c for c in candidates if c.window(keytimes.frames) >= min_window]
    if any(not c.cut for c in candidates):
        candidates = [c for c in candidates if not c.cut]   # a whole closing stance aligns and blends best
    if not candidates:
        raise CycleError(missing_message(keytimes, foot, short, min_window))
    if start_stance is not None:
        chosen = [c for c in candidates if c.index == start_stance]
        if not chosen:
            valid = ", ".join(str(c.index) for c in candidates)
            raise CycleError(f"stance {start_stance} cannot start a cycle: it needs a later stance of the same "
                             f"foot; stances that can: {valid}")
        candidates, why = chosen, f"stance {start_stance} as asked"
    else:
        if steadiness is None or steadiness.steady.size != len(keytimes.stances):
            steadiness = assess(keytimes, motion.skeleton, pose, rig, body)
        candidates, why = _steady_candidates(candidates, keytimes, steadiness)
    relative = root_relative(pose, rig["pelvis"]).reshape(pose.positions.shape[0], -1)
    speeds, planted = planted_speeds(motion, rig, body, pose, params, keytimes.signals)
    clip_skate = max(float(speeds[planted].mean()) if planted.any() else 0.0, 1e-9)
    periods = np.array([c.period for c in candidates], dtype=float)
    typical = float(np.median(periods))
    windows = [c.window(keytimes.frames) for c in candidates]
    costs = [np.sqrt(cdist(relative[c.first.ss:c.first.ss + window], relative[c.second.ss:c.second.ss + window],
                           "sqeuclidean") / relative.shape[1] * 3) for c, window in zip(candidates, windows)]
    scored = []
    for c, period, window, (mapping, path_cost) in zip(candidates, periods, windows, dtw_paths(costs)):
        events = _events(keytimes.stances, c.first.ss, c.second.ss, keytimes.partial)
        missing = 6 - len(events)
        score = path_cost / body.leg_length + abs(period - typical) / typical + 0.5 * max(missing, 0)
        scored.append((score, c, window, mapping, path_cost, events))
    scored.sort(key=lambda entry: entry[0])
    root = root_motion_joint(motion, rig)
    parent = parent_transform(motion, root)
    rotations = continuous(np.array(motion.rotations), axis=0)
    translations = np.array(motion.translations)
    signals = keytimes.signals or {side: foot_signals(foot_positions(motion, pose, rig, side), body, motion.fps,
                                                      params) for side in SIDES}
    best, best_total = None, np.inf
    # The most regular candidates are built for real; the loop's own foot skate decides between them,
    # since a blend of two irregular stances can skate more than either. Candidates stay local poses
    # (quaternions) until one is chosen: only the winner goes through Euler channels.
    for entry in scored[:max(1, shortlist)]:
        score, c, window, mapping, path_cost, events = entry
        cycle_rot, cycle_trans, transform = _cycle_pose(motion, pose, rig, body, signals, params, rotations,
                                                        translations, root, parent, c, window, mapping, straight)
        total = score
        if len(scored) > 1 and shortlist > 1:
            loop_skate = _loop_skate(motion, cycle_rot, cycle_trans, transform, rig, body, params) / clip_skate
            total += 2.0 * max(loop_skate - 0.9, 0.0)
        if total < best_total:
            best, best_total = (entry, cycle_rot, cycle_trans, transform), total
    (_, c, window, _, path_cost, events), cycle_rot, cycle_trans, transform = best
    runs = [] if steadiness is None or start_stance is not None else steadiness.runs
    home = next((r for r in runs if r[0] <= c.index <= r[1] and _spanned(c, keytimes.stances)[1] <= r[1]), None)
    if home is not None and home != steadiness.run:
        why += (f"; the cycle comes from the regular run of stances {home[0]}-{home[1]} (frames "
                f"{keytimes.stances[home[0]].ss}-{keytimes.stances[home[1]].es}), whose candidates loop best")
    reason = _reason(c, keytimes, window, why)
    return _make_cycle(motion, keytimes, cycle_rot, cycle_trans, transform, root, c, path_cost, events, reason,
                       window)


def _reason(c: Candidate, keytimes: KeyTimes, window: int, why: str) -> str:
    """Which stances a cycle was built from, and why, in words."""
    first, last = _spanned(c, keytimes.stances)
    fps = keytimes.fps
    text = (f"{c.first.foot} foot cycle from stance {first} to the next {c.first.foot} SS (stances {first}-"
            f"{last if not c.cut else last}, frames {c.first.ss}-{c.second.ss}, {c.period / fps:.2f} s): {why}")
    if c.cut:
        text += (f"; the clip ends during the next {c.first.foot} stance, so the seam blends over the "
                 f"{window} frames ({window / fps:.2f} s) of it the clip holds")
    if c.first.ss == 0:
        text += "; stance 0 is under way at the first frame, whose pose matches the next SS: SS taken at frame 0"
    return text


def _cycle_pose(motion: Motion, pose: Pose, rig: Rig, body: BodyMeasures, signals: dict, params: KeyTimeParams,
                rotations: np.ndarray, translations: np.ndarray, root: int, parent, candidate: Candidate,
                window: int, mapping: np.ndarray,
                straight: bool = False) -> tuple[np.ndarray, np.ndarray, GroundTransform]:
    """Local rotations (N, J, 4) and translations (N, J, 3) of the cycle SS_i..SS_i+1 whose first `window`
    frames are the blend from stance i+1 to stance i, and the cycle's ground transform."""
    first, second = candidate.first, candidate.second
    start, end = first.ss, second.ss
    # A closing stance the clip cuts before its foot has been flat for 0.1 s: compare the landings instead.
    landing = window if candidate.cut and second.es - second.ff + 1 < max(3, round(0.1 * motion.fps)) else 0
    transform = ground_transform(motion, pose, rig, body, first, second, landing, straight)
    cycle_rot = rotations[start:end].copy()
    cycle_trans = translations[start:end].copy()
    if window >= 2:
        later_rot, later_trans = sample_track(rotations, translations, second.ss + mapping)
        later_rot, later_trans = move_root(later_rot, later_trans, root, parent, transform.inverse())
        ramp = np.arange(window) / (window - 1)
        weight = smoothstep(ramp)
        cycle_rot[:window] = slerp(later_rot, cycle_rot[:window], np.broadcast_to(weight[:, None], (window, rotations.shape[1])))
        cycle_trans[:window] = later_trans + (cycle_trans[:window] - later_trans) * weight[:, None, None]
        cycle_rot = lock_blended_feet(motion, pose, rig, signals, cycle_rot, cycle_trans, start, window, params)
    return cycle_rot, cycle_trans, transform


def _loop_skate(motion: Motion, rotations: np.ndarray, translations: np.ndarray, transform: GroundTransform,
                rig: Rig, body: BodyMeasures, params: KeyTimeParams) -> float:
    """Foot skate of two copies of a cycle laid end to end (as `foot_skate(repeat(cycle, 2))`), from its local
    pose: forward kinematics of the feet alone, the second copy moved by the ground transform."""
    skeleton = motion.skeleton
    feet = [rig[f"{side}_{role}"] for side in SIDES for role in ("ankle", "toe") if rig[f"{side}_{role}"] is not None]
    pose = forward_kinematics(skeleton, rotations, translations, joints=feet)
    tracks = {}
    for side in SIDES:
        ankle = rig[f"{side}_ankle"]
        toe = rig[f"{side}_toe"]
        ankle_track = pose.positions[:, ankle]
        toe_track = pose.positions[:, toe] if toe is not None else end_site_positions(motion, pose, ankle)
        tracks[side] = tuple(looped_track(track, transform, 2) for track in (ankle_track, toe_track))
    speeds, planted = track_planted_speeds(tracks, body, motion.fps, params)
    return float(speeds[planted].mean()) if planted.any() else 0.0


def _make_cycle(motion: Motion, keytimes: KeyTimes, cycle_rot: np.ndarray, cycle_trans: np.ndarray,
                transform: GroundTransform, root: int, candidate: Candidate, path_cost: float,
                events: list[KeyTime], reason: str = "", window: int = 0) -> Cycle:
    """The Cycle of a chosen candidate, its local pose turned into the skeleton's channels."""
    first, second = candidate.first, candidate.second
    start, end = first.ss, second.ss
    cycle_motion = Motion.from_pose(motion.skeleton, motion.frame_time, cycle_rot, cycle_trans,
                                    name=f"{motion.name}_cycle" if motion.name else "cycle")
    relative_stances = [Stance(s.foot, s.ss - start, s.ff - start, s.ms - start, s.ho - start, s.es - start, s.strike)
                        for s in keytimes.stances + _completed_cut_stances(keytimes, start, end)
                        if s.es > start and s.ss < end]
    relative_stances.sort(key=lambda s: s.ss)
    return Cycle(cycle_motion, first.foot, start, end, events, transform, root, candidate.index, path_cost,
                 relative_stances, reason, window)


def _completed_cut_stances(keytimes: KeyTimes, start: int, end: int) -> list[Stance]:
    """Stances the clip's end cuts inside [start, end), completed from the same foot's previous stance one
    period earlier (the cycle repeats): its HO and ES moved on by the period, or the clip's last frame."""
    period = end - start
    out = []
    for p in keytimes.partial:
        if p.cut != "end" or not start <= p.ss < end:
            continue
        earlier = [s for s in keytimes.stances if s.foot == p.foot and s.ss < p.ss]
        twin = earlier[-1] if earlier else None
        last = keytimes.frames - 1
        es = max(twin.es + period, p.last) if twin is not None else last
        ff = p.ff if p.ff is not None else p.ss
        ms = p.ms if p.ms is not None else (twin.ms + period if twin is not None else ff)
        ho = min(max(twin.ho + period if twin is not None else es, ms), es)
        ms = min(max(ms, ff), ho)
        out.append(Stance(p.foot, p.ss, ff, ms, ho, es, "heel"))
    return out
