"""Which stances of a clip are steady walking, and which run of them is the most regular.

Real takes start from standing, stop, change speed, turn, or join two styles. A loop cycle
must come from a stretch where the gait repeats. Per complete stance this module measures
the stance length, the swing before it, the step length (planted ankle to the other foot's
previous planted ankle), the heading change per step (pelvis facing at this mid-stance
against the same foot's previous one, halved) and the posture (root-relative joints at
mid-stance). A run of consecutive stances is *regular* when every stance in it is alike the
run's median:
durations and step length within a relative tolerance, heading change within an angle, and
posture within a fraction of the leg. Durations, step length and posture are compared per
foot, since a limp or a skip is asymmetric but still repeats. Stances in a regular run of
at least three stances (one gait cycle) are steady. A loop cycle comes from inside one regular
run, never across two; the longest run is reported as the most regular.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from locomotion.core.kinematics import Pose, joints_below
from locomotion.core.skeleton import Skeleton
from locomotion.gait.contact import median_rows
from locomotion.gait.keytimes import KeyTimes, Stance
from locomotion.gait.rig import SIDES, BodyMeasures, Rig


@dataclass(frozen=True)
class SteadyParams:
    """Tolerances of "alike": relative for durations and step length, radians for heading, leg lengths for posture."""

    duration: float = 0.2        # stance and swing lengths within this fraction of the run's median ...
    duration_frames: float = 1.0  # ... plus this many frames (the detector's own resolution)
    step: float = 0.2            # step length within this fraction of the run's median
    heading: float = np.radians(8.0)  # heading change per step within this of the run's median
    posture: float = 0.045       # mean root-relative joint distance at mid-stance within this, L
    min_run: int = 3             # stances in a run that holds one gait cycle


@dataclass(frozen=True)
class Steadiness:
    """Per stance of `keytimes.stances`: features (NaN where unknown) and the steady flag; `run`: the first
    and last index (inclusive) of the most regular run of steady stances, or None; `notes`: per stance,
    what makes it unsteady (empty when steady)."""

    stance: np.ndarray    # (S,) stance length, s
    swing: np.ndarray     # (S,) swing before the stance, s
    step: np.ndarray      # (S,) step length, L
    turn: np.ndarray      # (S,) heading change since the previous stance, radians
    steady: np.ndarray    # (S,) bool
    run: tuple[int, int] | None
    notes: list[str]
    runs: list[tuple[int, int]] = field(default_factory=list)   # every regular run found, longest first

    def summary(self, stances: list[Stance], fps: float) -> str:
        """Which stances are steady, in words."""
        if not stances:
            return "no complete stances"
        if self.run is None:
            return (f"no {SteadyParams.min_run} consecutive stances are alike (too few stances, or the gait keeps "
                    f"changing)")
        a, b = self.run
        text = (f"the most regular run of steady stances is stances {a}-{b} "
                f"(frames {stances[a].ss}-{stances[b].es}, {(stances[b].es - stances[a].ss) / fps:.2f} s)")
        unsteady = [f"stance {k} ({note})" for k, note in enumerate(self.notes) if note]
        if unsteady:
            text += "; not steady: " + ", ".join(unsteady[:4]) + (" ..." if len(unsteady) > 4 else "")
        return text


def _planted_ankle(ankle: np.ndarray, stance) -> np.ndarray:
    ff = stance.ff if stance.ff is not None else stance.first
    ho = stance.ho if getattr(stance, "ho", None) is not None else (stance.last if hasattr(stance, "last") else ff)
    return ankle[ff:max(ho, ff) + 1].mean(axis=0)


def body_relative(positions: np.ndarray, forward: np.ndarray, skeleton: Skeleton, rig: Rig,
                  body: BodyMeasures, joints: list[int] | None = None) -> np.ndarray:
    """(F, B, 3) positions of the pelvis and the joints below it (or of `joints`), relative to the pelvis, in
    leg lengths and in the frame (forward, up, left) of the (F, 3) ground facing `forward`: what a pose is,
    whatever the walker's place and heading (joints above the pelvis, such as a static world root, are
    left out)."""
    pelvis = rig["pelvis"]
    joints = joints_below(skeleton, pelvis) if joints is None else np.asarray(joints)
    side = np.cross(body.up, forward)
    axes = np.stack([forward, np.broadcast_to(body.up, forward.shape), side], axis=1)   # (F, 3, 3)
    relative = (positions[:, joints] - positions[:, pelvis:pelvis + 1]) / body.leg_length
    return np.einsum("fjk,fak->fja", relative, axes)


def stance_features(keytimes: KeyTimes, skeleton: Skeleton, pose: Pose, rig: Rig,
                    body: BodyMeasures) -> dict[str, np.ndarray]:
    """Per complete stance: stance, swing (s), step (L), turn (radians) and posture ((S, 3J) root-relative, L)."""
    stances = keytimes.stances
    fps = keytimes.fps
    count = len(stances)
    positions = pose.positions
    ankles = {side: body.horizontal(positions[:, rig[f"{side}_ankle"]]) for side in SIDES}
    left = positions[:, rig["left_hip"]] - positions[:, rig["right_hip"]]
    facing = np.cross(left, body.up)
    facing[:, body.up_axis] = 0.0
    facing /= np.maximum(np.linalg.norm(facing, axis=1, keepdims=True), 1e-12)
    # Every contact, complete or cut, for the "previous stance" of a foot or of the other foot.
    contacts = sorted([(s.ss, s.foot, s.es, _planted_ankle(ankles[s.foot], s)) for s in stances] +
                      [(p.first, p.foot, p.es, _planted_ankle(ankles[p.foot], p)) for p in keytimes.partial],
                      key=lambda c: c[0])
    stance_len = np.array([(s.es - s.ss) / fps for s in stances], dtype=float).reshape(count)
    swing = np.full(count, np.nan)
    step = np.full(count, np.nan)
    turn = np.full(count, np.nan)
    for k, s in enumerate(stances):
        earlier = [c for c in contacts if c[0] < s.ss]
        same = [c for c in earlier if c[1] == s.foot and c[2] is not None and c[2] < s.ss]
        if same:
            swing[k] = (s.ss - same[-1][2]) / fps
        other = [c for c in earlier if c[1] != s.foot]
        if other:
            step[k] = np.linalg.norm(_planted_ankle(ankles[s.foot], s) - other[-1][3]) / body.leg_length
        previous = [t for t in stances[:k] if t.foot == s.foot]
        if previous:
            # Over one gait cycle and halved: the pelvis swings either way with each step.
            a, b = facing[previous[-1].ms], facing[s.ms]
            turn[k] = float(np.arctan2(np.cross(a, b) @ body.up, a @ b)) / 2
    ms = np.array([s.ms for s in stances], dtype=int)
    posture = body_relative(positions[ms], facing[ms], skeleton, rig, body).reshape(count, -1)
    return {"stance": stance_len, "swing": swing, "step": step, "turn": turn, "posture": posture}


def _alike(features: dict, feet: np.ndarray, members: np.ndarray, fps: float, params: SteadyParams) -> np.ndarray:
    """(len(members),) whether each member stance is alike the medians of the members (per foot where it matters).

    Called for every run the search grows, so medians are taken by median_rows (np.median's numbers without
    its per-call overhead)."""
    ok = np.ones(members.size, dtype=bool)
    for side in SIDES:
        mine = members[feet[members] == side]
        mask = feet[members] == side
        if mine.size < 2:
            continue
        for key in ("stance", "swing"):
            values = features[key][mine]
            known = np.isfinite(values)
            if known.sum() >= 2:
                median = median_rows(values[known])
                bad = known & (np.abs(values - median) > params.duration * median + params.duration_frames / fps)
                ok[np.flatnonzero(mask)[bad]] = False
        values = features["step"][mine]
        known = np.isfinite(values)
        if known.sum() >= 2:
            median = median_rows(values[known])
            ok[np.flatnonzero(mask)[known & (np.abs(values - median) > params.step * median)]] = False
        posture = features["posture"][mine]
        typical = median_rows(posture)
        spread = np.linalg.norm((posture - typical).reshape(mine.size, -1, 3), axis=2).mean(axis=1)
        ok[np.flatnonzero(mask)[spread > params.posture]] = False
    turns = features["turn"][members]
    known = np.isfinite(turns)
    if known.sum() >= 2:
        median = median_rows(turns[known])
        ok[known & (np.abs(turns - median) > params.heading)] = False
    return ok


def _why(features: dict, feet: np.ndarray, k: int, run: tuple[int, int] | None, fps: float) -> str:
    """The feature of stance k furthest from the run's typical value, in words."""
    if run is None:
        return "no regular run to compare with"
    members = np.arange(run[0], run[1] + 1)
    same = members[feet[members] == feet[k]]
    words = []
    for key, unit, scale in (("stance", "s", 1.0), ("swing", "s", 1.0), ("step", "L", 1.0)):
        values = features[key][same]
        values = values[np.isfinite(values)]
        if values.size and np.isfinite(features[key][k]):
            median = float(np.median(values))
            words.append((abs(features[key][k] - median) / max(median, 1e-9),
                          f"{key} {features[key][k] * scale:.2f} {unit} vs {median * scale:.2f}"))
    turns = features["turn"][members]
    turns = turns[np.isfinite(turns)]
    if turns.size and np.isfinite(features["turn"][k]):
        median = float(np.median(turns))
        words.append((abs(features["turn"][k] - median) / np.radians(8.0),
                      f"turn {np.degrees(features['turn'][k]):.0f} vs {np.degrees(median):.0f} degrees per step"))
    if not words:
        return "too little around it to compare"
    return max(words)[1]


def assess(keytimes: KeyTimes, skeleton: Skeleton, pose: Pose, rig: Rig, body: BodyMeasures,
           params: SteadyParams = SteadyParams()) -> Steadiness:
    """Features, steady flags and the most regular run of steady stances of a clip."""
    stances = keytimes.stances
    count = len(stances)
    features = stance_features(keytimes, skeleton, pose, rig, body) if count else {
        "stance": np.zeros(0), "swing": np.zeros(0), "step": np.zeros(0), "turn": np.zeros(0)}
    feet = np.array([s.foot for s in stances])
    steady = np.zeros(count, dtype=bool)
    best: tuple[int, int] | None = None
    # Grow a run from each start while every stance in it stays alike its medians: the runs are short
    # (tens of stances), so the quadratic search costs little next to the key-time detection.
    reach = -1
    runs: list[tuple[int, int]] = []
    for a in range(count):
        if reach == count - 1 and a <= reach:
            break   # a run reaches the last stance: none starting later is longer, and all are marked
        b = a
        while b + 1 < count and _alike(features, feet, np.arange(a, b + 2), keytimes.fps, params).all():
            b += 1
        if b - a + 1 >= params.min_run:
            steady[a:b + 1] = True
            if b > reach:
                runs.append((a, b))
            reach = max(reach, b)
            if best is None or b - a > best[1] - best[0]:
                best = (a, b)
    notes = ["" if steady[k] else _why(features, feet, k, best, keytimes.fps) for k in range(count)]
    runs.sort(key=lambda r: r[0] - r[1])
    return Steadiness(features["stance"], features["swing"], features["step"], features["turn"], steady, best, notes,
                      runs)
