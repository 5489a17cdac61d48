"""Independent naturalness measures for bench_naturalness.py.

Nothing here comes from the code it judges: forward kinematics from the raw BVH channels
(scipy Rotation on each joint's own Euler order), joint roles from a small name table,
and a contact rule of its own (issue 9): a foot is down while its ankle or toe is within
3% L of that joint's planted level (its 5th-percentile height) and slower than 0.2 L/s,
with a 0.1 s median filter. The motion measured is a loop cycle repeated a whole number of
times (`copies`), so the cycle length is known by construction.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import median_filter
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


def _hinge_local(positions, matrices, r, side: str, kind: str) -> np.ndarray:
    """(F, 3) cross(upper bone, lower bone) of an elbow or knee, in the upper bone's joint frame."""
    top, mid, end = ((f"{side}_shoulder", f"{side}_elbow", f"{side}_wrist") if kind == "elbow"
                     else (f"{side}_hip", f"{side}_knee", f"{side}_ankle"))
    upper = positions[:, r[mid]] - positions[:, r[top]]
    lower = positions[:, r[end]] - positions[:, r[mid]]
    cross = np.cross(upper / np.linalg.norm(upper, axis=1, keepdims=True),
                     lower / np.linalg.norm(lower, axis=1, keepdims=True))
    return np.einsum("fji,fj->fi", matrices[:, r[top]], cross)   # R^T cross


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

    down = {}
    window = max(1, int(round(0.1 * fps))) | 1
    for side in "lr":
        either = np.zeros(frames, dtype=bool)
        for joint in (f"{side}_ankle", f"{side}_toe"):
            height = positions[:, r[joint], up] * sign
            level = np.percentile(height, 5)
            speed = np.linalg.norm(np.gradient(positions[:, r[joint]], axis=0), axis=1) * fps / leg
            either |= (height - level < 0.03 * leg) & (speed < 0.2)
        down[side] = median_filter(either.astype(np.uint8), size=window, mode="wrap").astype(bool)[mid]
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
    return Measured(float(pop), arm_leg, head_range, features, axes, reach, step, positions, matrices, r)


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
