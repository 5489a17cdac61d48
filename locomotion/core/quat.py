"""Vectorised quaternion helpers (x, y, z, w order, as scipy)."""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def align_hemisphere(q: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Flip each quaternion of `q` to the hemisphere of `reference` (same shapes (..., 4))."""
    sign = np.where(np.sum(q * reference, axis=-1, keepdims=True) < 0, -1.0, 1.0)
    return q * sign


def continuous(q: np.ndarray, axis: int = 0) -> np.ndarray:
    """Flip signs along `axis` so consecutive quaternions stay in one hemisphere."""
    q = np.moveaxis(np.asarray(q, dtype=np.float64), axis, 0)
    later, earlier = q[1:], q[:-1]
    # The four products summed in np.sum's order, without a reduction over an axis of four.
    dots = (later[..., 0] * earlier[..., 0] + later[..., 1] * earlier[..., 1] + later[..., 2] * earlier[..., 2]
            + later[..., 3] * earlier[..., 3])
    sign = np.ones(q.shape[:-1])
    sign[1:][np.cumsum(dots < 0, axis=0) % 2 == 1] = -1.0
    return np.moveaxis(q * sign[..., None], 0, axis)


def slerp(q0: np.ndarray, q1: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Spherical interpolation from q0 to q1 (..., 4) by weights t broadcast against (...,).

    Takes the shorter arc: q1 is flipped into q0's hemisphere first, since q and -q are the
    same rotation and interpolating towards the far one would spin the long way round.
    """
    q0 = np.asarray(q0, dtype=np.float64)
    q1 = align_hemisphere(np.asarray(q1, dtype=np.float64), q0)
    t = np.asarray(t, dtype=np.float64)[..., None]
    dot = np.clip(np.sum(q0 * q1, axis=-1, keepdims=True), -1.0, 1.0)
    theta = np.arccos(dot)
    sin_theta = np.sin(theta)
    small = sin_theta < 1e-6
    safe = np.where(small, 1.0, sin_theta)
    w0 = np.where(small, 1.0 - t, np.sin((1.0 - t) * theta) / safe)
    w1 = np.where(small, t, np.sin(t * theta) / safe)
    out = w0 * q0 + w1 * q1
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def about_axis(angles: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Quaternions (..., 4) rotating by `angles` (radians) about the unit 3-vector `axis`."""
    return Rotation.from_rotvec(np.asarray(angles)[..., None] * np.asarray(axis)).as_quat()


def multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton product a * b of (..., 4) quaternions (x, y, z, w)."""
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz], axis=-1)


def mean_rotation(quaternions: np.ndarray) -> np.ndarray:
    """Chordal L2 mean (4,) of (N, 4) unit quaternions: the top eigenvector of sum q q^T (as scipy's mean)."""
    _, vectors = np.linalg.eigh(quaternions.T @ quaternions)
    mean = vectors[:, -1]
    return mean if mean[3] >= 0 else -mean


def wrapped(values, period: float = 1.0):
    """Values (scalars or arrays) on a circle of `period`, wrapped into [-period/2, period/2)."""
    return (values + 0.5 * period) % period - 0.5 * period


def wrap_fraction(value: float) -> float:
    """A cycle fraction wrapped into [-0.5, 0.5)."""
    return float(wrapped(value))


def circular_mean(values, weights=None, period: float = 1.0, *, near_first: bool = False,
                  centred: bool = False) -> float:
    """The weighted mean of values on a circle of `period` (weights as given, not normalised; None: equal).

    The direction of the weighted sum of their unit vectors, in [0, period) (`centred`: in [-period/2,
    period/2), as `wrapped`). `near_first`: instead the values unwrapped to within half a period of the
    first and averaged there, an arithmetic mean for values known to lie close together (the first's own
    lap is kept: not reduced into [0, period)).
    """
    values = np.asarray(values, dtype=float)
    if near_first:
        offsets = wrapped(values - values[0], period)
        return float(values[0] + (np.mean(offsets) if weights is None else np.dot(weights, offsets)))
    turn = 2 * np.pi / period
    angles = turn * values
    w = np.ones(values.size) if weights is None else np.asarray(weights, dtype=float)
    mean = float(np.arctan2(w @ np.sin(angles), w @ np.cos(angles)) / turn)
    return float(wrapped(mean, period)) if centred else mean % period


def relative_rotvec(quaternions: np.ndarray, mean: np.ndarray) -> np.ndarray:
    """(N, ..., 3) rotation vectors of (N, ..., 4) rotations relative to the rotation(s) `mean` ((4,), or (..., 4)
    one per column: several joints at once). About their own `mean_rotation`: a joint's deviation from its
    mean rotation (the one definition; succession's `deviation` folded in)."""
    conjugate = np.asarray(mean) * np.array([-1.0, -1.0, -1.0, 1.0])
    relative = multiply(np.broadcast_to(conjugate, quaternions.shape), quaternions)
    relative = relative * np.where(relative[..., 3:] < 0, -1.0, 1.0)
    sine = np.linalg.norm(relative[..., :3], axis=-1)
    angle = 2.0 * np.arctan2(sine, relative[..., 3])
    # angle / sin(angle / 2) -> 2 as the rotation vanishes
    factor = np.where(sine > 1e-12, angle / np.maximum(sine, 1e-12), 2.0)
    return relative[..., :3] * factor[..., None]
