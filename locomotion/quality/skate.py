"""How results are judged: foot skate, seam jumps, pose-track distance."""
from __future__ import annotations

import numpy as np

from locomotion.core.kinematics import Pose
from locomotion.core.skeleton import Motion
from locomotion.gait.contact import KeyTimeParams, planted_speeds
from locomotion.gait.rig import BodyMeasures, Rig


def root_relative(pose: Pose, pelvis: int) -> np.ndarray:
    """(F, J, 3) joint positions relative to the pelvis."""
    return pose.positions - pose.positions[:, pelvis:pelvis + 1]


def frame_jumps(pose: Pose, pelvis: int) -> np.ndarray:
    """(F - 1,) largest root-relative joint displacement between consecutive frames."""
    relative = root_relative(pose, pelvis)
    return np.linalg.norm(np.diff(relative, axis=0), axis=-1).max(axis=1)


def seam_ratio(pose: Pose, pelvis: int, seams: list[int], reference_median: float) -> float:
    """Largest jump across the given seams (frame s-1 -> s) over a reference median frame change."""
    jumps = frame_jumps(pose, pelvis)
    worst = max(float(jumps[s - 1]) for s in seams) if seams else 0.0
    return worst / max(reference_median, 1e-12)


def foot_skate(motion: Motion, rig: Rig, body: BodyMeasures, pose: Pose | None = None,
               params: KeyTimeParams = KeyTimeParams()) -> float:
    """Mean horizontal speed of planted foot joints (ankle and toe of both feet), leg lengths per second."""
    speeds, planted = planted_speeds(motion, rig, body, pose, params)
    return float(speeds[planted].mean()) if planted.any() else 0.0


def distance_to_track(points: np.ndarray, track: np.ndarray, samples_per_frame: int = 8) -> np.ndarray:
    """For (N, D) points, the distance to the polyline through (M, D) track samples (densified)."""
    steps = np.linspace(0.0, 1.0, samples_per_frame, endpoint=False)
    dense = (track[:-1, None, :] + (track[1:] - track[:-1])[:, None, :] * steps[None, :, None]).reshape(-1, track.shape[1])
    dense = np.vstack([dense, track[-1:]])
    from scipy.spatial import cKDTree
    distance, _ = cKDTree(dense).query(points)
    return distance
