"""Loop cycles made to walk on the spot, on one canonical phase, for blending along a path.

A cycle *in place* keeps of its root only the sway and bob about the cycle's mean travel line
(heading drift removed linearly), turned to the canonical forward axis; its forward progress is
kept as a curve, and each foot's lock weight as a periodic curve from its stances. The cycles of
one synthesis share phase knots (the key times they all have, `common_knots`), so a fractional
frame of one maps to the same gait phase in every other (`sample_cycle`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from locomotion.core.ops import smoothstep
from locomotion.core.quat import continuous, slerp
from locomotion.gait.cycle import Cycle, parent_transform
from locomotion.gait.keytimes import Stance
from locomotion.gait.rig import SIDES, BodyMeasures, signed_angle
from locomotion.path.geometry import unit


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
    direction = unit(travel) if stride > 1e-9 * body.leg_length else body.forward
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


def _roll(c: InPlace, k: int) -> InPlace:
    """The same in-place cycle starting at its frame k."""
    n = c.frames
    order = (np.arange(n) + k) % n
    f = c.forward
    ahead = np.arange(n + 1) + k
    forward = np.where(ahead <= n, f[np.minimum(ahead, n)], f[np.clip(ahead - n, 0, n)] + c.stride) - f[k]
    return InPlace(continuous(c.root_rot[order], axis=0), c.root_pos[order], c.local[order], c.local_trans[order],
                   forward, c.knots, c.lock[:, order], n, c.stride, c.label)


def common_knots(cycles: list[Cycle], starts: list[int]) -> list[np.ndarray]:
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


def with_knots(c: InPlace, knots: np.ndarray) -> InPlace:
    """The same in-place cycle with other phase knots."""
    return InPlace(c.root_rot, c.root_pos, c.local, c.local_trans, c.forward, knots, c.lock, c.frames, c.stride,
                   c.label)


def sample_cycle(c: InPlace, x: np.ndarray):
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
