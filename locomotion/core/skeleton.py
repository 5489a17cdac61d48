"""Skeleton and Motion: the plain data every other module works on."""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from scipy.spatial.transform import Rotation

POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")
ROTATION_CHANNELS = ("Xrotation", "Yrotation", "Zrotation")
ALL_CHANNELS = POSITION_CHANNELS + ROTATION_CHANNELS


def euler_to_quat(order: str, degrees: np.ndarray) -> np.ndarray:
    """Intrinsic Euler angles (F, ..., len(order)) in degrees to quaternions (F, ..., 4) (x, y, z, w).

    Same result as scipy's Rotation.from_euler(order, degrees, degrees=True) (up to sign)
    but composes the elemental half-angle quaternions directly, many times faster.
    """
    half = np.deg2rad(np.asarray(degrees, dtype=np.float64)) * 0.5
    shape = half.shape[:-1]
    if not order:
        return np.broadcast_to(np.array([0.0, 0.0, 0.0, 1.0]), shape + (4,)).copy()
    # The first elemental rotation is the starting quaternion; the others multiply onto it.
    zero = np.zeros(shape)
    first = "XYZ".index(order[0].upper())
    x, y, z = (np.sin(half[..., 0]) if first == axis else zero for axis in range(3))
    w = np.cos(half[..., 0])
    for k, axis in enumerate(order.upper()[1:], start=1):
        s, c = np.sin(half[..., k]), np.cos(half[..., k])
        # q = q * (axis rotation): the Hamilton product with a quaternion that has one vector component.
        if axis == "X":
            x, y, z, w = w * s + x * c, y * c + z * s, z * c - y * s, w * c - x * s
        elif axis == "Y":
            x, y, z, w = x * c - z * s, w * s + y * c, z * c + x * s, w * c - y * s
        else:
            x, y, z, w = x * c + y * s, y * c - x * s, w * s + z * c, w * c - z * s
    return np.stack([x, y, z, w], axis=-1)


def _wrap(degrees: np.ndarray) -> np.ndarray:
    return (degrees + 180.0) % 360.0 - 180.0


def quat_to_euler(order: str, quaternions: np.ndarray) -> np.ndarray:
    """Quaternions (F, ..., 4) to intrinsic Euler angles (F, ..., len(order)) in degrees, continuous over frames.

    Every rotation has two Tait-Bryan solutions, (a, b, c) and (a + 180, 180 - b, c + 180);
    each frame takes the one nearer the previous frame's (a parity flip per frame, so it is
    a cumulative sum, no frame loop), then each curve is unwrapped: no 360-degree jumps.
    With fewer than three rotation channels the solution whose dropped angles are nearest
    zero is kept instead. Axes after the first are independent curves (say, joints).
    """
    order = order.upper()
    full = order + "".join(a for a in "XYZ" if a not in order)
    quaternions = np.asarray(quaternions, dtype=np.float64)
    shape = quaternions.shape[:-1] if quaternions.ndim > 1 else (1,)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # gimbal lock: scipy picks one of the equivalent solutions
        first = Rotation.from_quat(quaternions.reshape(-1, 4)).as_euler(full, degrees=True).reshape(shape + (3,))
    second = _wrap(first * np.array([1.0, -1.0, 1.0]) + np.array([180.0, 180.0, 180.0]))
    if len(order) == 3:
        step_same = np.abs(_wrap(np.diff(first, axis=0))).sum(axis=-1)
        step_cross = np.abs(_wrap(second[1:] - first[:-1])).sum(axis=-1)
        flips = np.cumsum(step_cross < step_same, axis=0)
        use_second = np.concatenate([np.zeros((1,) + flips.shape[1:], dtype=flips.dtype), flips]) % 2 == 1
    else:
        dropped = slice(len(order), 3)
        use_second = (np.abs(second[..., dropped]).sum(axis=-1)
                      < np.abs(_wrap(first[..., dropped])).sum(axis=-1))
    chosen = np.where(use_second[..., None], second, first)[..., :len(order)]
    return np.unwrap(chosen, period=360.0, axis=0)


@dataclass(frozen=True, eq=False)
class Skeleton:
    """Joint hierarchy in the file's depth-first order.

    names: joint names; parents: parent index per joint (-1 for a root);
    offsets: (J, 3) rest offsets from the parent; channels: per joint the channel
    names in file order; end_sites: (joint index, (3,) offset) for every End Site.
    """

    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    end_sites: tuple[tuple[int, np.ndarray], ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "parents", np.asarray(self.parents, dtype=np.int64))
        object.__setattr__(self, "offsets", np.asarray(self.offsets, dtype=np.float64).reshape(-1, 3))
        if any(p >= i for i, p in enumerate(self.parents)):
            raise ValueError("joints must be in depth-first order: every parent comes before its children")

    @property
    def joint_count(self) -> int:
        return len(self.names)

    @cached_property
    def channel_starts(self) -> np.ndarray:
        """Column of each joint's first channel in the channel matrix, shape (J + 1,)."""
        counts = [len(c) for c in self.channels]
        return np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)

    @property
    def channel_count(self) -> int:
        return int(self.channel_starts[-1])

    def index(self, name: str) -> int:
        """Index of the joint called `name` (KeyError naming the joint when absent)."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(f"no joint named {name!r} in the skeleton") from None

    def children(self, joint: int) -> list[int]:
        return [int(i) for i in np.flatnonzero(self.parents == joint)]

    def end_site_of(self, joint: int) -> np.ndarray | None:
        for owner, offset in self.end_sites:
            if owner == joint:
                return offset
        return None

    @cached_property
    def rotation_groups(self) -> tuple[tuple[str, np.ndarray, np.ndarray], ...]:
        """Joints grouped by Euler order: (order, joints (G,), channel columns (G, len(order))) per order."""
        groups: dict[str, tuple[list[int], list[list[int]]]] = {}
        for j in range(self.joint_count):
            order = self.rotation_order(j)
            if not order:
                continue
            start = int(self.channel_starts[j])
            columns = [start + self.channels[j].index(axis + "rotation") for axis in order]
            joints, rows = groups.setdefault(order, ([], []))
            joints.append(j)
            rows.append(columns)
        return tuple((order, np.array(joints, dtype=np.int64), np.array(rows, dtype=np.int64).reshape(len(joints), -1))
                     for order, (joints, rows) in groups.items())

    def rotation_order(self, joint: int) -> str:
        """Intrinsic Euler order of the joint's rotation channels, e.g. "ZXY" ('' if none)."""
        return "".join(c[0] for c in self.channels[joint] if c in ROTATION_CHANNELS)

    def same_layout(self, other: "Skeleton") -> bool:
        return self.names == other.names and self.channels == other.channels and np.array_equal(
            self.parents, other.parents)


@dataclass(frozen=True, eq=False)
class Motion:
    """A skeleton animated over frames.

    channels: (F, C) float64 raw channel values in file order (degrees, clip units),
    the single source of truth; rotations and translations are derived from it.
    """

    skeleton: Skeleton
    frame_time: float
    channels: np.ndarray
    name: str = ""
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        values = np.asarray(self.channels, dtype=np.float64)
        if values.ndim != 2 or values.shape[1] != self.skeleton.channel_count:
            raise ValueError(
                f"channel matrix has shape {values.shape}, expected (frames, {self.skeleton.channel_count})")
        object.__setattr__(self, "channels", values)
        if not self.frame_time > 0:
            raise ValueError(f"frame time must be positive, got {self.frame_time}")

    @property
    def frame_count(self) -> int:
        return int(self.channels.shape[0])

    @property
    def fps(self) -> float:
        return 1.0 / self.frame_time

    @property
    def duration(self) -> float:
        return self.frame_count * self.frame_time

    def _joint_columns(self, joint: int) -> dict[str, int]:
        start = int(self.skeleton.channel_starts[joint])
        return {name: start + k for k, name in enumerate(self.skeleton.channels[joint])}

    @cached_property
    def translations(self) -> np.ndarray:
        """Local translations, (F, J, 3): the OFFSET, with position channels replacing it."""
        sk = self.skeleton
        out = np.broadcast_to(sk.offsets, (self.frame_count, sk.joint_count, 3)).copy()
        joints, axes, columns = [], [], []
        for j in range(sk.joint_count):
            for channel, column in self._joint_columns(j).items():
                if channel in POSITION_CHANNELS:
                    joints.append(j)
                    axes.append(POSITION_CHANNELS.index(channel))
                    columns.append(column)
        if columns:
            out[:, joints, axes] = self.channels[:, columns]
        out.setflags(write=False)
        return out

    @cached_property
    def rotations(self) -> np.ndarray:
        """Local rotations as unit quaternions (x, y, z, w), (F, J, 4)."""
        sk = self.skeleton
        out = np.zeros((self.frame_count, sk.joint_count, 4))
        out[..., 3] = 1.0
        # Joints sharing an Euler order are converted together: one call per order, not per joint.
        for order, joints, columns in sk.rotation_groups:
            out[:, joints] = euler_to_quat(order, self.channels[:, columns])
        out.setflags(write=False)
        return out

    @classmethod
    def from_pose(cls, skeleton: Skeleton, frame_time: float, rotations: np.ndarray,
                  translations: np.ndarray, name: str = "", meta: dict | None = None) -> "Motion":
        """Build a motion from local quaternions (F, J, 4) and translations (F, J, 3).

        Rotations go back to each joint's own Euler order, unwrapped over frames so the
        curves have no 360-degree jumps; translations fill the position channels.
        """
        rotations = np.asarray(rotations, dtype=np.float64)
        translations = np.asarray(translations, dtype=np.float64)
        frames = rotations.shape[0]
        joints = skeleton.joint_count
        if rotations.shape != (frames, joints, 4) or translations.shape != (frames, joints, 3):
            raise ValueError(f"rotations {rotations.shape} and translations {translations.shape} must be "
                             f"(frames, {joints}, 4) and (frames, {joints}, 3)")
        values = np.zeros((frames, skeleton.channel_count))
        for order, group, columns in skeleton.rotation_groups:
            values[:, columns] = quat_to_euler(order, rotations[:, group])
        for j in range(skeleton.joint_count):
            start = int(skeleton.channel_starts[j])
            names = skeleton.channels[j]
            for axis, channel in enumerate(POSITION_CHANNELS):
                if channel in names:
                    values[:, start + names.index(channel)] = translations[:, j, axis]
        return cls(skeleton, frame_time, values, name=name, meta=dict(meta or {}))

    def with_channels(self, channels: np.ndarray, frame_time: float | None = None) -> "Motion":
        return Motion(self.skeleton, self.frame_time if frame_time is None else frame_time,
                      channels, name=self.name, meta=dict(self.meta))
