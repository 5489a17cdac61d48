"""Independent naturalness measures for bench_naturalness.py.

Nothing here comes from the code it judges: forward kinematics from the raw BVH channels
(scipy Rotation on each joint's own Euler order), joint roles from a small name table,
and a contact rule of its own (issue 9): a foot is down while its ankle or toe is within
3% L of that joint's planted level (its 5th-percentile height) and slower than 0.2 L/s,
with a 0.1 s median filter. The motion measured is a loop cycle repeated a whole number of
times (`copies`), so the cycle length is known by construction; cycle figures are read off
the middle copy (of 3 or more), figures about frame-to-frame changes off the whole repeat, so
the loop seams between copies are inside.

What `measure` reads (L = leg length, hip to knee to ankle at frame 0):
- pop: largest pelvis-relative joint move between frames over its median;
- arm_leg: per arm, correlation of the wrist's forward position relative to the pelvis with the
  opposite ankle's (arm-leg coordination); arm_swing: the range of that wrist position, L;
- head_range: largest head world-orientation angle from its mean, degrees; head_bob: range of the
  head's height, L; head_humps: maxima of the head height per cycle;
- features: each foot's stance share, double-support share, pelvis ground-speed CV (std/mean,
  central differences), each wrist's lag behind the opposite ankle (cycle fractions); limp =
  |stance share L - stance share R|;
- pelvis_peak: largest pelvis ground speed between consecutive frames, L/s (seams included);
- hinge angles: each elbow's and knee's flexion, degrees, signed about the clip's own hinge axis
  (0 = straight, negative = bent backwards); knee_straightest: each knee's smallest flexion while
  its foot is down (over the whole cycle it passed a knee that straightens at the strike and stays
  bent through the stance); snap: the largest |second difference| of any of the four flexions times fps^2,
  deg/s^2, over the whole repeat, with where it happens (snap_at);
- swing_humps: per foot, the number of maxima of the swing ankle's speed in each swing (the
  contact rule's off-ground runs of the middle copy, one frame either side), after a 3-frame
  moving average and with a prominence of at least 5 % of that swing's peak speed and 0.05 L/s.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import median_filter, uniform_filter1d
from scipy.signal import find_peaks
from scipy.spatial.transform import Rotation

ROLE_NAMES = {
    "pelvis": ("Hips",), "head": ("Head",),
    "l_shoulder": ("UpperArm_L", "LeftArm"), "r_shoulder": ("UpperArm_R", "RightArm"),
    "l_elbow": ("LowerArm_L", "LeftForeArm"), "r_elbow": ("LowerArm_R", "RightForeArm"),
    "l_wrist": ("Hand_L", "LeftHand"), "r_wrist": ("Hand_R", "RightHand"),
    "l_hip": ("UpperLeg_L", "LeftUpLeg"), "r_hip": ("UpperLeg_R", "RightUpLeg"),
    "l_knee": ("LowerLeg_L", "LeftLeg"), "r_knee": ("LowerLeg_R", "RightLeg"),
    "l_ankle": ("Foot_L", "LeftFoot"), "r_ankle": ("Foot_R", "RightFoot"),
    "l_toe": ("Toes_L", "LeftToeBase"), "r_toe": ("Toes_R", "RightToeBase"),
}
FEATURES = ("stance_L", "stance_R", "double_support", "pelvis_speed_cv", "wrist_lag_L", "wrist_lag_R")
HINGES = ("l_knee", "r_knee", "l_elbow", "r_elbow")
HUMP_PROMINENCE = (0.05, 0.05)   # swing-speed maxima: at least this share of the swing's peak and this many L/s


def roles(names) -> dict[str, int]:
    """Role -> joint index by name (Bandai-Namco and CMU/Mixamo spellings)."""
    plain = [n.split(":")[-1] for n in names]
    return {role: next(plain.index(c) for c in choices if c in plain) for role, choices in ROLE_NAMES.items()}


def fk(motion) -> tuple[np.ndarray, np.ndarray]:
    """World positions (F, J, 3) and rotations (F, J, 3, 3) from the motion's raw channels."""
    sk = motion.skeleton
    raw = np.asarray(motion.channels, dtype=float)
    frames = raw.shape[0]
    joints = len(sk.names)
    positions = np.zeros((frames, joints, 3))
    matrices = np.zeros((frames, joints, 3, 3))
    column = 0
    for j in range(joints):
        names = list(sk.channels[j])
        values = raw[:, column:column + len(names)]
        column += len(names)
        offset = np.broadcast_to(np.asarray(sk.offsets[j], dtype=float), (frames, 3)).copy()
        for k, axis in enumerate("XYZ"):
            if f"{axis}position" in names:
                offset[:, k] = values[:, names.index(f"{axis}position")]
        order = "".join(n[0].upper() for n in names if n.endswith("rotation"))
        if order:
            angles = np.stack([values[:, names.index(f"{a}rotation")] for a in order], axis=1)
            local = Rotation.from_euler(order, angles, degrees=True).as_matrix()
        else:
            local = np.broadcast_to(np.eye(3), (frames, 3, 3))
        parent = sk.parents[j]
        if parent < 0:
            matrices[:, j], positions[:, j] = local, offset
        else:
            matrices[:, j] = matrices[:, parent] @ local
            positions[:, j] = positions[:, parent] + np.einsum("fij,fj->fi", matrices[:, parent], offset)
    return positions, matrices


@dataclass
class Measured:
    """What the bench reads off one looped motion."""

    pop: float
    arm_leg: dict
    head_range: float
    features: np.ndarray
    hinge_axes: dict
    reach: float       # farthest an ankle gets from the pelvis on the ground plane, leg lengths
    step: float        # farthest apart the two ankles get on the ground plane, leg lengths
    positions: np.ndarray
    matrices: np.ndarray
    roles: dict
    arm_swing: dict | None = None         # side -> range of the wrist's forward position relative to the pelvis, L
    pelvis_peak: float = 0.0        # largest pelvis ground speed between frames over the whole repeat, L/s
    hinge_angles: dict | None = None      # hinge -> (F,) signed flexion over the whole repeat, degrees
    knee_straightest: dict | None = None  # "l"/"r" -> smallest knee flexion while its foot is down, degrees
    snap: float = 0.0               # largest |second difference| of a hinge flexion, deg/s^2
    snap_at: tuple = ()             # (hinge, frame in the cycle, frames per cycle) of that snap
    swing_humps: dict | None = None       # "l"/"r" -> list of speed maxima counts, one per swing of the cycle
    head_bob: float = 0.0           # range of the head's height over the cycle, L
    head_humps: int = 0             # maxima of the head's height per cycle
    fps: float = 30.0
    leg: float = 1.0

    @property
    def pelvis_cv(self) -> float:
        """Pelvis ground-speed variation over the cycle (std / mean): FEATURES' pelvis_speed_cv."""
        return float(self.features[FEATURES.index("pelvis_speed_cv")])

    @property
    def limp(self) -> float:
        """|stance share L - stance share R| by the contact rule."""
        return float(abs(self.features[0] - self.features[1]))


def _hinge_local(positions, matrices, r, side: str, kind: str) -> np.ndarray:
    """(F, 3) cross(upper bone, lower bone) of an elbow or knee, in the upper bone's joint frame."""
    top, mid, end = ((f"{side}_shoulder", f"{side}_elbow", f"{side}_wrist") if kind == "elbow"
                     else (f"{side}_hip", f"{side}_knee", f"{side}_ankle"))
    upper = positions[:, r[mid]] - positions[:, r[top]]
    lower = positions[:, r[end]] - positions[:, r[mid]]
    cross = np.cross(upper / np.linalg.norm(upper, axis=1, keepdims=True),
                     lower / np.linalg.norm(lower, axis=1, keepdims=True))
    return np.einsum("fji,fj->fi", matrices[:, r[top]], cross)   # R^T cross


def _hinge_bones(positions, r, side: str, kind: str) -> tuple[np.ndarray, np.ndarray]:
    top, mid, end = ((f"{side}_shoulder", f"{side}_elbow", f"{side}_wrist") if kind == "elbow"
                     else (f"{side}_hip", f"{side}_knee", f"{side}_ankle"))
    return positions[:, r[mid]] - positions[:, r[top]], positions[:, r[end]] - positions[:, r[mid]]


def flexion(positions, matrices, r, key: str, axis: np.ndarray) -> np.ndarray:
    """(F,) flexion of a hinge ("l_knee", ...), degrees: the angle between its bones, signed about `axis`
    (in the upper bone's joint frame, as hinge_axes), so it runs smoothly through straight."""
    side, kind = key.split("_")
    upper, lower = _hinge_bones(positions, r, side, kind)
    upper = upper / np.linalg.norm(upper, axis=1, keepdims=True)
    lower = lower / np.linalg.norm(lower, axis=1, keepdims=True)
    local = np.einsum("fji,fj->fi", matrices[:, r[f"{side}_{'shoulder' if kind == 'elbow' else 'hip'}"]],
                      np.cross(upper, lower))
    return np.degrees(np.arctan2(local @ axis, np.sum(upper * lower, axis=1)))


def snap(angles: dict, fps: float) -> tuple[float, str, int]:
    """Largest |second difference| of any hinge's flexion times fps^2 (deg/s^2), that hinge and frame."""
    best = (0.0, "", -1)
    for key, angle in angles.items():
        acc = np.abs(angle[2:] - 2.0 * angle[1:-1] + angle[:-2]) * fps * fps
        if acc.size and acc.max() > best[0]:
            best = (float(acc.max()), key, int(np.argmax(acc)) + 1)
    return best


def humps(signal: np.ndarray, floor: float = HUMP_PROMINENCE[1], share: float = HUMP_PROMINENCE[0]) -> int:
    """Maxima of a short signal after a 3-frame moving average, prominence >= max(share x its peak, floor)."""
    smooth = uniform_filter1d(np.asarray(signal, dtype=float), size=3, mode="nearest")
    if smooth.size < 3:
        return 0
    low = float(smooth.min()) - float(np.ptp(smooth)) - 1.0
    padded = np.concatenate([[low], smooth, [low]])   # a maximum at either end counts
    peaks, _ = find_peaks(padded, prominence=max(share * float(smooth.max()), floor))
    return int(peaks.size)


def runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) of each run of True."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)))


def measure(motion, copies: int, reference_axes: dict | None = None) -> Measured:
    """Naturalness measures of a loop cycle repeated `copies` times (the middle copy for cycle features)."""
    positions, matrices = fk(motion)
    r = roles(motion.skeleton.names)
    fps = 1.0 / motion.frame_time
    frames = positions.shape[0]
    n = frames // copies
    head_minus_foot = positions[0, r["head"]] - positions[0, r["l_ankle"]]
    up = int(np.argmax(np.abs(head_minus_foot)))
    sign = np.sign(head_minus_foot[up])
    leg = float(np.linalg.norm(positions[0, r["l_knee"]] - positions[0, r["l_hip"]])
                + np.linalg.norm(positions[0, r["l_ankle"]] - positions[0, r["l_knee"]]))
    flat = [a for a in range(3) if a != up]

    pelvis = positions[:, r["pelvis"]]
    relative = positions - pelvis[:, None]
    jumps = np.linalg.norm(np.diff(relative, axis=0), axis=-1).max(axis=1)
    pop = jumps.max() / np.median(jumps)   # DESIGN.md: joint moves relative to the pelvis

    travel = pelvis[-1, flat] - pelvis[0, flat]
    forward = np.zeros(3)
    forward[flat] = travel / max(np.linalg.norm(travel), 1e-12)
    mid = slice(n, 2 * n) if copies >= 3 else slice(0, n)

    def fwd(role):
        return (positions[mid, r[role]] - pelvis[mid]) @ forward

    arm_leg = {"left": float(np.corrcoef(fwd("l_wrist"), fwd("r_ankle"))[0, 1]),
               "right": float(np.corrcoef(fwd("r_wrist"), fwd("l_ankle"))[0, 1])}

    head = Rotation.from_matrix(matrices[mid, r["head"]])
    mean = head.mean()
    head_range = float(np.degrees((mean.inv() * head).magnitude().max()))

    down, down_all = {}, {}
    window = max(1, int(round(0.1 * fps))) | 1
    for side in "lr":
        either = np.zeros(frames, dtype=bool)
        for joint in (f"{side}_ankle", f"{side}_toe"):
            height = positions[:, r[joint], up] * sign
            level = np.percentile(height, 5)
            speed = np.linalg.norm(np.gradient(positions[:, r[joint]], axis=0), axis=1) * fps / leg
            either |= (height - level < 0.03 * leg) & (speed < 0.2)
        down_all[side] = median_filter(either.astype(np.uint8), size=window, mode="wrap").astype(bool)
        down[side] = down_all[side][mid]
    speed = np.linalg.norm(np.gradient(pelvis[:, flat], axis=0), axis=1)[mid]

    def lag(a, b):
        """Cycle fraction by which a trails b (circular cross-correlation peak)."""
        a, b = a - a.mean(), b - b.mean()
        corr = np.fft.ifft(np.fft.fft(a) * np.conj(np.fft.fft(b))).real
        shift = int(np.argmax(corr))
        return ((shift / a.size) + 0.5) % 1.0 - 0.5

    features = np.array([down["l"].mean(), down["r"].mean(), (down["l"] & down["r"]).mean(),
                         speed.std() / max(speed.mean(), 1e-12),
                         lag(fwd("l_wrist"), fwd("r_ankle")), lag(fwd("r_wrist"), fwd("l_ankle"))])
    axes = {}
    for side in "lr":
        for kind in ("elbow", "knee"):
            local = _hinge_local(positions, matrices, r, side, kind)
            total = local.sum(axis=0)
            axes[f"{side}_{kind}"] = total / max(np.linalg.norm(total), 1e-12)
    def ground(vector):
        flat_only = np.array(vector, dtype=float)
        flat_only[..., up] = 0.0
        return np.linalg.norm(flat_only, axis=-1)

    reach = max(float(ground(positions[:, r[f"{s}_ankle"]] - pelvis).max()) for s in "lr") / leg
    step = float(ground(positions[:, r["l_ankle"]] - positions[:, r["r_ankle"]]).max()) / leg

    arm_swing = {"left": float(np.ptp(fwd("l_wrist"))) / leg, "right": float(np.ptp(fwd("r_wrist"))) / leg}
    pelvis_peak = float(np.linalg.norm(np.diff(pelvis[:, flat], axis=0), axis=1).max()) * fps / leg
    angles = {key: flexion(positions, matrices, r, key, axes[key]) for key in HINGES}
    # While the foot is down: a knee that straightens only at the strike stays bent through the stance.
    knee_straightest = {s: float(angles[f"{s}_knee"][mid][down[s]].min() if down[s].any()
                                 else angles[f"{s}_knee"][mid].min()) for s in "lr"}
    snap_value, snap_hinge, snap_frame = snap(angles, fps)

    # Swing-foot speed maxima: the off-ground runs that start in the middle copy (a whole run, one frame either side).
    swing_humps = {}
    start = mid.start
    stop = mid.stop
    for side in "lr":
        ankle_speed = np.linalg.norm(np.gradient(positions[:, r[f"{side}_ankle"]], axis=0), axis=1) * fps / leg
        counts = []
        for a, b in runs(~down_all[side]):
            if start <= a < stop and a > 0 and b < frames:
                counts.append(humps(ankle_speed[a - 1:b + 1]))
        swing_humps[side] = counts

    head_height = positions[mid, r["head"], up] * sign
    head_bob = float(np.ptp(head_height)) / leg
    # Maxima of the head height per cycle, on the cycle as a loop (one cycle of context either side).
    loop = positions[:, r["head"], up] * sign / leg
    if copies >= 3:
        smooth = uniform_filter1d(loop, size=3, mode="nearest")
        peaks, _ = find_peaks(smooth, prominence=max(0.2 * head_bob, 0.002))
        head_humps = int(np.sum((peaks >= start) & (peaks < stop)))
    else:
        head_humps = humps(loop[mid], floor=0.002, share=0.0)
    return Measured(float(pop), arm_leg, head_range, features, axes, reach, step, positions, matrices, r,
                    arm_swing=arm_swing, pelvis_peak=pelvis_peak, hinge_angles=angles,
                    knee_straightest=knee_straightest, snap=snap_value,
                    snap_at=(snap_hinge, snap_frame % n if snap_frame >= 0 else -1, n), swing_humps=swing_humps,
                    head_bob=head_bob, head_humps=head_humps, fps=float(fps), leg=leg)


def hinge_reversals(m: Measured, axes: dict, slack_deg: float = 1.0) -> tuple[int, float]:
    """Frames (summed over elbows and knees) bent backwards about the reference axes past the slack, worst degrees."""
    count, worst = 0, 0.0
    for key, axis in axes.items():
        side, kind = key.split("_")
        local = _hinge_local(m.positions, m.matrices, m.roles, side, kind)
        signed = np.degrees(np.arcsin(np.clip(local @ axis, -1.0, 1.0)))
        bad = signed < -slack_deg
        count += int(bad.sum())
        if bad.any():
            worst = max(worst, float(-signed.min()))
    return count, worst
