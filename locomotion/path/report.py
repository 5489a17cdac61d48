"""The synthesis report: what a walk along a path came out as, in figures a caller can check.

Lengths are in leg lengths, skate in leg lengths per second, frame jumps over their median; the
report also carries the path drawn (for the plots) and, for re-timed cycles, the merged quality
block of their transfers.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np
from scipy.ndimage import uniform_filter1d

from locomotion.core.kinematics import global_pose
from locomotion.core.skeleton import Motion
from locomotion.gait.cycle import Cycle
from locomotion.gait.rig import BodyMeasures, Rig, find_rig, measure_body
from locomotion.path.geometry import GroundPath
from locomotion.path.schedule import Segment
from locomotion.quality.report import merge_quality
from locomotion.quality.measures import frame_moves
from locomotion.quality.skate import distance_to_track, foot_skate


def synthesis_report(input_motion: Motion, motion: Motion, unlocked: Motion, foot_lock: bool, rig: Rig,
                     body: BodyMeasures, path: GroundPath, segments: Sequence[Segment], t_bounds: np.ndarray,
                     timing_clips: dict[str, Motion], frames_per_cycle: np.ndarray, half: float, fps: float,
                     u_end: float, s: np.ndarray, cycles: list[Cycle], qualities: Sequence[dict] = ()) -> dict:
    """The synthesis report of `motion` (and `unlocked`, the same before the foot lock): its length, each
    segment's frames, how closely the root follows the path (over a moving average of one cycle) and where it
    ends, foot skate before and after the lock beside the input's and the sources', frame jumps at the
    hand-overs, the path drawn, and (`qualities`, one block per distinct re-timed cycle) the merged quality.

    t_bounds: the segments' bounds in output frames; half: the hand-over half-width in cycles; u_end: the
    cycles walked; s (F,): the arc length walked at each frame."""
    leg = body.leg_length
    pose = global_pose(motion)
    root = pose.positions[:, cycles[0].root_joint]
    track = body.horizontal(root)
    window = int(round(float(np.median(frames_per_cycle))))
    error = _path_error(track, path, window, leg)
    stride = float(np.median([c.displacement @ c.displacement for c in cycles]) ** 0.5)
    end_distance = float(np.linalg.norm(track[-1] - path.samples[-1]))
    jumps = frame_moves(pose, rig["pelvis"])
    median = max(float(np.median(jumps)), 1e-12)
    handover_jumps = []
    for b in t_bounds[1:-1]:
        lo, hi = int(max(b - half * window - 1, 0)), int(min(b + half * window + 2, jumps.size))
        if hi > lo:
            handover_jumps.append(round(float(jumps[lo:hi].max()) / median, 4))
    skate_before = foot_skate(unlocked, rig, body)
    skate_after = foot_skate(motion, rig, body, pose) if foot_lock else skate_before
    input_skate = foot_skate(input_motion, rig, body)
    source_skate = _source_skate(timing_clips, segments)
    rows = _segment_rows(segments, t_bounds, fps)
    report = {"frames": motion.frame_count, "seconds": round(motion.frame_count / fps, 4), "cycles": u_end,
              "path_length_legs": round(path.length / leg, 4), "walked_legs": round(float(s[-1]) / leg, 4),
              "segments": rows,
              "path_error": {"mean_legs": round(float(error.mean()), 5), "max_legs": round(float(error.max()), 5),
                             "averaged_over_frames": window},
              "end_distance_legs": round(end_distance / leg, 5),
              "end_distance_strides": round(end_distance / max(stride, 1e-12), 5),
              "foot_skate": {"before_lock": round(skate_before, 5), "after_lock": round(skate_after, 5),
                             "input": round(input_skate, 5),
                             "sources": source_skate, "units": "leg lengths per second"},
              "seam_jumps": {"max_over_median": round(float(jumps.max()) / median, 4),
                             "handovers_over_median": handover_jumps},
              "foot_lock": foot_lock,
              # For plots: the path asked for, in clip units (every few samples).
              "ground_path": {"points": [[round(float(v), 5) for v in path.samples[k]]
                                         for k in np.unique(np.linspace(0, len(path.samples) - 1, 201).astype(int))]}}
    if qualities:
        report["quality"] = merge_quality(list(qualities))
    return report


def _path_error(track: np.ndarray, path: GroundPath, window: int, leg: float) -> np.ndarray:
    """Leg lengths from the root's ground track (F, 3), averaged over `window` frames (a cycle, so the sway
    cancels; the ends, where the average is one-sided, left out), to the path continued 2 legs past its ends."""
    averaged = uniform_filter1d(track, window, axis=0, mode="nearest")
    edge = window // 2 + 1
    inner = averaged[edge:len(averaged) - edge] if len(averaged) > 2 * edge + 2 else averaged
    tangent = path.tangent(np.array([0.0, path.length]))
    margin = 2.0 * leg
    extended = np.vstack([path.samples[0] - tangent[0] * margin, path.samples, path.samples[-1] + tangent[1] * margin])
    return distance_to_track(inner, extended) / leg


def _source_skate(timing_clips: dict[str, Motion], segments: Sequence[Segment]) -> dict[str, float]:
    """The foot skate of each timing clip the schedule uses."""
    used = {c for seg in segments for c, _ in seg.timing}
    source_skate = {}
    for name, clip in timing_clips.items():
        if name in used:  # each source in its own rig and leg lengths (it may be another skeleton)
            clip_rig = find_rig(clip.skeleton)
            source_skate[name] = round(foot_skate(clip, clip_rig, measure_body(clip, clip_rig)), 5)
    return source_skate


def _segment_rows(segments: Sequence[Segment], t_bounds: np.ndarray, fps: float) -> list[dict]:
    """Each segment's timing, sources and output frames (a segment the walk never reaches is not `used`)."""
    rows = []
    for k, seg in enumerate(segments):
        start, stop = int(round(t_bounds[k])), int(round(t_bounds[k + 1]))
        rows.append({"index": k, "timing": seg.label(), "sources": [{"clip": c, "weight": round(w, 4)}
                                                                     for c, w in seg.timing],
                     "frames": [start, stop], "seconds": round((stop - start) / fps, 4),
                     "used": stop > start})
    return rows
