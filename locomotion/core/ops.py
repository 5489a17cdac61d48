"""Operations on whole motions, vectorised over frames: slice, concatenate, sample, resample.

Times given to `sample` and `sample_pose` are fractional frame indices (0 is the first
frame, F - 1 the last). Translations are interpolated linearly and rotations by spherical
linear interpolation between the two neighbouring frames, per joint.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from locomotion.core.quat import slerp
from locomotion.core.skeleton import Motion, Skeleton, quat_to_euler

__all__ = ["concatenate", "resample", "sample", "sample_pose", "slerp", "slice_motion"]

# Times this close outside [0, F - 1] are rounding noise and get clamped.
_TIME_TOLERANCE = 1e-6


def slice_motion(motion: Motion, start: int | None = None, stop: int | None = None) -> Motion:
    """Frames start..stop-1 (Python slice rules, negative indices count from the end)."""
    for label, value in (("start", start), ("stop", stop)):
        if value is not None and not isinstance(value, (int, np.integer)):
            raise TypeError(f"slice {label} must be a whole frame index, got {value!r}")
    return motion.with_channels(motion.channels[start:stop].copy())


def _layout_difference(first: Skeleton, other: Skeleton) -> str | None:
    """What differs between two skeleton layouts (None when they match)."""
    if first.joint_count != other.joint_count:
        return f"{other.joint_count} joints instead of {first.joint_count}"
    for j in range(first.joint_count):
        if first.names[j] != other.names[j]:
            return f"joint {j} is {other.names[j]!r} instead of {first.names[j]!r}"
        if first.parents[j] != other.parents[j]:
            return f"joint {first.names[j]!r} has a different parent"
        if first.channels[j] != other.channels[j]:
            return (f"joint {first.names[j]!r} has channels {' '.join(other.channels[j]) or 'none'} "
                    f"instead of {' '.join(first.channels[j]) or 'none'}")
    return None


def concatenate(motions: list[Motion] | tuple[Motion, ...]) -> Motion:
    """Frames of every motion one after the other; all need the same skeleton layout and frame time.

    The result keeps the first motion's skeleton (offsets), name and meta.
    """
    motions = list(motions)
    if not motions:
        raise ValueError("concatenate needs at least one motion")
    first = motions[0]
    for index, other in enumerate(motions[1:], start=1):
        label = f"motion {index}" + (f" ({other.name})" if other.name else "")
        difference = _layout_difference(first.skeleton, other.skeleton)
        if difference is not None:
            raise ValueError(f"cannot concatenate: {label} has a different skeleton layout: {difference}")
        if not np.isclose(other.frame_time, first.frame_time, rtol=1e-6, atol=0.0):
            raise ValueError(f"cannot concatenate: {label} has frame time {other.frame_time:g} s, "
                             f"motion 0 has {first.frame_time:g} s (resample it first)")
    return first.with_channels(np.concatenate([m.channels for m in motions], axis=0))


def _frame_pairs(motion: Motion, times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For fractional frame indices: the frame before, the frame after and the fraction between."""
    times = np.asarray(times, dtype=np.float64)
    if times.ndim != 1:
        raise ValueError(f"times must be a 1-D array of frame indices, got shape {times.shape}")
    frames = motion.frame_count
    if frames == 0:
        raise ValueError("cannot sample a motion with no frames")
    if times.size:
        if not np.isfinite(times).all():
            raise ValueError(f"times must be finite; entry {int(np.argmin(np.isfinite(times)))} is not")
        low, high = float(times.min()), float(times.max())
        if low < -_TIME_TOLERANCE or high > frames - 1 + _TIME_TOLERANCE:
            raise ValueError(f"times run from {low:g} to {high:g} but the motion has frames 0 to {frames - 1}")
    times = np.clip(times, 0.0, frames - 1)
    before = np.minimum(np.floor(times).astype(np.int64), max(frames - 2, 0))
    after = np.minimum(before + 1, frames - 1)
    return before, after, times - before


def smoothstep(x: np.ndarray) -> np.ndarray:
    """The cubic ease 3x^2 - 2x^3 of x clipped to [0, 1]: blend weights with zero slope at both ends."""
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def sample_track(rotations: np.ndarray, translations: np.ndarray, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Local pose at fractional frames (T,) of an (M, J, 4) / (M, J, 3) track: translations lerped,
    rotations slerped; times are clipped to the track."""
    last = rotations.shape[0] - 1
    times = np.clip(np.asarray(times, dtype=np.float64), 0.0, last)
    low = np.minimum(np.floor(times).astype(np.int64), max(last - 1, 0))
    high = np.minimum(low + 1, last)
    weight = times - low
    rot = slerp(rotations[low], rotations[high], np.broadcast_to(weight[:, None], rotations[low].shape[:2]))
    trans = translations[low] + (translations[high] - translations[low]) * weight[:, None, None]
    return rot, trans


def sample_pose(motion: Motion, times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Local rotations (N, J, 4) and translations (N, J, 3) at fractional frame indices (N,)."""
    _frame_pairs(motion, times)  # checks the times
    return sample_track(motion.rotations, motion.translations, times)


def sample(motion: Motion, times: np.ndarray) -> Motion:
    """A motion whose frame k is `motion` at fractional frame index times[k] (same frame time)."""
    rotations, translations = sample_pose(motion, times)
    return Motion.from_pose(motion.skeleton, motion.frame_time, rotations, translations,
                            name=motion.name, meta=motion.meta)


def resample(motion: Motion, fps: float) -> Motion:
    """The same motion at another frame rate, keeping the time from the first to the last frame.

    The new frame count is round((F - 1) * fps / old_fps) + 1; poses between the old
    frames are interpolated (translations linearly, rotations by slerp).
    """
    if not np.isfinite(fps) or fps <= 0:
        raise ValueError(f"fps must be a positive number, got {fps}")
    if motion.frame_count == 0:
        return motion.with_channels(motion.channels, frame_time=1.0 / fps)
    span = (motion.frame_count - 1) * motion.frame_time
    count = int(round(span * fps)) + 1
    times = np.arange(count) * (motion.fps / fps)
    resampled = sample(motion, np.minimum(times, motion.frame_count - 1))
    return resampled.with_channels(resampled.channels, frame_time=1.0 / fps)


def with_translations(motion: Motion, joints: Sequence[int], translations: np.ndarray) -> Motion:
    """The motion with the position channels of `joints` taken from (F, J, 3) local translations; every other
    channel keeps its exact bits."""
    return _with_channels(motion, joints, lambda joint: ("XYZ", translations[:, joint]), "position")


def with_rotations(motion: Motion, joints: Sequence[int], rotations: np.ndarray) -> Motion:
    """The motion with the rotation channels of `joints` taken from (F, J, 4) quaternions; every other
    channel keeps its exact bits."""
    def angles(joint: int) -> tuple[str, np.ndarray]:
        order = motion.skeleton.rotation_order(joint)
        return order, (quat_to_euler(order, rotations[:, joint]) if order else np.zeros((motion.frame_count, 0)))
    return _with_channels(motion, joints, angles, "rotation")


def _with_channels(motion: Motion, joints: Sequence[int], values, kind: str) -> Motion:
    """The motion with the `kind` ("position" or "rotation") channels of `joints` set: values(joint) gives the
    axes ("XYZ", an Euler order) and their (F, len(axes)) values; a joint without such a channel is left alone."""
    skeleton = motion.skeleton
    channels = motion.channels.copy()
    starts = skeleton.channel_starts
    for joint in joints:
        axes, columns = values(joint)
        names = skeleton.channels[joint]
        for k, axis in enumerate(axes):
            if f"{axis}{kind}" in names:
                channels[:, starts[joint] + names.index(f"{axis}{kind}")] = columns[:, k]
    return Motion(skeleton, motion.frame_time, channels, name=motion.name, meta=dict(motion.meta))
