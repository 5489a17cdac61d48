"""Loop cycles as data (paper III-2): key times, the ground transform, the Cycle, and what is done with one.

A Cycle holds N frames; frame N would be frame 0 moved by its ground transform. Here it is laid end
to end (`repeat`, `looped_track`, `repeated_pose`), given its wrap frame (`with_wrap`, `looped_track`
with `wrap`), read at any time of any lap (`looped_at`, `looped_rotations_at`) and its feet's contact
spans found (`cycle_spans`). Building one from a clip is loop.py.
"""
from __future__ import annotations

from collections.abc import Callable, Hashable
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
from scipy.spatial.transform import Rotation

from locomotion.core.kinematics import (
    Pose,
    forward_kinematics,
    global_pose,
    joints_below,
    rotation_of_matrices,
)
from locomotion.core.quat import continuous, multiply
from locomotion.core.skeleton import POSITION_CHANNELS, Motion, quat_to_euler
from locomotion.gait.contact import Span, contact_mask, longest_run
from locomotion.gait.keytimes import Stance
from locomotion.gait.rig import SIDES, BodyMeasures, Rig, foot_positions


@dataclass(frozen=True)
class KeyTime:
    """A key time of the cycle: kind "SS"/"MS"/"ES", foot, frame relative to the cycle start."""

    kind: str
    foot: str
    frame: int

    @property
    def label(self) -> str:
        return f"{self.kind}_{self.foot[0].upper()}"


def read_only(array: np.ndarray) -> np.ndarray:
    """The array made read-only (in place) and returned: a value kept in a Cycle's memo is shared between calls."""
    array.setflags(write=False)
    return array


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

    @cached_property
    def memo(self) -> dict:
        """Results that depend only on this cycle and a few objects given with it (its clip's rig and body
        measures, an input cycle), kept per Cycle object so that Analyses re-timed again (a preview slider)
        read them instead of computing them: key -> (owners, value), see `memoised`. Not a dataclass field:
        `dataclasses.replace` makes a Cycle with another motion and an empty memo."""
        return {}

    def memoised(self, key: Hashable, compute: Callable[[], Any], *owners: object) -> Any:
        """compute() once per key for this cycle, reused while `owners` are the same objects as when it was
        computed (compared by identity: a rig or body measures of another clip computes it again). The value
        is shared between calls: callers must not modify it (arrays in it are best made read-only)."""
        hit = self.memo.get(key)
        if hit is not None and len(hit[0]) == len(owners) and all(a is b for a, b in zip(hit[0], owners)):
            return hit[1]
        value = compute()
        self.memo[key] = (owners, value)
        return value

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
