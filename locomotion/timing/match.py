from __future__ import annotations

import numpy as np
from scipy.optimize import isotonic_regression

from locomotion.errors import TransferError
from locomotion.gait.cycle import Cycle, mirrored_label
from locomotion.timing.types import Correspondence

TIE_SPREAD = 0.25   # frames between key times that fall on one frame, so the warp's knots stay apart


def _ties_ordered(keys: list, other_order: list[str], label_of) -> list:
    """`keys` (sorted by frame) with each run on one frame in the order its labels have in `other_order`."""
    rank = {label: k for k, label in enumerate(other_order)}
    return sorted(keys, key=lambda key: (key.frame, rank.get(label_of(key), len(rank))))


def untied(frames: np.ndarray, cycle_frames: float) -> np.ndarray:
    """Frames (K,) starting at 0 with equal neighbours spread TIE_SPREAD apart, all kept before the cycle end."""
    out = np.asarray(frames, dtype=float).copy()
    for k in range(1, out.size):
        out[k] = max(out[k], out[k - 1] + TIE_SPREAD)
    for k in range(out.size - 1, 0, -1):
        upper = (cycle_frames if k == out.size - 1 else out[k + 1]) - TIE_SPREAD
        out[k] = max(min(out[k], upper), 0.0)
    return out


def _in_input_order(input_frames: np.ndarray, n_in: int, source_frames: np.ndarray, n_src: int) -> np.ndarray:
    """The source's key frames (K,) as a non-decreasing sequence in the input's key-time order.

    Each source frame is taken one cycle earlier or later where that puts it nearer its input key
    time's place in the cycle, then projected onto the nearest non-decreasing sequence (isotonic
    regression): key times whose order differs between the cycles meet halfway instead of being dropped.
    """
    unwrapped = _unwrapped(input_frames, n_in, source_frames, n_src)
    return np.clip(isotonic_regression(unwrapped).x, 0.0, float(n_src))


def _unwrapped(input_frames: np.ndarray, n_in: int, source_frames: np.ndarray, n_src: int) -> np.ndarray:
    """Source frames (K,), each a cycle earlier or later where that is nearer its input key time's place."""
    unwrapped = unwrapped_like(input_frames, n_in, source_frames, n_src)
    unwrapped[0] = 0.0
    return unwrapped


def unwrapped_like(reference_frames: np.ndarray, n_reference: float, frames: np.ndarray, n: float) -> np.ndarray:
    """Frames (K,) of a cycle of `n`, each a cycle earlier or later where that puts it nearer the place its
    reference key time (K,) has in a cycle of `n_reference`."""
    expected = np.asarray(reference_frames, dtype=float) / max(n_reference, 1) * n
    candidates = np.asarray(frames, dtype=float)[:, None] + n * np.array([-1.0, 0.0, 1.0])
    return candidates[np.arange(candidates.shape[0]), np.argmin(np.abs(candidates - expected[:, None]), axis=1)]


def phases_in_order(reference_frames: np.ndarray, n_reference: float, frames: np.ndarray,
                    n: float) -> tuple[np.ndarray, np.ndarray]:
    """Phase lengths (K,) between key times `frames` (K,) of a cycle of `n`, in the order their labels have in
    the reference cycle: each >= 0, summing to `n`. Key times whose order differs from the reference's meet
    halfway (isotonic regression), as in the matching: returns the phases and a (K,) mask of those key times."""
    unwrapped = unwrapped_like(reference_frames, n_reference, frames, n)
    ordered = isotonic_regression(unwrapped).x
    ordered = np.minimum(ordered, ordered[0] + n)
    return np.diff(np.append(ordered, ordered[0] + n)), np.abs(ordered - unwrapped) > 1e-9


def match_keytimes(input_cycle: Cycle, source_cycle: Cycle) -> Correspondence:
    """Match the two cycles' key times by label; feet mirrored when the cycles start on different feet.

    Every key time both cycles have is kept. Where their orders differ (an ES of one foot before
    the other foot's SS in one cycle, after it in the other: double support in one, none in the
    other), a monotonic time warp cannot keep both orders: those key times take one output time,
    halfway between where the source puts them (see `_in_input_order`), and are listed as reordered.
    """
    mirrored = input_cycle.foot != source_cycle.foot
    input_keys, source_keys = list(input_cycle.keytimes), list(source_cycle.keytimes)
    if not input_keys or not source_keys:
        raise TransferError("a cycle has no key times")
    named = (lambda key: mirrored_label(key.label)) if mirrored else (lambda key: key.label)
    # Key times on one frame (an ES on the other foot's SS: no double support) have no order of their
    # own: take the other cycle's.
    input_keys = _ties_ordered(input_keys, [named(k) for k in source_keys], lambda key: key.label)
    source_keys = _ties_ordered(source_keys, [k.label for k in input_keys], named)
    a = [k.label for k in input_keys]
    b_raw = [k.label for k in source_keys]
    b = [mirrored_label(x) for x in b_raw] if mirrored else b_raw
    if a[0] != b[0]:
        raise TransferError(f"key times cannot be matched: the input cycle starts at {a[0]}, the source cycle at "
                            f"{b_raw[0]}{' (mirrored: ' + b[0] + ')' if mirrored else ''}; both must start at "
                            "the same key kind")
    source_frame = {label: key.frame for label, key in zip(b, source_keys)}
    kept = [k for k, label in enumerate(a) if label in source_frame]
    labels = [a[k] for k in kept]
    other_ss = f"SS_{'R' if a[0].endswith('L') else 'L'}"
    if other_ss in a and other_ss in b and other_ss not in labels or len(labels) < 2:
        raise TransferError(f"key times cannot be matched: input order {' '.join(a)} vs source order "
                            f"{' '.join(b)}{' (feet mirrored)' if mirrored else ''} share too few key times")
    input_frames = np.array([input_keys[k].frame for k in kept], dtype=float)
    raw = np.array([source_frame[label] for label in labels], dtype=float)
    ordered = _in_input_order(input_frames, input_cycle.frames, raw, source_cycle.frames)
    moved = np.abs(ordered - raw) % source_cycle.frames
    moved = np.minimum(moved, source_cycle.frames - moved) > 1e-6
    # A key time held at the cycle's end meets the next cycle's first one.
    moved[0] = bool(np.any(moved & (ordered >= source_cycle.frames - 1e-9)))
    reordered = tuple(label for label, flag in zip(labels, moved) if flag)
    dropped_a = tuple(x for x in a if x not in labels)
    dropped_b = tuple(raw_label for raw_label, label in zip(b_raw, b) if label not in labels)
    return Correspondence(tuple(labels), untied(input_frames, input_cycle.frames),
                          untied(ordered, source_cycle.frames), mirrored, dropped_a, dropped_b, reordered)
