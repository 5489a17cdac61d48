from __future__ import annotations

from typing import Sequence

import numpy as np

from locomotion.gait.cycle import Cycle, repeated_pose, side_of
from locomotion.gait.keytimes import detect_keytimes
from locomotion.gait.rig import BodyMeasures, Rig
from locomotion.timing.match import phases_in_order
from locomotion.timing.types import TimingResult
from locomotion.timing.warp import output_time


def detected_events(cycle: Cycle, rig: Rig, body: BodyMeasures) -> dict[str, np.ndarray]:
    """Key times detected on three copies of a loop cycle, label -> frames relative to the middle copy."""
    # The copies' pose follows from the cycle's own by the ground transform: one cycle of kinematics, not three
    # (and the cycle's own, which the foot lock or the arc lengths have computed already).
    pose = repeated_pose(cycle, cycle.pose, 3)
    # Detection reads that pose; of the motion it needs only the skeleton, frame rate, length and the toes'
    # local offsets, which all copies share: tiled channels stand in for repeat(cycle, 3), whose Euler
    # round trip of the root-motion joint cost a third of the detection.
    tripled = cycle.motion.with_channels(np.tile(cycle.motion.channels, (3, 1)))
    keytimes = detect_keytimes(tripled, rig, body, pose=pose)
    events: dict[str, list[int]] = {}
    for s in keytimes.stances:
        for kind, frame in (("SS", s.ss), ("MS", s.ms), ("ES", s.es)):
            events.setdefault(f"{kind}_{s.foot[0].upper()}", []).append(frame - cycle.frames)
    return {label: np.array(frames, dtype=float) for label, frames in events.items()}


def _nearest(events: dict[str, np.ndarray], labels: Sequence[str], targets: Sequence[float],
             frames: int) -> list[float | None]:
    found = []
    for label, target in zip(labels, targets):
        candidates = events.get(label, np.zeros(0))
        if candidates.size == 0:
            found.append(None)
            continue
        # Cyclic distance: a key time on the seam may be detected a frame before the cycle's end.
        offsets = (candidates - target + 0.5 * frames) % frames - 0.5 * frames
        best = float(offsets[np.argmin(np.abs(offsets))])
        found.append(round(target + best, 6) if abs(best) <= 0.25 * frames else None)
    return found


def measure_output(result: TimingResult, input_cycle: Cycle, rig: Rig, body: BodyMeasures,
                   input_events: dict[str, np.ndarray] | None = None) -> dict:
    """Key times detected on the looped output, against Eq. (1)'s targets and against the key times
    detected the same way on the looped input cycle carried through the time warp (`expected`):
    the latter cancels what the detector itself moves when a cycle is looped. `input_events`
    (`detected_events` of the input cycle) saves detecting them again."""
    n = result.motion.frame_count
    found = _nearest(detected_events(result.cycle, rig, body), result.labels, result.target_times, n)
    input_keys = {k.label: k.frame for k in input_cycle.keytimes}
    if input_events is None:
        input_events = detected_events(input_cycle, rig, body)
    input_found = _nearest(input_events, result.labels, [input_keys[x] for x in result.labels], input_cycle.frames)
    out_frames = np.arange(result.warp.size, dtype=float)
    expected = [None if f is None else
                (output_time(result.leg_warps[side_of(x)], input_cycle.frames, f) if result.leg_warps else
                 float(np.interp(f % input_cycle.frames, result.warp, out_frames)))
                for x, f in zip(result.labels, input_found)]
    phases, reordered = None, []
    if all(f is not None for f in found):
        lengths, moved = phases_in_order(np.array([input_keys[x] for x in result.labels], dtype=float),
                                         input_cycle.frames, np.array(found), n)
        phases = [round(float(v), 4) for v in lengths]
        reordered = [x for x, m in zip(result.labels, moved) if m]
    return {"keytimes": found, "phases": phases, "reordered": reordered,
            "expected_keytimes": [None if e is None else round(e, 4) for e in expected],
            "errors": [None if f is None else round(f - t, 4) for f, t in zip(found, result.target_times)],
            "errors_expected": [None if f is None or e is None else round(f - e, 4) for f, e in zip(found, expected)]}
