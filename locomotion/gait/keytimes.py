"""Foot key times (paper III-1, Table 1) and foot phases (paper IV, Table 2).

Per foot, the ankle and toe are smoothed with a Savitzky-Golay filter whose window
follows the fps; a joint is *planted* while it is near its own ground level and its
speed and Laplacian-of-Gaussian acceleration are near zero. Then, per stance:
SS = one joint planted while the other still moves (heel or toe strike), FF = both
planted (foot flat), MS = the swing foot's ankle highest while both are planted,
HO = the first joint lifting after MS (heel off), ES = both moving again.
Every threshold is in leg lengths and seconds.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, field, replace

import numpy as np
from scipy.ndimage import gaussian_filter1d

from locomotion.core.kinematics import Pose, global_pose
from locomotion.core.skeleton import Motion
from locomotion.errors import KeyTimeError
from locomotion.gait.contact import FootSignals, KeyTimeParams, foot_signals, median_rows, percentile, runs_of, smoothing
from locomotion.gait.rig import SIDES, BodyMeasures, Rig, find_rig, foot_positions, measure_body


@dataclass(frozen=True)
class Stance:
    """One foot stance, in 0-based clip frames, all inclusive: `ss` first frame planted, `ff` first frame
    with both joints planted, `ms` mid-stance, `ho` last frame with both planted (heel off follows), `es`
    last frame in contact (the foot leaves the ground after it)."""

    foot: str
    ss: int
    ff: int
    ms: int
    ho: int
    es: int
    strike: str

    def phases(self) -> dict:
        """Foot strike, foot flat and push off durations in frames."""
        return {"foot": self.foot, "fs": self.ff - self.ss, "ff": self.ho - self.ff, "po": self.es - self.ho}


@dataclass(frozen=True)
class PartialStance:
    """A contact cut by the clip's start or end: `first`..`last` are its frames in the clip (inclusive);
    the key times the clip holds are set (SS when the foot lands inside the clip, FF when it is flat
    inside it, ES when it lifts inside it), the others are None."""

    foot: str
    first: int
    last: int
    ss: int | None = None
    ff: int | None = None
    ms: int | None = None
    ho: int | None = None
    es: int | None = None

    @property
    def cut(self) -> str:
        """Which clip end cuts it: "start", "end" or "both"."""
        return "both" if self.ss is None and self.es is None else "start" if self.ss is None else "end"

    def to_dict(self) -> dict:
        return {"foot": self.foot, "first": self.first, "last": self.last, "ss": self.ss, "ff": self.ff,
                "ms": self.ms, "ho": self.ho, "es": self.es, "cut": self.cut}


@dataclass(frozen=True)
class KeyTimes:
    """Complete stances of both feet sorted by `ss`; `reason` says why there are none (or is empty);
    `partial`: the contacts cut by the clip's start or end, sorted by their first frame."""

    stances: list[Stance]
    fps: float
    frames: int
    reason: str = ""
    signals: dict = field(default_factory=dict, repr=False, compare=False)  # foot -> FootSignals
    partial: list[PartialStance] = field(default_factory=list)

    def of_foot(self, foot: str) -> list[Stance]:
        return [s for s in self.stances if s.foot == foot]

    def phase_table(self) -> dict:
        """Mean FS/FF/PO per foot in frames and seconds, like Table 2 of the paper."""
        table = {}
        for foot in SIDES:
            rows = [s.phases() for s in self.of_foot(foot)]
            entry = {}
            for key in ("fs", "ff", "po"):
                frames = float(np.mean([r[key] for r in rows])) if rows else None
                entry[key] = frames
                entry[key + "_seconds"] = None if frames is None else frames / self.fps
            entry["stances"] = len(rows)
            table[foot] = entry
        return table

    def to_dict(self) -> dict:
        """JSON-ready stances (frames and seconds) and phases."""
        def seconds(frame: int) -> float:
            return round(frame / self.fps, 6)
        stances = []
        for s in self.stances:
            row = asdict(s)
            row.update({f"{k}_seconds": seconds(getattr(s, k)) for k in ("ss", "ff", "ms", "ho", "es")})
            stances.append(row)
        phases = []
        for s in self.stances:
            row = s.phases()
            row.update({f"{k}_seconds": seconds(row[k]) for k in ("fs", "ff", "po")})
            phases.append(row)
        return {"stances": stances, "phases": phases, "reason": self.reason or None,
                "partial_stances": [p.to_dict() for p in self.partial]}


def _peak(height: np.ndarray, window: slice, half: int) -> int:
    """Frame of the highest point of `height` inside `window`: the vertex of a parabola fitted over
    `half` frames either side of the highest sample, since a broad, noisy peak's sample maximum wanders."""
    top = window.start + int(np.argmax(height[window]))
    frames = np.arange(max(top - half, 0), min(top + half, height.size - 1) + 1)
    if frames.size < 3:
        return top
    a, b, _ = np.polyfit(frames - top, height[frames], 2)
    vertex = top - b / (2 * a) if a < 0 else top
    return int(np.clip(np.round(vertex), window.start, window.stop - 1))


def _stances_of_foot(foot: str, signals: FootSignals, swing_ankle_height: np.ndarray,
                     fps: float, params: KeyTimeParams) -> tuple[list[Stance], list[PartialStance]]:
    """Complete stances of one foot, and its contacts cut by the clip's start or end."""
    either = signals.ankle_at_spot | signals.toe_at_spot
    both = signals.ankle_planted & signals.toe_planted
    frames = either.size
    # Contacts this close to the clip ends may be cut short by the clip or distorted by the filter edges.
    edge = max(smoothing(fps, params)[0] // 2, int(round(params.clip_margin * fps)))
    spot_runs = runs_of(either)
    stances = []
    partial = []
    for start, stop in runs_of(signals.contact):
        # The at-spot runs reach a little outside the (smoothed) contact: take those that overlap it.
        overlapping = spot_runs[(spot_runs[:, 0] < stop) & (spot_runs[:, 1] > start)]
        if overlapping.size == 0:
            continue
        ss, es = int(overlapping[:, 0].min()), int(overlapping[:, 1].max()) - 1
        start_cut = ss <= edge
        if start_cut or es >= frames - 1 - edge:
            # Cut by the clip (or inside its filter edge): its SS or ES is not in the data.
            partial.append(_partial_stance(foot, ss, es, start_cut, es >= frames - 1 - edge, both,
                                           swing_ankle_height, fps, params))
            continue
        if es - ss + 1 < params.min_stance * fps:
            continue
        ankle_first = bool(signals.ankle_at_spot[ss])
        toe_first = bool(signals.toe_at_spot[ss])
        if ankle_first and toe_first:
            # Both down within one frame: the joint that was nearer its ground level a frame earlier led.
            before = max(ss - 1, 0)
            strike = "heel" if signals.ankle_height[before] <= signals.toe_height[before] else "toe"
        else:
            strike = "heel" if ankle_first else "toe"
        flat = np.flatnonzero(both[ss:es + 1])
        if flat.size:
            ff, ho = ss + int(flat[0]), ss + int(flat[-1])
        else:
            ff = ho = None  # never flat (running on the toes): MS within the whole contact
        window = slice(ss if ff is None else ff, (es if ho is None else ho) + 1)
        ms = _peak(swing_ankle_height, window, max(2, int(round(params.peak_fit * fps))))
        ff = ms if ff is None else ff
        ho = ms if ho is None else ho
        stances.append(Stance(foot, int(ss), int(ff), int(ms), int(ho), int(es), strike))
    return stances, partial


def _landed_before(partial: PartialStance, tracks: tuple[np.ndarray, np.ndarray], signals: FootSignals,
                   leg_length: float, fps: float, params: KeyTimeParams) -> PartialStance:
    """A stance the clip's end cuts, its SS moved back to where a joint already sat at its final spot.

    Its planted run is short, so the at-spot tolerance measured on it is tighter than on a whole stance
    (and the filter edge delays the contact): the tolerance is taken from the joint's previous planted
    run instead, as a whole stance of the same take would have it."""
    if partial.cut != "end":
        return partial
    reach = smoothing(fps, params)[0]
    earliest = partial.ss
    for track, planted in zip(tracks, (signals.ankle_planted, signals.toe_planted)):
        runs = runs_of(planted)
        inside = runs[(runs[:, 0] >= partial.first) & (runs[:, 0] <= partial.last)]
        before = runs[runs[:, 1] <= partial.first]
        if inside.size == 0 or before.size == 0:
            continue
        start, stop = before[-1]
        spot = median_rows(track[start:stop])
        resting = np.linalg.norm(track[start:stop] - spot, axis=1) / leg_length
        floor = float(median_rows(resting))
        spread = 1.4826 * float(median_rows(np.abs(resting - floor)))
        tolerance = max(params.spot_distance, floor + params.spot_noise * spread)
        landed = int(inside[0, 0])
        final = median_rows(track[landed:])
        distance = np.linalg.norm(track - final, axis=1) / leg_length
        sigma = params.spot_smoothing * fps
        if sigma >= 0.5:   # smoothed as the at-spot test smooths it
            distance = gaussian_filter1d(distance, sigma, mode="nearest")
        near = distance < tolerance
        first = landed
        while first > max(landed - reach, 0) and near[first - 1]:
            first -= 1
        earliest = min(earliest, first)
    return replace(partial, first=earliest, ss=earliest, ff=partial.ff) if earliest < partial.ss else partial


def _partial_stance(foot: str, first: int, last: int, start_cut: bool, end_cut: bool, both: np.ndarray,
                    swing_ankle_height: np.ndarray, fps: float, params: KeyTimeParams) -> PartialStance:
    """The key times a cut contact holds: SS unless cut at the start, ES unless cut at the end, FF and
    HO where the foot is flat inside the clip, MS where the swing ankle's peak lies inside the flat part."""
    flat = np.flatnonzero(both[first:last + 1])
    ff = ho = ms = None
    if flat.size:
        ff, ho = first + int(flat[0]), first + int(flat[-1])
        peak = _peak(swing_ankle_height, slice(ff, ho + 1), max(2, int(round(params.peak_fit * fps))))
        ms = peak if ff < peak < ho else None  # a peak on the flat part's edge may lie outside the clip
    return PartialStance(foot, first, last, None if start_cut else first, ff, ms,
                         None if end_cut else ho, None if end_cut else last)


TOE_LENGTH = 0.45       # toe tip beyond a ball-of-foot toe joint, as a share of the ankle-to-ball bone
TOE_RELEASE = 0.2       # the tip may hold the foot down at most this long after the ball rolls, seconds


def toe_tip(motion: Motion, pose: Pose, rig: Rig, side: str) -> np.ndarray | None:
    """(F, 3) estimated toe tip where the toe joint is the ball of the foot (its End Site at offset 0), else None.

    The toes beyond the ball are not modelled there; they continue the ankle-to-ball bone, turned by the
    toe joint, for TOE_LENGTH of its length.
    """
    toe = rig[f"{side}_toe"]
    if toe is None:
        return None
    end = motion.skeleton.end_site_of(toe)
    bone = np.array(motion.translations[:, toe])
    if end is None or np.linalg.norm(end) > 1e-6 * max(float(np.linalg.norm(bone, axis=1).max()), 1e-12):
        return None
    return pose.positions[:, toe] + np.einsum("fij,fj->fi", pose.rotations[:, toe], TOE_LENGTH * bone)


def _released_by_toe_tip(stances: list[Stance], tip_height: np.ndarray, fps: float,
                         params: KeyTimeParams) -> list[Stance]:
    """Contact end where the toe tip leaves the ground: after the ball joint starts to roll the toes still
    carry the foot, so ES moves on while the tip stays within `planted_height` of its level in the stance
    (at most TOE_RELEASE later, and never into the next stance)."""
    reach = max(1, int(round(TOE_RELEASE * fps)))
    out = []
    for k, stance in enumerate(stances):
        limit = min(stance.es + reach, tip_height.size - 1)
        if k + 1 < len(stances):
            limit = min(limit, stances[k + 1].ss - 2)
        level = float(tip_height[stance.ss:stance.es + 1].min())
        es = stance.es
        while es < limit and tip_height[es + 1] - level < params.planted_height:
            es += 1
        out.append(replace(stance, es=es))
    return out


def _reject_shuffles(stances: list[Stance], ankle: np.ndarray, signals: FootSignals, leg_length: float,
                     params: KeyTimeParams) -> list[Stance]:
    """Merge consecutive stances of one foot with neither travel nor lift between them: a shuffle, not a
    step (stepping on the spot lifts the foot, so it keeps its stances)."""
    kept: list[Stance] = []
    for stance in stances:
        if kept:
            previous = kept[-1]
            travel = np.linalg.norm(ankle[stance.ss] - ankle[previous.es]) / leg_length
            between = slice(previous.es, max(stance.ss + 1, previous.es + 1))  # never empty, even if they touch
            lift = max(float(signals.ankle_height[between].max()), float(signals.toe_height[between].max()))
            if travel < params.min_swing_travel and lift < params.min_swing_lift:
                kept[-1] = replace(previous, es=stance.es, ho=stance.ho)
                continue
        kept.append(stance)
    return kept


def detect_keytimes(motion: Motion, rig: Rig | None = None, body: BodyMeasures | None = None,
                    params: KeyTimeParams = KeyTimeParams(), pose: Pose | None = None) -> KeyTimes:
    """Find every complete stance of both feet."""
    rig = find_rig(motion.skeleton) if rig is None else rig
    pose = global_pose(motion) if pose is None else pose
    body = measure_body(motion, rig, pose) if body is None else body
    fps = motion.fps
    signals = {}
    tracks = {}
    for side in SIDES:
        tracks[side] = foot_positions(motion, pose, rig, side)
        signals[side] = foot_signals(tracks[side], body, fps, params)
    stances: list[Stance] = []
    partial: list[PartialStance] = []
    for side, other in (("left", "right"), ("right", "left")):
        found, cut = _stances_of_foot(side, signals[side], signals[other].ankle_height, fps, params)
        tip = toe_tip(motion, pose, rig, side)
        if tip is not None:
            found = _released_by_toe_tip(found, body.height(tip) / body.leg_length, fps, params)
        horizontal = body.horizontal(tracks[side][0])
        stances.extend(_reject_shuffles(found, horizontal, signals[side], body.leg_length, params))
        partial.extend(_landed_before(p, tracks[side], signals[side], body.leg_length, fps, params) for p in cut)
    stances.sort(key=lambda s: s.ss)
    partial.sort(key=lambda p: p.first)
    reason = ""
    if not stances:
        if all(signals[side].contact.all() for side in SIDES):
            reason = "both feet stay on the ground for the whole clip: this is not locomotion"
        elif motion.frame_count < 2 * fps * params.min_stance:
            reason = "the clip is too short to hold a complete stance"
        else:
            reason = ("no complete stance found: no foot lands and lifts again inside the clip "
                      "(every contact is cut by the clip's start or end, or the feet never stop)")
    elif _only_shuffles(signals, tracks, body, params):
        reason = "the feet only shuffle on the ground: this is not locomotion"
        stances = []
    if not stances and reason.endswith("not locomotion"):
        partial = []
    return KeyTimes(stances, fps, motion.frame_count, reason, signals, partial)


def _only_shuffles(signals: dict, tracks, body: BodyMeasures, params: KeyTimeParams) -> bool:
    """True when no foot ever travels or lifts (a bow, a weight shift), as opposed to walking or stepping."""
    for side in SIDES:
        ankle = body.horizontal(tracks[side][0])
        travel = float(np.ptp(ankle, axis=0).max()) / body.leg_length
        lift = max(percentile(signals[side].ankle_height, 98), percentile(signals[side].toe_height, 98))
        if travel >= params.min_swing_travel or lift >= params.min_swing_lift:
            return False
    return True


def override_stances(keytimes: KeyTimes, overrides: list[dict]) -> KeyTimes:
    """Replace stances by caller-given key times ({"foot","ss","ms","es", optional "ff","ho","strike"})."""
    stances = []
    for k, row in enumerate(overrides):
        foot = row.get("foot")
        if foot not in SIDES:
            raise KeyTimeError(f"stance {k}: foot must be 'left' or 'right', got {foot!r}")
        try:
            ss, ms, es = (int(row[key]) for key in ("ss", "ms", "es"))
        except KeyError as missing:
            raise KeyTimeError(f"stance {k}: missing key time {missing.args[0]!r}") from None
        ff = int(row.get("ff", ss))
        ho = int(row.get("ho", ms))
        if not 0 <= ss <= ff <= ms <= ho <= es <= keytimes.frames:
            raise KeyTimeError(f"stance {k} ({foot}): key times must satisfy 0 <= ss <= ff <= ms <= ho <= es <= "
                             f"{keytimes.frames}, got ss={ss} ff={ff} ms={ms} ho={ho} es={es}")
        stances.append(Stance(foot, ss, ff, ms, ho, es, str(row.get("strike", "heel"))))
    stances.sort(key=lambda s: s.ss)
    return KeyTimes(stances, keytimes.fps, keytimes.frames, "" if stances else "no stances given", keytimes.signals,
                    [p for p in keytimes.partial if not any(s.foot == p.foot and s.ss <= p.last and p.first <= s.es
                                                            for s in stances)])
