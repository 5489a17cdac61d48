from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from locomotion.core.quat import mean_rotation, relative_rotvec

FLAT_AMPLITUDE = np.radians(0.5)   # a joint swinging less than this has no meaningful peak or amplitude


@dataclass(frozen=True)
class JointCurve:
    """Scalar motion of one joint over a cycle: curve (N,), principal axis (3,), mean rotation, peak, amplitude."""

    curve: np.ndarray
    axis: np.ndarray
    mean: Rotation
    peak: float
    amplitude: float


def cyclic_peak(curve: np.ndarray) -> float:
    """Frame of the curve's maximum, refined to a sub-frame by a parabola through its cyclic neighbours."""
    n = curve.size
    k = int(np.argmax(curve))
    before, here, after = curve[(k - 1) % n], curve[k], curve[(k + 1) % n]
    bend = before - 2 * here + after
    offset = 0.5 * (before - after) / bend if bend < 0 else 0.0
    return float(k + np.clip(offset, -0.5, 0.5))


def joint_curve(quaternions: np.ndarray, axis: np.ndarray | None = None) -> JointCurve:
    """Scalar curve of one joint's (N, 4) local rotations; `axis` fixes the projection (else PCA, sign fixed)."""
    mean = mean_rotation(quaternions)
    vectors = relative_rotvec(quaternions, mean)
    if axis is None:
        centred = vectors - vectors.mean(axis=0)
        _, _, vt = np.linalg.svd(centred, full_matrices=False)
        axis = vt[0]
        # PCA leaves the sign free; fix it so the same joint gets the same curve in every clip.
        axis = axis if axis[np.argmax(np.abs(axis))] > 0 else -axis
    curve = vectors @ axis
    return JointCurve(curve, axis, Rotation.from_quat(mean), cyclic_peak(curve), float(np.ptp(curve)))
