"""How results are judged: foot skate, seam jumps, pose-track distance."""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from locomotion.core.kinematics import Pose
from locomotion.core.skeleton import Motion
from locomotion.gait.contact import KeyTimeParams, planted_speeds
from locomotion.gait.rig import BodyMeasures, Rig
from locomotion.quality.measures import frame_moves


def seam_ratio(pose: Pose, pelvis: int, seams: list[int], reference_median: float) -> float:
    """Largest jump across the given seams (frame s-1 -> s) over a reference median frame change."""
    jumps = frame_moves(pose, pelvis)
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
    distance, _ = cKDTree(dense).query(points)
    return distance
