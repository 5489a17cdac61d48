from __future__ import annotations

from typing import Sequence

import numpy as np

from locomotion.core.kinematics import Pose
from locomotion.errors import TransferError
from locomotion.gait.cycle import Cycle, looped_track
from locomotion.gait.rig import BodyMeasures, Rig

IN_PLACE_SPEED = 0.15   # leg lengths per second: below this a phase counts as walking on the spot


def phase_lengths(key_frames: np.ndarray, cycle_frames: int) -> np.ndarray:
    """(K,) frames between consecutive key times, the last wrapping to the cycle end."""
    return np.diff(np.append(np.asarray(key_frames, dtype=float), float(cycle_frames)))


def cumulative_arc(cycle: Cycle, rig: Rig, body: BodyMeasures, pose: Pose | None = None) -> np.ndarray:
    """(N + 1,) pelvis ground-plane arc length from the cycle start, in leg lengths (last entry: the wrap)."""
    pose = cycle.pose if pose is None else pose
    pelvis = pose.positions[:, rig["pelvis"]]
    pelvis = looped_track(pelvis, cycle.transform, wrap=True)
    steps = np.linalg.norm(np.diff(body.horizontal(pelvis), axis=0), axis=1) / body.leg_length
    return np.concatenate([[0.0], np.cumsum(steps)])


def arc_between(arc: np.ndarray, key_frames: np.ndarray) -> np.ndarray:
    """(K,) arc length of each phase from a cumulative arc (N + 1,) and key frames (K,)."""
    knots = np.append(np.asarray(key_frames, dtype=float), arc.size - 1.0)
    return np.diff(np.interp(knots, np.arange(arc.size), arc))


def ratio_phases(input_frames: np.ndarray, input_arc: np.ndarray, input_fps: float,
                 source_frames: np.ndarray, source_arc: np.ndarray, source_fps: float,
                 source_cycle_frames: int, output_fps: float) -> np.ndarray:
    """Eq. (1): target phase lengths ê (K,) in output frames.

    input_frames/source_frames: matched key frames (K,); *_arc: cumulative pelvis arc
    (N + 1,) in leg lengths; the output lasts the source cycle's duration.
    """
    e = phase_lengths(input_frames, input_arc.size - 1)
    o = arc_between(input_arc, input_frames)
    e_src = phase_lengths(source_frames, source_cycle_frames) / source_fps * output_fps
    o_src = arc_between(source_arc, source_frames)
    seconds_src = np.maximum(e_src / output_fps, 1e-9)
    seconds_in = np.maximum(e / input_fps, 1e-9)
    in_place = (o_src / seconds_src < IN_PLACE_SPEED) | (o / seconds_in < IN_PLACE_SPEED)
    e_hat = np.where(in_place, e_src, o * e_src / np.where(in_place, 1.0, o_src))
    total_frames = source_cycle_frames / source_fps * output_fps
    return total_frames * e_hat / max(float(e_hat.sum()), 1e-12)


def parse_stretch(stretch: dict[str, float] | None, labels: Sequence[str]) -> np.ndarray:
    """(K,) factors for the phases between consecutive labels from {"MS-ES": 1.5, "MS_L-ES_R": 2, ...}.

    "A-B" spans from key time A to the next key time B (cyclically), over as many phases as lie
    between; a kind without a foot ("MS-ES") means the same foot at both ends, for each foot.
    """
    factors = np.ones(len(labels))
    if not stretch:
        return factors
    count = len(labels)
    for spec, factor in stretch.items():
        parts = [part.strip().upper() for part in str(spec).split("-")]
        if len(parts) != 2 or not all(parts):
            raise TransferError(f"phase edit {spec!r}: expected START-END such as 'MS-ES' or 'MS_L-ES_R'")
        try:
            factor = float(factor)
        except (TypeError, ValueError):
            factor = float("nan")
        if not (np.isfinite(factor) and factor > 0):
            raise TransferError(f"phase edit {spec!r}: factor must be a positive number, got {factor!r}")
        start, end = parts
        if "_" in start and "_" in end:
            ends = [(start, end)]
        elif "_" not in start and "_" not in end:
            ends = [(f"{start}_{f}", f"{end}_{f}") for f in ("L", "R")]
        else:
            raise TransferError(f"phase edit {spec!r}: give a foot at both ends ('MS_L-ES_R') or at neither ('MS-ES')")
        mask = np.zeros(count, dtype=bool)
        for a, b in ends:
            if a not in labels or b not in labels:
                continue
            i = labels.index(a)
            for step in range(count):
                mask[(i + step) % count] = True
                if labels[(i + step + 1) % count] == b:
                    break
        if not mask.any():
            raise TransferError(f"phase edit {spec!r}: no such span in this cycle; its key times are "
                                f"{' '.join(labels)}")
        factors[mask] *= factor
    return factors


def arclength_warp(input_arc: np.ndarray, sources, weights: np.ndarray, n_out: int) -> np.ndarray:
    """Fig. 3/7 baseline: output frame with normalised source arc s samples the input where its arc is s."""
    out = np.arange(n_out + 1, dtype=float) / n_out
    s = np.zeros(n_out + 1)
    for (cycle, rig, body, _), wk in zip(sources, weights):
        arc = cumulative_arc(cycle, rig, body)
        s += wk * np.interp(out * (arc.size - 1), np.arange(arc.size), _normalised(arc))
    frames = np.arange(input_arc.size, dtype=float)
    return np.interp(s, _normalised(input_arc), frames)


def _normalised(arc: np.ndarray) -> np.ndarray:
    """Arc length scaled to [0, 1], strictly increasing (uniform time where the root stands still)."""
    uniform = np.linspace(0.0, 1.0, arc.size)
    if arc[-1] < 1e-6:
        return uniform
    return 0.99 * arc / arc[-1] + 0.01 * uniform
