"""Seamless loop cycles (paper III-2).

A cycle spans SS of stance i to SS of the next stance of the same foot. Stance i and
stance i+1 are aligned by dynamic time warping over root-relative joint positions;
the start of the cycle is replaced by a blend that begins on stance i+1's poses
(moved back by one cycle's root displacement and heading change) and ends on stance
i's, so that copies laid end to end have no seam. Stance i+1 may be cut by the clip's end:
the alignment and blend then use as much of it as the clip holds, down to MIN_BLEND seconds.
The cycle comes from the most regular run of steady stances (steadiness.assess).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property
from typing import Sequence

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.spatial.distance import cdist
from scipy.spatial.transform import Rotation

from locomotion.core.ik import Leg, solve_legs
from locomotion.core.kinematics import (
    Pose,
    ancestors,
    end_site_positions,
    forward_kinematics,
    global_pose,
    joints_below,
    root_relative,
    rotation_of_matrices,
)
from locomotion.core.ops import sample_track, smoothstep
from locomotion.core.quat import continuous, multiply, slerp
from locomotion.core.skeleton import POSITION_CHANNELS, Motion, quat_to_euler
from locomotion.errors import CycleError
from locomotion.gait.contact import (
    KeyTimeParams,
    Span,
    contact_mask,
    foot_signals,
    longest_run,
    planted_speeds,
    track_planted_speeds,
)
from locomotion.gait.keytimes import KeyTimes, PartialStance, Stance
from locomotion.gait.rig import SIDES, BodyMeasures, Rig, facing, foot_positions, signed_angle
from locomotion.gait.steadiness import Steadiness, assess, body_relative

# The least of the next stance a loop cycle blends over, seconds: a take that ends this soon after
# the cycle's closing SS still has a cycle (0.1 s after it is typical of short style takes).
MIN_BLEND = 0.05


@dataclass(frozen=True)
class KeyTime:
    """A key time of the cycle: kind "SS"/"MS"/"ES", foot, frame relative to the cycle start."""

    kind: str
    foot: str
    frame: int

    @property
    def label(self) -> str:
        return f"{self.kind}_{self.foot[0].upper()}"


def mirrored_label(label: str) -> str:
    """A key-time label with the feet swapped ("SS_L" -> "SS_R")."""
    kind, foot = label.split("_")
    return f"{kind}_{'R' if foot == 'L' else 'L'}"


@dataclass(frozen=True)
class GroundTransform:
    """A rotation about the up axis through `pivot`, then a translation: x -> R (x - pivot) + pivot + shift."""

    rotation: Rotation
    pivot: np.ndarray
    shift: np.ndarray

    def inverse(self) -> "GroundTransform":
        inverse = self.rotation.inv()
        # x = R (y - p) + p + s  =>  y = R^-1 (x - p - s) + p
        return GroundTransform(inverse, self.pivot + self.shift, -self.shift)

    def then(self, other: "GroundTransform") -> "GroundTransform":
        """This transform followed by `other`, as a rotation about this pivot plus a shift."""
        rotation = other.rotation * self.rotation
        origin = self.apply(self.pivot[None])[0]
        moved = other.apply(origin[None])[0]
        return GroundTransform(rotation, self.pivot, moved - self.pivot)

    def apply(self, points: np.ndarray) -> np.ndarray:
        return self.rotation.apply(points - self.pivot) + self.pivot + self.shift


@dataclass(frozen=True)
class Cycle:
    """A loop cycle: `motion` holds N frames; frame N would be frame 0 moved by `transform`.

    start/end: the clip frames [start, end) it was cut from; keytimes: its ordered key
    times; transform: the root displacement and heading change of one cycle.
    """

    motion: Motion
    foot: str
    start: int
    end: int
    keytimes: list[KeyTime]
    transform: GroundTransform
    root_joint: int
    stance_index: int
    dtw_cost: float = 0.0
    stances: list[Stance] = field(default_factory=list)
    reason: str = ""          # which stances it was built from, and why
    blend_frames: int = 0     # frames of stance i+1 the seam blend used
    mirrored: bool = False    # built from a half cycle and its left-right mirror (the gait is then symmetric)

    @property
    def frames(self) -> int:
        return self.motion.frame_count

    @property
    def displacement(self) -> np.ndarray:
        return self.transform.shift

    @cached_property
    def pose(self) -> Pose:
        """Global pose of the cycle's frames, computed once (read only): the transfer's arc lengths, foot lock,
        measuring, upper-body step and quality block all read the same cycles."""
        return global_pose(self.motion)

    @property
    def heading_change(self) -> float:
        """Heading change per cycle, radians about the up axis."""
        return float(np.linalg.norm(self.transform.rotation.as_rotvec()))

    def to_dict(self) -> dict:
        return {"foot": self.foot, "start": self.start, "end": self.end, "frames": self.frames,
                "stance_index": self.stance_index,
                "keytimes": [{"kind": k.kind, "foot": k.foot, "frame": k.frame} for k in self.keytimes],
                "displacement": [round(float(v), 6) for v in self.displacement],
                "heading_change_degrees": round(float(np.degrees(self.heading_change)), 4),
                "blend_frames": self.blend_frames, "mirrored": self.mirrored, "reason": self.reason}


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


def parent_transform(motion: Motion, joint: int) -> tuple[np.ndarray, np.ndarray]:
    """Global rotation matrix (3, 3) and position (3,) of the joint's parent in frame 0 (identity for a root)."""
    parent = int(motion.skeleton.parents[joint])
    if parent < 0:
        return np.eye(3), np.zeros(3)
    # Only the parent's chain, and only frame 0: the same values as a whole-body pass.
    pose = forward_kinematics(motion.skeleton, motion.rotations[:1], motion.translations[:1], joints=[parent])
    return pose.rotations[0, parent], pose.positions[0, parent]


def move_root(rotations: np.ndarray, translations: np.ndarray, joint: int, parent: tuple[np.ndarray, np.ndarray],
              transform: GroundTransform) -> tuple[np.ndarray, np.ndarray]:
    """Apply a ground transform to the whole body through the root-motion joint's local channels.

    rotations (F, J, 4) and translations (F, J, 3) are local; the joint's static parent
    transform `parent` (rotation matrix, position) is taken into account.
    """
    parent_rot, parent_pos = parent
    rotations = rotations.copy()
    translations = translations.copy()
    global_pos = parent_pos + translations[:, joint] @ parent_rot.T
    moved = transform.apply(global_pos)
    translations[:, joint] = (moved - parent_pos) @ parent_rot
    conjugated = rotation_of_matrices(parent_rot.T @ transform.rotation.as_matrix() @ parent_rot)
    rotations[:, joint] = multiply(np.broadcast_to(conjugated.as_quat(), rotations[:, joint].shape),
                                   rotations[:, joint])
    return rotations, translations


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
        cycle_rot = _lock_blended_feet(motion, pose, rig, signals, cycle_rot, cycle_trans, start, window, params)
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


def _lock_blended_feet(motion: Motion, pose: Pose, rig: Rig, signals: dict, rotations: np.ndarray,
                       translations: np.ndarray, start: int, window: int, params: KeyTimeParams) -> np.ndarray:
    """Keep planted feet where stance i has them during the blend, so blending two poses does not slide them."""
    frames = np.arange(start, start + rotations.shape[0])
    ramp_in = max(2, int(round(params.min_run * motion.fps)) + 1)
    ramp = np.clip(np.arange(frames.size) / ramp_in, 0.0, 1.0) * (np.arange(frames.size) < window)
    legs = []
    for side in SIDES:
        contact = (signals[side].ankle_planted | signals[side].toe_planted)[frames].astype(float)
        weight = np.minimum(gaussian_filter1d(contact, max(1.0, 0.02 * motion.fps)), contact) * ramp
        ankle = rig[f"{side}_ankle"]
        legs.append(Leg(rig[f"{side}_hip"], rig[f"{side}_knee"], ankle, pose.positions[frames, ankle], weight,
                        pose.rotations[frames, ankle]))
    return solve_legs(motion.skeleton, rotations, translations, legs)


def repeat(cycle: Cycle, count: int) -> Motion:
    """`count` copies of the cycle laid end to end, each continuing from where the last one ended."""
    if count < 1:
        raise ValueError(f"repeat count must be at least 1, got {count}")
    motion = cycle.motion
    root = cycle.root_joint
    parent = parent_transform(motion, root)
    if count > 1 and _copies_continue(motion, root):
        # Only the root-motion joint changes from copy to copy; every other joint's Euler curves run on
        # from one copy into the next, so they are the cycle's own channels again.
        rotations, translations = _laid_end_to_end(cycle, motion.rotations[:, root:root + 1],
                                                   motion.translations[:, root:root + 1], 0, parent, count)
        return _with_joint_pose(motion, np.tile(motion.channels, (count, 1)), root, rotations[:, 0],
                                translations[:, 0])
    rotations, translations = _laid_end_to_end(cycle, motion.rotations, motion.translations, root, parent, count)
    return Motion.from_pose(motion.skeleton, motion.frame_time, rotations, translations, name=motion.name)


def _laid_end_to_end(cycle: Cycle, rotations: np.ndarray, translations: np.ndarray, joint: int, parent,
                     count: int) -> tuple[np.ndarray, np.ndarray]:
    """Local rotations and translations of `count` copies, each moved by one more cycle transform."""
    rotations, translations = np.array(rotations), np.array(translations)
    identity = GroundTransform(Rotation.identity(), cycle.transform.pivot, np.zeros(3))
    parts_rot, parts_trans = [], []
    step = identity
    for _ in range(count):
        rot, trans = move_root(rotations, translations, joint, parent, step)
        parts_rot.append(rot)
        parts_trans.append(trans)
        step = step.then(cycle.transform)
    return np.concatenate(parts_rot), np.concatenate(parts_trans)


def _copies_continue(motion: Motion, root: int, tolerance: float = 1e-6) -> bool:
    """Whether converting copies of the cycle to Euler angles (as Motion.from_pose does over the whole
    repeat) gives every joint but `root` the cycle's own channels again: they are already in that
    form, and the first frame of the next copy continues onto the same values (no 360-degree or
    alternative-solution jump at the seam)."""
    skeleton = motion.skeleton
    if motion.frame_count < 1:
        return False
    rotations = motion.rotations
    for order, joints, columns in skeleton.rotation_groups:
        keep = joints != root
        if not keep.any():
            continue
        joints, columns = joints[keep], columns[keep]
        quaternions = np.concatenate([rotations[:, joints], rotations[:1, joints]])
        angles = quat_to_euler(order, quaternions)
        own = motion.channels[:, columns]
        if not (np.abs(angles[:-1] - own).max() < tolerance and np.abs(angles[-1] - own[0]).max() < tolerance):
            return False
    return True


def _with_joint_pose(motion: Motion, channels: np.ndarray, joint: int, rotations: np.ndarray,
                     translations: np.ndarray) -> Motion:
    """A motion with `channels`, the channels of `joint` replaced by local rotations (F, 4) and translations (F, 3)."""
    skeleton = motion.skeleton
    start = int(skeleton.channel_starts[joint])
    names = skeleton.channels[joint]
    order = skeleton.rotation_order(joint)
    if order:
        angles = quat_to_euler(order, rotations)
        for k, axis in enumerate(order):
            channels[:, start + names.index(axis + "rotation")] = angles[:, k]
    for axis, channel in enumerate(POSITION_CHANNELS):
        if channel in names:
            channels[:, start + names.index(channel)] = translations[:, axis]
    return Motion(skeleton, motion.frame_time, channels, name=motion.name)


def looped_track(track: np.ndarray, transform: GroundTransform, count: int = 1, wrap: bool = False) -> np.ndarray:
    """(count x N, 3) a loop cycle's positions (N, 3) laid `count` times end to end: each copy is the last
    moved by the cycle's ground transform. `wrap`: the wrap frame after them too (the next copy's first
    frame; count x N + 1 frames)."""
    copies = [np.asarray(track, dtype=float)]
    for _ in range(count - 1):
        copies.append(transform.apply(copies[-1]))
    if wrap:
        copies.append(transform.apply(copies[-1][:1]))
    return np.concatenate(copies)


def with_wrap(cycle: Cycle) -> tuple[np.ndarray, np.ndarray]:
    """Local rotations (N + 1, J, 4) and translations (N + 1, J, 3): the cycle plus its wrap frame (frame 0
    moved by the ground transform through the root-motion joint), the rotations continuous."""
    motion = cycle.motion
    rotations = np.array(motion.rotations)
    translations = np.array(motion.translations)
    wrap_rot, wrap_trans = move_root(rotations[:1], translations[:1], cycle.root_joint,
                                     parent_transform(motion, cycle.root_joint), cycle.transform)
    rotations = continuous(np.concatenate([rotations, wrap_rot]), axis=0)
    return rotations, np.concatenate([translations, wrap_trans])


def repeated_pose(cycle: Cycle, pose: Pose, count: int) -> Pose:
    """The global pose of `repeat(cycle, count)` from the cycle's own pose (F, J, ...): each copy is the
    last moved by the cycle's ground transform (the root-motion joint and everything below it)."""
    skeleton = cycle.motion.skeleton
    moving = np.zeros(skeleton.joint_count, dtype=bool)
    moving[joints_below(skeleton, cycle.root_joint)] = True
    positions, rotations = [pose.positions], [pose.rotations]
    step = cycle.transform
    for _ in range(1, count):
        moved_pos = pose.positions.copy()
        moved_rot = pose.rotations.copy()
        moved_pos[:, moving] = step.apply(pose.positions[:, moving].reshape(-1, 3)).reshape(-1, int(moving.sum()), 3)
        moved_rot[:, moving] = step.rotation.as_matrix() @ pose.rotations[:, moving]
        positions.append(moved_pos)
        rotations.append(moved_rot)
        step = step.then(cycle.transform)
    return Pose(np.concatenate(positions), np.concatenate(rotations))


def looped_feet(cycle: Cycle, rig: Rig, side: str, copies: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Ankle and toe positions (copies x N, 3) of a loop cycle laid `copies` times end to end."""
    ankle, toe = foot_positions(cycle.motion, cycle.pose, rig, side)
    return looped_track(ankle, cycle.transform, copies), looped_track(toe, cycle.transform, copies)


def cycle_spans(cycle: Cycle, rig: Rig, body: BodyMeasures) -> dict[str, Span | None]:
    """Each foot's contact span on a loop cycle (read on the middle of three copies, so a stance over the
    seam is one span)."""
    n = cycle.frames
    spans = {}
    for side in SIDES:
        ankle, toe = looped_feet(cycle, rig, side)
        spans[side] = longest_run(contact_mask(ankle, toe, body, cycle.motion.fps)[n:2 * n])
    return spans


def looped_at(track: np.ndarray, cycle: Cycle, times: np.ndarray) -> np.ndarray:
    """Positions (T, 3) of a loop cycle's track (N, 3) at fractional frames (T,) of any cycle: frame N + t is
    frame t moved by the cycle's ground transform, frame t - N by its inverse; linear between frames."""
    n = track.shape[0]
    times = np.asarray(times, dtype=float)
    wrapped = looped_track(track, cycle.transform, wrap=True)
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


def side_of(label: str) -> str:
    """The leg whose motion places a key time: its own foot's, but MS is the other foot's swing peak."""
    left = label.endswith("_L") != label.startswith("MS")
    return "left" if left else "right"
