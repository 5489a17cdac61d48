"""Procedural biped walks with known key times: ground truth for analysis and transfer.

Everything is built in a canonical frame first (x = left, y = up, z = forward, lengths in
leg lengths: hip to ankle = 1) and converted to the requested axes, units and joint
names at the end. The feet are laid out in world space first, so a planted joint is
exactly still: a heel-strike foot lands toe-up with the ankle planted and rolls flat
about the ankle (FS), stays flat (FF), then the heel rises about the toe joint (PO)
until the toe leaves (ES); a toe-strike foot lands on the toe and lowers its heel about
it. The pelvis travels at a constant speed with bob, sway and rotation, its height
chosen so that both legs always reach their feet; analytic two-bone IK solves the legs.
The upper body counter-rotates and the arms swing against the legs, each joint from
shoulder to hand peaking a little later than its parent (succession).

All key times land exactly on frames: an event at frame k means the joint is at its
planted position at frame k and not at k - 1 (contact) or k + 1 (lift).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from locomotion.core.kinematics import forward_kinematics
from locomotion.core.ops import smoothstep
from locomotion.core.skeleton import Motion, Skeleton
from locomotion.io.bvh import write_bvh

LEG_LENGTH_M = 0.85
METRES_PER_UNIT = {"cm": 0.01, "m": 1.0, "inches": 0.0254, "cmu": 0.056444}
NAMINGS = ("bandai", "cmu", "mixamo")
UP_AXES = ("y", "z")
FEET = ("left", "right")

# Body proportions in leg lengths (hip to ankle = 1), adult-like.
_THIGH, _SHIN = 0.505, 0.495
_ANKLE_HEIGHT = 0.09          # ankle joint above the ground with the foot flat
_TOE_HEIGHT = 0.03            # toe (ball) joint above the ground with the foot flat
_TOE_FORWARD = 0.15           # ankle to toe joint along the foot
_TOE_TIP = 0.07
_HIP_SIDE, _HIP_DROP = 0.10, 0.06
_FOOT_SIDE = 0.09             # lateral position of a planted ankle
_TOE_OUT = math.radians(6.0)  # feet point slightly outward
_REACH = 0.997                # hip-to-ankle distance never exceeds this (knee keeps a little bend)
_PELVIS_HEIGHT = _ANKLE_HEIGHT + _THIGH + _SHIN + _HIP_DROP
_TOE_OFFSET = np.array([0.0, _TOE_HEIGHT - _ANKLE_HEIGHT, _TOE_FORWARD])


@dataclass(frozen=True)
class GaitProfile:
    """Timing and style of one gait; durations in seconds, lengths in leg lengths.

    foot_strike, foot_flat, push_off: the left foot's FS (SS -> FF), FF (FF -> heel off)
    and PO (heel off -> ES); right_* give the right foot's (None: same as the left).
    swing: the left foot's ES -> next SS; the cycle is the left stance plus this swing and
    the right foot's swing fills the same cycle. stride: root travel per cycle.
    arm_swing: upper-arm swing amplitude (degrees); arm_lag: peak delay from shoulder to
    hand as a fraction of the cycle (a third of it per joint). bob, sway: pelvis vertical
    and lateral amplitude. strike: "heel" or "toe" (first contact); strike_angle: foot
    pitch at first contact (toe up for heel strike, heel up for toe strike) and
    toe_off_angle: heel-up pitch when the toe leaves, both degrees. foot_lift: swing ankle
    clearance above its higher end. lean: forward trunk lean (degrees).
    """

    name: str
    foot_strike: float
    foot_flat: float
    push_off: float
    swing: float
    stride: float
    arm_swing: float
    arm_lag: float
    bob: float
    sway: float
    strike: str = "heel"
    right_foot_strike: float | None = None
    right_foot_flat: float | None = None
    right_push_off: float | None = None
    strike_angle: float = 20.0
    toe_off_angle: float = 55.0
    foot_lift: float = 0.10
    lean: float = 0.0
    pelvis_yaw: float = 5.0
    pelvis_roll: float = 3.0
    elbow: float = 15.0

    def phases(self, foot: str) -> tuple[float, float, float]:
        """(FS, FF, PO) durations of one foot in seconds."""
        if foot == "left":
            return self.foot_strike, self.foot_flat, self.push_off
        if foot == "right":
            return (self.foot_strike if self.right_foot_strike is None else self.right_foot_strike,
                    self.foot_flat if self.right_foot_flat is None else self.right_foot_flat,
                    self.push_off if self.right_push_off is None else self.right_push_off)
        raise ValueError(f"foot must be 'left' or 'right', got {foot!r}")

    def stance(self, foot: str) -> float:
        """SS -> ES duration of one foot in seconds."""
        return float(sum(self.phases(foot)))

    @property
    def cycle(self) -> float:
        """Duration of one gait cycle (SS to the next SS of the same foot) in seconds."""
        return self.stance("left") + self.swing

    def swing_of(self, foot: str) -> float:
        """ES -> next SS of one foot in seconds."""
        return self.cycle - self.stance(foot)

    def stance_fraction(self, foot: str = "left") -> float:
        return self.stance(foot) / self.cycle

    @property
    def speed(self) -> float:
        """Forward speed in leg lengths per second."""
        return self.stride / self.cycle

    @property
    def has_flight(self) -> bool:
        """True when both feet are off the ground at times (running)."""
        return self.stance("left") + self.stance("right") < self.cycle

    def validate(self) -> None:
        """Raise ValueError naming the first bad parameter."""
        for foot in FEET:
            for label, value in zip(("foot_strike", "foot_flat", "push_off"), self.phases(foot)):
                if not (math.isfinite(value) and value > 0):
                    raise ValueError(f"profile {self.name!r}: {foot} {label} must be a positive duration, got {value}")
            if not self.swing_of(foot) > 0:
                raise ValueError(f"profile {self.name!r}: the {foot} foot's stance ({self.stance(foot):.3f} s) "
                                 f"does not fit in the cycle ({self.cycle:.3f} s); lengthen swing")
        if self.strike not in ("heel", "toe"):
            raise ValueError(f"profile {self.name!r}: strike must be 'heel' or 'toe', got {self.strike!r}")
        checks = {"stride": (0.0, 4.0), "arm_swing": (0.0, 90.0), "arm_lag": (0.0, 0.5), "bob": (0.0, 0.15),
                  "sway": (0.0, 0.2), "strike_angle": (0.0, 45.0), "toe_off_angle": (5.0, 75.0),
                  "foot_lift": (0.0, 0.5), "lean": (-20.0, 45.0), "pelvis_yaw": (0.0, 20.0),
                  "pelvis_roll": (0.0, 15.0), "elbow": (0.0, 120.0)}
        for label, (low, high) in checks.items():
            value = getattr(self, label)
            if not (math.isfinite(value) and low <= value <= high):
                raise ValueError(f"profile {self.name!r}: {label} must be within [{low}, {high}], got {value}")


def _table2(name: str, left: tuple[int, int, int], right: tuple[int, int, int], stance_fraction: float,
            **style) -> GaitProfile:
    """A profile from the paper's Table 2 (frames at 120 fps) and a target left stance fraction."""
    fs, ff, po = (v / 120.0 for v in left)
    cycle = (fs + ff + po) / stance_fraction
    rfs, rff, rpo = (v / 120.0 for v in right)
    return GaitProfile(name, fs, ff, po, swing=cycle - (fs + ff + po), right_foot_strike=rfs,
                       right_foot_flat=rff, right_push_off=rpo, **style)


# Timings from Table 2 of the paper; style parameters chosen to look like the labels.
PROFILES: dict[str, GaitProfile] = {p.name: p for p in (
    _table2("basic", (28, 18, 37), (24, 16, 38), 0.60, stride=1.55, arm_swing=20, arm_lag=0.06, bob=0.03,
            sway=0.025),
    _table2("female", (42, 14, 49), (38, 12, 42), 0.60, stride=1.35, arm_swing=15, arm_lag=0.08, bob=0.03,
            sway=0.035, strike_angle=15, pelvis_yaw=7, pelvis_roll=5, elbow=20),
    _table2("jogging", (18, 19, 16), (17, 19, 15), 0.42, stride=2.4, arm_swing=30, arm_lag=0.05, bob=0.035,
            sway=0.015, strike="toe", strike_angle=12, toe_off_angle=50, foot_lift=0.19, lean=8, elbow=75),
    _table2("bouncy", (10, 23, 25), (12, 24, 28), 0.58, stride=1.35, arm_swing=25, arm_lag=0.10, bob=0.045,
            sway=0.02, strike_angle=18, foot_lift=0.13, elbow=25),
    _table2("confident", (14, 23, 25), (12, 20, 33), 0.60, stride=1.55, arm_swing=28, arm_lag=0.05, bob=0.03,
            sway=0.03, strike_angle=22, pelvis_yaw=7, lean=-3),
    _table2("sneaky", (71, 20, 58), (68, 14, 52), 0.62, stride=1.05, arm_swing=8, arm_lag=0.03, bob=0.02,
            sway=0.03, strike="toe", strike_angle=25, toe_off_angle=45, foot_lift=0.14, lean=15, elbow=60),
    _table2("energetic", (13, 29, 20), (10, 28, 15), 0.60, stride=1.6, arm_swing=35, arm_lag=0.07, bob=0.04,
            sway=0.02, strike_angle=25, foot_lift=0.12, lean=4, elbow=30),
    _table2("tired", (20, 69, 13), (20, 62, 15), 0.63, stride=1.15, arm_swing=6, arm_lag=0.12, bob=0.035,
            sway=0.035, strike_angle=8, toe_off_angle=35, foot_lift=0.085, lean=12, pelvis_yaw=3, elbow=8),
)}


@dataclass(frozen=True)
class TrueStance:
    """Ground-truth key times of one stance, 0-based frames at the clip's fps.

    ss: first ground contact (heel strike: the ankle stops, the toe still moves; toe
    strike: the toe stops first); ff: both ankle and toe planted (foot flat); ms: frame in
    [ff, ho] where the other (swing) foot's ankle is highest; ho: heel off (the ankle
    starts moving); es: last frame the toe is on the ground.
    """

    foot: str
    ss: int
    ff: int
    ms: int
    ho: int
    es: int


@dataclass(frozen=True)
class SynthWalk:
    """A generated clip and its ground truth; leg_length is in clip units."""

    motion: Motion
    stances: list[TrueStance]
    profile: GaitProfile
    leg_length: float
    fps: float


# ---------------------------------------------------------------- skeleton layouts

_SIDE_SIGN = {"l": 1.0, "r": -1.0}


def _joint_table() -> dict[str, tuple[str | None, tuple[float, float, float], tuple[float, float, float] | None]]:
    """Canonical joints: key -> (parent key, rest offset, End Site offset)."""
    table = {
        "pelvis": (None, (0.0, _PELVIS_HEIGHT, 0.0), None),
        "spine": ("pelvis", (0.0, 0.12, 0.0), None),
        "chest": ("spine", (0.0, 0.16, 0.0), None),
        "neck": ("chest", (0.0, 0.26, 0.0), None),
        "head": ("neck", (0.0, 0.10, 0.0), (0.0, 0.20, 0.0)),
    }
    for side, s in _SIDE_SIGN.items():
        table.update({
            f"{side}_shoulder": ("chest", (0.03 * s, 0.21, -0.01), None),
            f"{side}_upper_arm": (f"{side}_shoulder", (0.17 * s, 0.0, 0.0), None),
            f"{side}_forearm": (f"{side}_upper_arm", (0.0, -0.33, 0.0), None),
            f"{side}_hand": (f"{side}_forearm", (0.0, -0.30, 0.0), (0.0, -0.10, 0.0)),
            f"{side}_hip": ("pelvis", (_HIP_SIDE * s, -_HIP_DROP, 0.0), None),
            f"{side}_knee": (f"{side}_hip", (0.0, -_THIGH, 0.0), None),
            f"{side}_ankle": (f"{side}_knee", (0.0, -_SHIN, 0.0), None),
            f"{side}_toe": (f"{side}_ankle", tuple(_TOE_OFFSET), (0.0, 0.0, _TOE_TIP)),
        })
    return table


_UPPER = ["spine", "chest", "neck", "head"] + [f"{s}_{r}" for s in "lr" for r in ("shoulder", "upper_arm", "forearm",
                                                                                    "hand")]
_LEGS = [f"{s}_{r}" for s in "lr" for r in ("hip", "knee", "ankle", "toe")]
_CMU_NAMES = {"pelvis": "Hips", "spine": "Spine", "chest": "Spine1", "neck": "Neck", "head": "Head"}
for _side, _word in (("l", "Left"), ("r", "Right")):
    _CMU_NAMES.update({f"{_side}_shoulder": f"{_word}Shoulder", f"{_side}_upper_arm": f"{_word}Arm",
                       f"{_side}_forearm": f"{_word}ForeArm", f"{_side}_hand": f"{_word}Hand",
                       f"{_side}_hip": f"{_word}UpLeg", f"{_side}_knee": f"{_word}Leg",
                       f"{_side}_ankle": f"{_word}Foot", f"{_side}_toe": f"{_word}ToeBase"})
_BANDAI_NAMES = {"root": "joint_Root", "pelvis": "Hips", "spine": "Spine", "chest": "Chest", "neck": "Neck",
                 "head": "Head"}
for _side, _suffix in (("l", "_L"), ("r", "_R")):
    _BANDAI_NAMES.update({f"{_side}_shoulder": f"Shoulder{_suffix}", f"{_side}_upper_arm": f"UpperArm{_suffix}",
                          f"{_side}_forearm": f"LowerArm{_suffix}", f"{_side}_hand": f"Hand{_suffix}",
                          f"{_side}_hip": f"UpperLeg{_suffix}", f"{_side}_knee": f"LowerLeg{_suffix}",
                          f"{_side}_ankle": f"Foot{_suffix}", f"{_side}_toe": f"Toes{_suffix}"})

_POS = ("Xposition", "Yposition", "Zposition")
_LAYOUTS = {
    # naming: (joint keys in file order, key -> name, root channels, other channels)
    "bandai": (["root", "pelvis"] + _UPPER + _LEGS, _BANDAI_NAMES, _POS + ("Zrotation", "Xrotation", "Yrotation"),
               _POS + ("Zrotation", "Xrotation", "Yrotation")),
    "cmu": (["pelvis"] + _LEGS + _UPPER, _CMU_NAMES, _POS + ("Zrotation", "Yrotation", "Xrotation"),
            ("Zrotation", "Yrotation", "Xrotation")),
    "mixamo": (["pelvis"] + _UPPER + _LEGS, {k: f"mixamorig:{v}" for k, v in _CMU_NAMES.items()},
               _POS + ("Zrotation", "Xrotation", "Yrotation"), ("Zrotation", "Xrotation", "Yrotation")),
}


@dataclass(frozen=True)
class _Layout:
    keys: list[str]
    skeleton: Skeleton          # canonical axes, leg-length units
    index: dict[str, int]
    motion_joint: int           # the joint whose position channels carry the root motion


def _layout(naming: str) -> _Layout:
    keys, names, root_channels, channels = _LAYOUTS[naming]
    table = _joint_table()
    table["root"] = (None, (0.0, 0.0, 0.0), None)
    if "root" in keys:
        table["pelvis"] = ("root",) + table["pelvis"][1:]
    index = {k: i for i, k in enumerate(keys)}
    parents = [-1 if table[k][0] is None else index[table[k][0]] for k in keys]
    offsets = np.array([table[k][1] for k in keys])
    chans = tuple(root_channels if p < 0 else channels for p in parents)
    ends = tuple((index[k], np.array(table[k][2])) for k in keys if table[k][2] is not None)
    skeleton = Skeleton(tuple(names[k] for k in keys), np.array(parents), offsets, chans, ends)
    return _Layout(keys, skeleton, index, index["pelvis"])


# ---------------------------------------------------------------- small vector helpers

def _rot(axis: int, angle: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations about a canonical axis (0 x, 1 y, 2 z) by angles in radians."""
    angle = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(angle), np.sin(angle)
    out = np.zeros(angle.shape + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    out[..., axis, axis] = 1.0
    out[..., i, i] = c
    out[..., j, j] = c
    out[..., i, j] = -s
    out[..., j, i] = s
    return out


def _foot_rotation(yaw: float, pitch: np.ndarray) -> np.ndarray:
    """Global foot orientation: toe-out yaw, then pitch (positive = toe up)."""
    return _rot(1, np.full_like(pitch, yaw)) @ _rot(0, -pitch)


def _ankle_about_toe(toe: np.ndarray, yaw: float, pitch: np.ndarray) -> np.ndarray:
    return toe - _foot_rotation(yaw, pitch) @ _TOE_OFFSET


def _toe_from_ankle(ankle: np.ndarray, yaw: float, pitch: np.ndarray) -> np.ndarray:
    return ankle + _foot_rotation(yaw, pitch) @ _TOE_OFFSET


def _hermite(u: np.ndarray, p0, m0, p1, m1) -> np.ndarray:
    """Cubic Hermite on u in [0, 1]; slopes are per unit u. Broadcasts over trailing axes."""
    u2, u3 = u * u, u * u * u
    h00, h10, h01, h11 = 2 * u3 - 3 * u2 + 1, u3 - 2 * u2 + u, -2 * u3 + 3 * u2, u3 - u2
    return h00 * p0 + h10 * m0 + h01 * p1 + h11 * m1


def _normalize(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


# ---------------------------------------------------------------- gait timeline

@dataclass(frozen=True)
class _Foot:
    """Per-stance events (integer frames) and trajectories (per frame) of one foot."""

    side: float
    ss: np.ndarray
    ff: np.ndarray
    ho: np.ndarray
    es: np.ndarray
    ankle: np.ndarray | None = None     # (F, 3)
    pitch: np.ndarray | None = None     # (F,)
    toe_bend: np.ndarray | None = None  # (F,) toe joint dorsiflexion


# Rate shapes of the FS and PO pitch curves (fractions of the phase's mean rate): the
# rolling foot leaves at 0.8 and lands at 1.2 of it; the heel rises from 0.6 to 1.4 of it,
# as a push-off accelerates. Every contact and lift is a clear change of speed.
_LAND_START, _LIFT_START = 0.8, 0.6


def _landing_curve(u: np.ndarray) -> np.ndarray:
    return 1.0 - (_LAND_START * u + (1.0 - _LAND_START) * u * u)


def _lift_curve(u: np.ndarray) -> np.ndarray:
    return _LIFT_START * u + (1.0 - _LIFT_START) * u * u


def _events(profile: GaitProfile, fps: float, cycles: float) -> tuple[dict[str, _Foot], float, float, int]:
    period = profile.cycle * fps
    stance = {f: profile.stance(f) * fps for f in FEET}
    # Right contact placed so both double-support (or flight) intervals are equal.
    right_offset = (stance["left"] + period - stance["right"]) / 2.0
    first_left = profile.swing * fps / 2.0   # frame 0 is mid-swing of the left foot
    frames = int(round((cycles + 0.5) * period)) + 1
    count = int(math.ceil(cycles)) + 5
    k = np.arange(-2, count - 2, dtype=np.float64)
    feet = {}
    for foot, start in (("left", first_left), ("right", first_left + right_offset)):
        fs, ff, po = (d * fps for d in profile.phases(foot))
        ss = start + k * period
        events = [np.rint(ss), np.rint(ss + fs), np.rint(ss + fs + ff), np.rint(ss + fs + ff + po)]
        feet[foot] = _Foot(1.0 if foot == "left" else -1.0, *(e.astype(np.int64) for e in events))
    return feet, period, first_left, frames


# ---------------------------------------------------------------- body motion

def _pelvis_motion(profile: GaitProfile, t: np.ndarray, period: float, first_left: float, speed: float):
    """Pelvis position without its base height (F, 3), rotation (F, 3, 3), gait phase, yaw and roll at frames t."""
    t = np.asarray(t, dtype=np.float64)
    frames = len(t)
    phase = 2 * np.pi * (t - first_left) / period
    fs, ff, _ = profile.phases("left")
    mid = 2 * np.pi * (fs + ff / 2) / profile.cycle
    bob = profile.bob * np.cos(2 * (phase - mid)) * (-1.0 if profile.has_flight else 1.0)
    position = np.stack([profile.sway * np.cos(phase - mid), bob, speed * t], axis=1)
    yaw = -math.radians(profile.pelvis_yaw) * np.cos(phase)
    roll = math.radians(profile.pelvis_roll) * np.cos(phase - mid)
    tilt = np.full(frames, math.radians(4.0 + 0.3 * profile.lean))
    rotation = _rot(1, yaw) @ _rot(2, roll) @ _rot(0, tilt)
    return position, rotation, phase, yaw, roll


def _hip_positions(position: np.ndarray, rotation: np.ndarray, side: float) -> np.ndarray:
    return position + rotation @ np.array([_HIP_SIDE * side, -_HIP_DROP, 0.0])


def _place_feet(profile: GaitProfile, feet: dict[str, _Foot], hip_at, yaw: dict[str, float]) -> dict[str, np.ndarray]:
    """Planted ankle position (N, 3) of every stance, where the hip reaches equally far at SS and at ES.

    hip_at(frames, side) gives hip positions at any frames, so stances outside the clip are placed too.
    """
    strike = math.radians(profile.strike_angle)
    toe_off = math.radians(profile.toe_off_angle)
    placed = {}
    for foot, f in feet.items():
        flat_toe = _toe_from_ankle(np.zeros(3), yaw[foot], np.zeros(1))[0]
        at_es = _ankle_about_toe(flat_toe, yaw[foot], np.array([-toe_off]))[0]
        at_ss = np.zeros(3) if profile.strike == "heel" else _ankle_about_toe(flat_toe, yaw[foot],
                                                                                np.array([-strike]))[0]
        ss_hip, es_hip = hip_at(f.ss, f.side), hip_at(f.es, f.side)
        planted = np.zeros((len(f.ss), 3))
        planted[:] = (_FOOT_SIDE * f.side, _ANKLE_HEIGHT, 0.0)
        forward = (ss_hip[:, 2] + es_hip[:, 2]) / 2
        for width in (1.2, 0.012):  # coarse then fine grid search of the forward position
            grid = forward[:, None] + np.linspace(-width, width, 481)[None, :]
            anchor = np.repeat(planted[:, None, :], grid.shape[1], axis=1)
            anchor[..., 2] = grid
            reach = np.minimum(_soft_allowed(ss_hip[:, None], anchor + at_ss),
                               _soft_allowed(es_hip[:, None], anchor + at_es))
            forward = grid[np.arange(len(grid)), np.argmax(reach, axis=1)]
        planted[:, 2] = forward
        placed[foot] = planted
    return placed


def _soft_allowed(hip: np.ndarray, ankle: np.ndarray) -> np.ndarray:
    """Highest pelvis base height at which the hip still reaches the ankle (hip given at base 0).

    Beyond reach the value drops steeply instead of failing, so searches and checks can use it.
    """
    horizontal = (hip[..., 0] - ankle[..., 0]) ** 2 + (hip[..., 2] - ankle[..., 2]) ** 2
    return ankle[..., 1] + np.sqrt(np.maximum(_REACH ** 2 - horizontal, 0.0)) - 10.0 * np.maximum(
        horizontal - _REACH ** 2, 0.0) - hip[..., 1]


def _swing_peaks(feet: dict[str, _Foot]) -> dict[str, np.ndarray]:
    """Frame of each swing's ankle peak: inside the other foot's foot-flat window."""
    peaks = {}
    for foot, other in (("left", "right"), ("right", "left")):
        f, o = feet[foot], feet[other]
        start, end = f.es[:-1], f.ss[1:]
        middle = (start + end) / 2
        n = np.clip(np.searchsorted(o.ss, middle, side="right") - 1, 0, len(o.ss) - 1)
        margin = 0.2 * (end - start)
        low = np.maximum(o.ff[n], start + margin)
        high = np.minimum(o.ho[n], end - margin)
        peak = np.where(low <= high, (low + high) / 2, np.clip((o.ff[n] + o.ho[n]) / 2, start + 1, end - 1))
        peaks[foot] = np.append(np.rint(peak).astype(np.int64), 0)
    return peaks


def _foot_trajectory(profile: GaitProfile, f: _Foot, planted: np.ndarray, yaw: float, peak: np.ndarray,
                     frames: int) -> _Foot:
    """Ankle position, foot pitch and toe bend per frame for one foot."""
    strike = math.radians(profile.strike_angle)
    toe_off = math.radians(profile.toe_off_angle)
    heel = profile.strike == "heel"
    toes = _toe_from_ankle(planted, yaw, np.zeros(len(planted)))
    t = np.arange(frames, dtype=np.float64)
    n = np.clip(np.searchsorted(f.ss, t, side="right") - 1, 0, len(f.ss) - 2)
    ss, ff, ho, es, nxt = f.ss[n], f.ff[n], f.ho[n], f.es[n], f.ss[n + 1]

    def unit(a, b):
        return np.clip((t - a) / np.maximum(b - a, 1), 0.0, 1.0)

    # Stance: FS, FF, PO.
    u_fs, u_po = unit(ss, ff), unit(ho, es)
    pitch_fs = (strike if heel else -strike) * _landing_curve(u_fs)
    pitch_po = -toe_off * _lift_curve(u_po)
    ankle_fs = planted[n] if heel else _ankle_about_toe(toes[n], yaw, pitch_fs)
    ankle_po = _ankle_about_toe(toes[n], yaw, pitch_po)

    # Swing from ES of stance m to SS of stance m + 1, as per-stance boundary conditions.
    m = np.arange(len(f.ss) - 1)
    length = (f.ss[m + 1] - f.es[m]).astype(np.float64)
    po_len = np.maximum(f.es[m] - f.ho[m], 1).astype(np.float64)
    fs_len = np.maximum(f.ff[m + 1] - f.ss[m + 1], 1).astype(np.float64)
    eps = 1e-6
    pitch0 = np.full(len(m), -toe_off)
    rate0 = -toe_off * (2.0 - _LIFT_START) / po_len      # per frame, end of the PO curve
    start = _ankle_about_toe(toes[m], yaw, pitch0)
    start_velocity = (_ankle_about_toe(toes[m], yaw, pitch0 + eps) - start) / eps * rate0[:, None]
    pitch1 = np.full(len(m), strike if heel else -strike)
    rate1 = (-1.0 if heel else 1.0) * _LAND_START * strike / fs_len  # per frame, start of the FS curve
    end = planted[m + 1] if heel else _ankle_about_toe(toes[m + 1], yaw, pitch1)
    end_rotation = 0.0 if heel else (_ankle_about_toe(toes[m + 1], yaw, pitch1 + eps) - end) / eps * rate1[:, None]
    top = np.maximum(start[:, 1], end[:, 1]) + profile.foot_lift
    u_peak = np.clip((peak[m] - f.es[m]) / length, 0.1, 0.9)
    rise, fall = u_peak * length, (1 - u_peak) * length
    # Contact joint velocities: the toe leaves with an upward kick, the landing joint
    # arrives moving down and slightly forward, so lift-off and contact are sharp.
    kick = 0.3 * (top - start[:, 1]) / rise
    descent = 0.6 * (top - end[:, 1]) / fall
    forward = 0.15 * (end[:, 2] - start[:, 2]) / length
    end_velocity = np.stack([np.zeros(len(m)), -descent, forward], axis=1) + end_rotation
    start_velocity = start_velocity + np.stack([np.zeros(len(m)), kick, np.zeros(len(m))], axis=1)

    u = unit(es, nxt)
    j = np.clip(n, 0, len(m) - 1)
    horizontal = _hermite(u[:, None], start[j], start_velocity[j] * length[j, None], end[j],
                          end_velocity[j] * length[j, None])
    up_slope0 = np.clip(start_velocity[j, 1] * rise[j] / (top[j] - start[j, 1]), 0.0, 3.0) * (top[j] - start[j, 1])
    up_slope1 = np.clip(-end_velocity[j, 1] * fall[j] / (top[j] - end[j, 1]), 0.0, 3.0) * (top[j] - end[j, 1])
    first = u <= u_peak[j]
    s1 = np.clip(u / u_peak[j], 0, 1)
    s2 = np.clip((u - u_peak[j]) / (1 - u_peak[j]), 0, 1)
    height = np.where(first, _hermite(s1, start[j, 1], up_slope0, top[j], 0.0),
                      _hermite(s2, top[j], 0.0, end[j, 1], -up_slope1))
    ankle_swing = horizontal.copy()
    ankle_swing[:, 1] = height
    pitch_swing = _hermite(u, pitch0[j], rate0[j] * length[j], pitch1[j], rate1[j] * length[j])

    in_fs, in_ff, in_po = t < ff, t < ho, t < es
    ankle = np.where(in_fs[:, None], ankle_fs, np.where(in_ff[:, None], planted[n],
                                                        np.where(in_po[:, None], ankle_po, ankle_swing)))
    pitch = np.where(in_fs, pitch_fs, np.where(in_ff, 0.0, np.where(in_po, pitch_po, pitch_swing)))
    # The toe segment stays flat on the ground while the heel is up; it relaxes in the air.
    relax = 1.0 - smoothstep(u / 0.4) + (0.0 if heel else smoothstep((u - 0.6) / 0.4))
    bend = np.maximum(-pitch, 0.0) * np.where(in_po, 1.0, relax)
    return replace(f, ankle=ankle, pitch=pitch, toe_bend=bend)


def _frame(x_axis: np.ndarray, y_axis: np.ndarray) -> np.ndarray:
    """Rotation matrices whose columns are x, y and x cross y."""
    return np.stack([x_axis, y_axis, np.cross(x_axis, y_axis)], axis=-1)


def _two_bone_ik(hip: np.ndarray, target: np.ndarray, pole: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Global thigh and shin rotations (F, 3, 3) putting the ankle on target, knee toward the pole."""
    v = target - hip
    d = np.linalg.norm(v, axis=1)
    d = np.clip(d, abs(_THIGH - _SHIN) + 1e-6, (_THIGH + _SHIN) * (1 - 1e-9))
    u = v / np.linalg.norm(v, axis=1, keepdims=True)
    cos_a = np.clip((_THIGH ** 2 + d ** 2 - _SHIN ** 2) / (2 * _THIGH * d), -1.0, 1.0)
    bend = _normalize(pole - np.sum(pole * u, axis=1, keepdims=True) * u)
    knee = hip + _THIGH * (cos_a[:, None] * u + np.sqrt(1 - cos_a ** 2)[:, None] * bend)
    ankle = hip + u * d[:, None]
    hinge = _normalize(np.cross(bend, u))
    thigh = _frame(hinge, (hip - knee) / _THIGH)
    shin = _frame(hinge, _normalize(knee - ankle))
    return thigh, shin


def _upper_body(profile: GaitProfile, phase: np.ndarray, yaw: np.ndarray, roll: np.ndarray, right_phase: float,
                arm_swing: float, arm_lag: float) -> dict[str, np.ndarray]:
    """Local rotations (F, 3, 3) of the spine, neck, head and arms."""
    lean = math.radians(profile.lean)
    out = {
        "spine": _rot(1, -0.6 * yaw) @ _rot(2, -0.7 * roll) @ _rot(0, 0.5 * lean - math.radians(4.0)),
        "chest": _rot(1, -0.9 * yaw) @ _rot(2, -0.3 * roll) @ _rot(0, np.full_like(yaw, 0.5 * lean)),
        "neck": _rot(1, 0.3 * yaw) @ _rot(0, np.full_like(yaw, -0.6 * lean)),
        "head": _rot(1, 0.2 * yaw) @ _rot(0, np.full_like(yaw, -0.4 * lean - 0.3 * math.radians(4.0))),
    }
    amplitude = math.radians(arm_swing)
    elbow = math.radians(profile.elbow)
    # Shoulder (clavicle), upper arm, forearm and hand all swing about their local x axis
    # (negative = forward); each peaks a third of the lag after its parent.
    gains = (0.25, 1.0, 0.5, 0.35)
    for side, s, arm_phase in (("l", 1.0, phase - right_phase), ("r", -1.0, phase)):
        swings = [g * amplitude * np.cos(arm_phase - 2 * np.pi * arm_lag * k / 3) for k, g in enumerate(gains)]
        out[f"{side}_shoulder"] = _rot(0, -swings[0])
        out[f"{side}_upper_arm"] = _rot(2, np.full_like(phase, s * math.radians(8.0))) @ _rot(0, -swings[1])
        out[f"{side}_forearm"] = _rot(0, -(elbow + swings[2]))
        out[f"{side}_hand"] = _rot(0, -swings[3]) @ _rot(2, np.full_like(phase, -s * math.radians(5.0)))
    return out


def _turn_between(current: np.ndarray, wanted: np.ndarray) -> np.ndarray:
    """Shortest-arc rotations (F, 3, 3) taking unit vectors `current` onto `wanted` (Rodrigues)."""
    ax, ay, az = np.cross(current, wanted).T
    zero = np.zeros_like(ax)
    skew = np.stack([np.stack([zero, -az, ay], -1), np.stack([az, zero, -ax], -1),
                     np.stack([-ay, ax, zero], -1)], axis=1)
    cos = np.sum(current * wanted, axis=1)
    return np.eye(3) + skew + skew @ skew / (1.0 + cos)[:, None, None]


def _add_noise(layout: _Layout, matrices: np.ndarray, translations: np.ndarray, noise: float,
               rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Jitter every joint by `noise` (std per axis) while keeping bone lengths; new local rotations and translations.

    The root-motion joint moves by its own jitter; every joint with a single child turns
    its bone toward the child's jittered position, so a joint keeps its own jitter across
    its bone and its parent's along it (both of the same size). Joints with several
    children (pelvis, chest) move rigidly with their parent.
    """
    skeleton = layout.skeleton
    frames, joints = matrices.shape[:2]
    quats = Rotation.from_matrix(matrices.reshape(-1, 3, 3)).as_quat().reshape(frames, joints, 4)
    pose = forward_kinematics(skeleton, quats, translations)
    targets = pose.positions + rng.normal(0.0, noise, pose.positions.shape)
    positions, rotations = pose.positions.copy(), pose.rotations.copy()
    parents = skeleton.parents
    for j in range(joints):
        parent = int(parents[j])
        if j == layout.motion_joint:
            positions[:, j] = targets[:, j]
        elif parent >= 0:
            positions[:, j] = positions[:, parent] + rotations[:, parent] @ skeleton.offsets[j]
        children = skeleton.children(j)
        if len(children) == 1 and children[0] != layout.motion_joint:
            bone = _normalize(pose.rotations[:, j] @ skeleton.offsets[children[0]])
            wanted = _normalize(targets[:, children[0]] - positions[:, j])
            rotations[:, j] = _turn_between(bone, wanted) @ pose.rotations[:, j]
    local = rotations.copy()
    has_parent = parents >= 0
    local[:, has_parent] = np.transpose(rotations[:, parents[has_parent]], (0, 1, 3, 2)) @ rotations[:, has_parent]
    moved = translations.copy()
    motion_parent = parents[layout.motion_joint]
    moved[:, layout.motion_joint] = positions[:, layout.motion_joint] if motion_parent < 0 else np.einsum(
        "fji,fj->fi", rotations[:, motion_parent], positions[:, layout.motion_joint] - positions[:, motion_parent])
    return local, moved


def _basis(up: str) -> np.ndarray:
    """Canonical (x left, y up, z forward) to output axes: Z-up faces -Y."""
    return np.eye(3) if up == "y" else _rot(0, np.array(math.pi / 2))


def _checked_profile(profile: str | GaitProfile, cycles: float, fps: float, units: str, up: str, naming: str,
                     noise: float, arm_swing: float | None, arm_lag: float | None, in_place: bool) -> GaitProfile:
    if isinstance(profile, str):
        if profile not in PROFILES:
            raise ValueError(f"unknown gait profile {profile!r}; profiles: {', '.join(PROFILES)}")
        profile = PROFILES[profile]
    if not isinstance(profile, GaitProfile):
        raise ValueError(f"profile must be a name or a GaitProfile, got {type(profile).__name__}")
    if units not in METRES_PER_UNIT:
        raise ValueError(f"unknown units {units!r}; choose one of {', '.join(METRES_PER_UNIT)}")
    if up not in UP_AXES:
        raise ValueError(f"unknown up axis {up!r}; choose 'y' or 'z'")
    if naming not in NAMINGS:
        raise ValueError(f"unknown naming {naming!r}; choose one of {', '.join(NAMINGS)}")
    if not (math.isfinite(fps) and 1.0 <= fps <= 2000.0):
        raise ValueError(f"fps must be between 1 and 2000, got {fps}")
    if not (math.isfinite(cycles) and 1.0 <= cycles <= 1000.0):
        raise ValueError(f"cycles must be between 1 and 1000, got {cycles}")
    if not (math.isfinite(noise) and 0.0 <= noise <= 0.1):
        raise ValueError(f"noise must be between 0 and 0.1 (fraction of leg length), got {noise}")
    overrides = {k: v for k, v in (("arm_swing", arm_swing), ("arm_lag", arm_lag)) if v is not None}
    profile = replace(profile, **overrides, **({"stride": 0.0} if in_place else {}))
    profile.validate()
    return profile


def synth_walk(profile: str | GaitProfile = "basic", cycles: float = 4, fps: float = 120, units: str = "cm",
               up: str = "y", naming: str = "bandai", noise: float = 0.0, seed: int = 0,
               arm_swing: float | None = None, arm_lag: float | None = None, in_place: bool = False) -> SynthWalk:
    """Generate a walk with `cycles` complete stances per foot and its ground-truth key times.

    profile: a name in PROFILES or a GaitProfile; units: "cm", "m", "inches" or "cmu";
    up: "y" or "z"; naming: "bandai", "cmu" or "mixamo"; noise: joint jitter std as a
    fraction of leg length (seeded); arm_swing/arm_lag override the profile's; in_place:
    walk on the spot (no root travel). The clip lasts cycles + 1/2 gait cycles and starts
    and ends in mid-swing of a foot.
    """
    profile = _checked_profile(profile, cycles, fps, units, up, naming, noise, arm_swing, arm_lag, in_place)
    feet, period, first_left, frames = _events(profile, fps, cycles)
    for foot, f in feet.items():
        if np.any(f.ss[1:] - f.es[:-1] < 3) or np.any(np.diff(np.stack([f.ss, f.ff, f.ho, f.es]), axis=0) < 1):
            raise ValueError(f"{fps} fps is too low for profile {profile.name!r}: a phase of the {foot} foot "
                             f"is shorter than a frame")

    # Feet first (in world space), then the pelvis height that lets both legs reach them.
    speed = profile.stride / period
    position, pelvis_rot, phase, yaw, roll = _pelvis_motion(profile, np.arange(frames), period, first_left, speed)
    toe_yaw = {foot: _TOE_OUT * feet[foot].side for foot in FEET}

    def hip_at(frame: np.ndarray, side: float) -> np.ndarray:
        at, rotation = _pelvis_motion(profile, frame, period, first_left, speed)[:2]
        return _hip_positions(at, rotation, side)

    planted = _place_feet(profile, feet, hip_at, toe_yaw)
    peaks = _swing_peaks(feet)
    feet = {foot: _foot_trajectory(profile, feet[foot], planted[foot], toe_yaw[foot], peaks[foot], frames)
            for foot in FEET}
    hips = {foot: _hip_positions(position, pelvis_rot, feet[foot].side) for foot in FEET}
    base = min(float(np.min(_soft_allowed(hips[foot], feet[foot].ankle))) for foot in FEET)
    if base < 0.75 * _PELVIS_HEIGHT:
        raise ValueError(f"the stride of profile {profile.name!r} ({profile.stride} leg lengths) is too long for "
                         f"its stance: the pelvis would have to drop to {base / _PELVIS_HEIGHT:.0%} of standing height")
    lift = np.array([0.0, min(base, _PELVIS_HEIGHT), 0.0])
    position, hips = position + lift, {foot: h + lift for foot, h in hips.items()}

    # Legs by IK (global rotations), upper body procedurally (local rotations).
    forward = _normalize(pelvis_rot[:, :, 2] * np.array([1.0, 0.0, 1.0]))
    local = _upper_body(profile, phase, yaw, roll, 2 * np.pi * (feet["right"].ss[2] - feet["left"].ss[2]) / period,
                        profile.arm_swing, profile.arm_lag)
    local["pelvis"] = pelvis_rot
    for foot in FEET:
        f, side = feet[foot], foot[0]
        foot_forward = np.array([math.sin(toe_yaw[foot]), 0.0, math.cos(toe_yaw[foot])])
        thigh, shin = _two_bone_ik(hips[foot], f.ankle, _normalize(forward + foot_forward))
        ankle = _foot_rotation(toe_yaw[foot], f.pitch)
        local[f"{side}_hip"] = np.transpose(pelvis_rot, (0, 2, 1)) @ thigh
        local[f"{side}_knee"] = np.transpose(thigh, (0, 2, 1)) @ shin
        local[f"{side}_ankle"] = np.transpose(shin, (0, 2, 1)) @ ankle
        local[f"{side}_toe"] = _rot(0, -f.toe_bend)

    layout = _layout(naming)
    skeleton = layout.skeleton
    joints = skeleton.joint_count
    matrices = np.broadcast_to(np.eye(3), (frames, joints, 3, 3)).copy()
    for key, value in local.items():
        matrices[:, layout.index[key]] = value
    translations = np.broadcast_to(skeleton.offsets, (frames, joints, 3)).copy()
    translations[:, layout.motion_joint] = position
    if noise > 0:
        matrices, translations = _add_noise(layout, matrices, translations, noise, np.random.default_rng(seed))

    scale = LEG_LENGTH_M / METRES_PER_UNIT[units]
    basis = _basis(up)
    out_skeleton = Skeleton(skeleton.names, skeleton.parents, scale * skeleton.offsets @ basis.T, skeleton.channels,
                            tuple((j, scale * basis @ o) for j, o in skeleton.end_sites))
    quats = Rotation.from_matrix((basis @ matrices @ basis.T).reshape(-1, 3, 3)).as_quat().reshape(frames, joints, 4)
    meta = {"source": "synth", "profile": profile.name, "naming": naming, "units": units, "up": up}
    motion = Motion.from_pose(out_skeleton, 1.0 / fps, quats, scale * translations @ basis.T, name=profile.name,
                              meta=meta)
    return SynthWalk(motion, _true_stances(feet, frames), profile, scale, float(fps))


def _true_stances(feet: dict[str, _Foot], frames: int) -> list[TrueStance]:
    """Stances whose every key time is inside the clip, with a frame of motion on both sides."""
    out = []
    for foot, other in (("left", "right"), ("right", "left")):
        f, o = feet[foot], feet[other]
        for ss, ff, ho, es in zip(f.ss, f.ff, f.ho, f.es):
            if ss < 1 or es > frames - 2:
                continue
            ms = ff + int(np.argmax(o.ankle[ff:ho + 1, 1]))
            out.append(TrueStance(foot, int(ss), int(ff), int(ms), int(ho), int(es)))
    return sorted(out, key=lambda s: s.ss)


def write_example_library(folder: str | Path) -> list[Path]:
    """Write the bundled example clips (one per profile: 30 fps, cm, Y-up, Bandai-Namco names, 4 cycles)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for name in PROFILES:
        walk = synth_walk(name, cycles=4, fps=30, units="cm", up="y", naming="bandai")
        path = folder / f"{name}.bvh"
        write_bvh(walk.motion, path)
        paths.append(path)
    return paths
