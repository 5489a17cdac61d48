"""Skeleton and Motion: the plain data every other module works on."""
from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from scipy.spatial.transform import Rotation

POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")
ROTATION_CHANNELS = ("Xrotation", "Yrotation", "Zrotation")
ALL_CHANNELS = POSITION_CHANNELS + ROTATION_CHANNELS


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
        for j in range(sk.joint_count):
            for axis, channel in enumerate(POSITION_CHANNELS):
                column = self._joint_columns(j).get(channel)
                if column is not None:
                    out[:, j, axis] = self.channels[:, column]
        out.setflags(write=False)
        return out

    @cached_property
    def rotations(self) -> np.ndarray:
        """Local rotations as unit quaternions (x, y, z, w), (F, J, 4)."""
        sk = self.skeleton
        out = np.zeros((self.frame_count, sk.joint_count, 4))
        out[..., 3] = 1.0
        for j in range(sk.joint_count):
            order = sk.rotation_order(j)
            if not order:
                continue
            columns = self._joint_columns(j)
            angles = self.channels[:, [columns[axis + "rotation"] for axis in order]]
            out[:, j] = Rotation.from_euler(order, angles, degrees=True).as_quat()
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
        values = np.zeros((frames, skeleton.channel_count))
        for j in range(skeleton.joint_count):
            start = int(skeleton.channel_starts[j])
            names = skeleton.channels[j]
            order = skeleton.rotation_order(j)
            if order:
                full = order + "".join(a for a in "XYZ" if a not in order)
                angles = Rotation.from_quat(rotations[:, j]).as_euler(full, degrees=True)[:, :len(order)]
                angles = np.rad2deg(np.unwrap(np.deg2rad(angles), axis=0))
                for k, axis in enumerate(order):
                    values[:, start + names.index(axis + "rotation")] = angles[:, k]
            for axis, channel in enumerate(POSITION_CHANNELS):
                if channel in names:
                    values[:, start + names.index(channel)] = translations[:, j, axis]
        return cls(skeleton, frame_time, values, name=name, meta=dict(meta or {}))

    def with_channels(self, channels: np.ndarray, frame_time: float | None = None) -> "Motion":
        return Motion(self.skeleton, self.frame_time if frame_time is None else frame_time,
                      channels, name=self.name, meta=dict(self.meta))
