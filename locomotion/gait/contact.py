"""Each foot's ground contact at the timing source's share: a time warp of its own per leg.

One time warp for the whole body puts the input's key times where the source has them, yet the
span over which a foot is down (low and still) begins and ends a few frames from SS and ES, and by
a different few frames in every walk, so the output's contact and double-support shares stay
mostly the input's. Here each leg (the hip and every joint below it) is sampled on the body's warp
composed with a small monotone correction that puts the input's contact span where the source
has its own: the source's share of the cycle, and the source's offset between the two feet.
Each leg's swing peak (the other foot's MS) stays where the body's warp puts it. The foot lock
then moves each foot as the input's moved at its leg's time and holds it over its new span
(FootPlan, footlock.py).

A foot is down, for the spans here, while its ankle or its toe is within CONTACT_HEIGHT leg
lengths of that joint's planted level (its 5th-percentile height) and slower than CONTACT_SPEED
leg lengths per second, with a CONTACT_SMOOTHING median filter. The speed bound was 0.2 L/s (issue
9): at 30 fps a foot that has just struck still rolls and a central difference at the strike frame
still sees the swing, so that bound found foot flat rather than the strike, stance 0.35-0.50 of the
cycle and no double support in 6 of bandai2's 7 styles, which no walk has. At 1.0 L/s stance is
0.50-0.62 and double support 0-0.25 (normal 0.55 / 0.09), and the slow approach and lift of a
shuffling walk (elderly: 0.62) count as the contact a viewer sees; the foot lock still holds a foot
only where it is planted (held_flags).

No stance is stretched or squeezed by the correction past LEG_BOUND times what the body's warp
gives it (nor its swing); where the source's span would need more, the span goes as far as the
bound lets it. The legs go toward the plan only as far (STRENGTHS) as keeps the predicted pop
within the pop guard and every foot within SHIFT_BOUND of where its leg's own pose puts it under
the body: a longer stance with the body travelling as before stretches the leg into a lunge.
"""
from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy.ndimage import binary_closing, binary_opening, convolve1d, gaussian_filter1d, gaussian_laplace, median_filter
from scipy.signal import savgol_coeffs, savgol_filter

from locomotion.core.kinematics import Pose, global_pose
from locomotion.core.skeleton import Motion
from locomotion.gait.rig import SIDES, BodyMeasures, Rig, foot_positions

CONTACT_HEIGHT = 0.03    # leg lengths above the joint's planted level
CONTACT_SPEED = 1.0      # leg lengths per second (see the module text)
CONTACT_SMOOTHING = 0.1  # seconds, median filter


@dataclass(frozen=True)
class Span:
    """A foot's contact on a loop cycle: it starts at frame `start` in [0, N) and lasts `length` frames
    (it may wrap past the cycle's end)."""

    start: float
    length: float

    @property
    def centre(self) -> float:
        return self.start + 0.5 * self.length


def contact_mask(ankle: np.ndarray, toe: np.ndarray, body: BodyMeasures, fps: float) -> np.ndarray:
    """(F,) True where the foot is down: its ankle or toe (each (F, 3)) low and slow (see the module text)."""
    down = np.zeros(ankle.shape[0], dtype=bool)
    for track in (ankle, toe):
        height = body.height(track)
        level = np.percentile(height, 5)
        speed = np.linalg.norm(np.gradient(track, axis=0), axis=1) * fps / body.leg_length
        down |= (height - level < CONTACT_HEIGHT * body.leg_length) & (speed < CONTACT_SPEED)
    window = max(1, int(round(CONTACT_SMOOTHING * fps))) | 1
    return median_filter(down.astype(np.uint8), size=window, mode="wrap").astype(bool)


def longest_run(mask: np.ndarray) -> Span | None:
    """The longest run of True in a cyclic mask (N,) as a Span; None if it is all False or all True."""
    n = mask.size
    if mask.all() or not mask.any():
        return None
    shift = int(np.flatnonzero(~mask)[0])    # start the scan on a False frame so no run wraps
    rolled = np.roll(mask, -shift).astype(np.int8)
    edges = np.diff(np.concatenate([[0], rolled, [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    best = int(np.argmax(stops - starts))
    return Span(float((starts[best] + shift) % n), float(stops[best] - starts[best]))


def span_mask(span: Span, frames: int) -> np.ndarray:
    """(frames,) True on the frames a span covers (cyclic)."""
    t = np.arange(frames, dtype=float)
    return (t - span.start) % frames < span.length


def planted_on_warp(flags: np.ndarray, warp: np.ndarray) -> np.ndarray:
    """(N_out,) planted flags of an input loop cycle (N,) read at a warp's times (N_out + 1,), nearest frame."""
    n = flags.size
    return flags[np.rint(np.asarray(warp[:-1], dtype=float)).astype(np.int64) % n]


def held_flags(span: Span, ankle_planted: np.ndarray, toe_planted: np.ndarray,
               frames: int) -> tuple[np.ndarray, np.ndarray]:
    """The foot lock's ankle and toe flags (frames,) over a span: the ankle held from the first frame of the
    span the input's ankle or toe is planted on (the heel strike of a heel walker, the toe's of a toe walker)
    to the last its ankle is planted on; the toe held over the span where the input's toe is planted, and
    wherever the ankle is held. The span (CONTACT_SPEED) also holds the foot's slow approach and lift, which a
    lock holding them still would pull the foot through and let go of with a jump. A frame next to the span
    moves, so a central difference there reads the foot as moving: one frame either side counts as the span."""
    inside = span_mask(Span(span.start - 1.0, span.length + 2.0), frames)
    first = int(np.floor(span.start - 1.0)) % frames   # rolled to start there, the span does not wrap
    rolled = np.roll(inside, -first)
    planted = np.roll((ankle_planted | toe_planted) & inside, -first)
    # Held from the first planted frame of each run (not from the run's start) to its last planted ankle.
    started = rolled & (np.cumsum(planted) > 0)
    held = held_through(started, np.roll(ankle_planted & inside, -first))
    held = np.roll(held, first)
    return held, inside & (toe_planted | held)


def held_through(contact: np.ndarray, ankle_planted: np.ndarray) -> np.ndarray:
    """(F,) in each run of `contact`, True from its first frame through its last frame in `ankle_planted`."""
    out = np.zeros_like(contact)
    for start, stop in runs_of(contact):
        planted = np.flatnonzero(ankle_planted[start:stop])
        if planted.size:
            out[start:start + planted[-1] + 1] = True
    return out


@dataclass(frozen=True)
class KeyTimeParams:
    """Detection thresholds, relative to leg length (L) and time (s).

    A foot is in contact where one of its joints is slow and low (coarse test); inside
    each contact a joint is planted where it is within `planted_height` of its lowest
    point in that contact and slower than `planted_speed` (fine test).
    """

    smoothing_window: float = 0.083    # Savitzky-Golay window, seconds (10 frames at 120 fps)
    smoothing_degree: int = 4          # lowered automatically when the window is short
    velocity_degree: int = 2           # degree of the differentiating Savitzky-Golay filter
    speed: float = 0.5                 # coarse contact below this speed, L/s ...
    relative_speed: float = 0.1        # ... or below this fraction of the joint's 95th-percentile speed
    height: float = 0.12               # coarse contact only this close to the joint's own ground level, L
    planted_speed: float = 0.3         # fine: planted below this speed, L/s, ...
    relative_planted_speed: float = 0.05  # ... or this fraction of the joint's 95th-percentile speed
    planted_height: float = 0.015      # fine: planted within this height of the contact's lowest point, L
    ground_height: float = 0.04        # a contact must come this close to the joint's ground level, L
    spot_distance: float = 0.005       # a planted joint is this close to its planted spot, L, ...
    spot_noise: float = 3.0            # ... or the resting distance plus this many robust deviations of it
    spot_smoothing: float = 0.015      # Gaussian sigma on that distance, seconds (ignored below half a frame)
    spot_onset: bool = True            # place lift-off by the parabola the distance grows along ...
    spot_onset_fit: float = 0.98       # ... where the parabola explains at least this share of its variance
    acceleration: float = 0.0          # if > 0, planted also needs |LoG acceleration| below this, L/s^2
    log_sigma: float = 0.02            # Laplacian-of-Gaussian sigma, seconds
    peak_fit: float = 0.05             # MS: parabola fitted over this much either side of the swing peak, s
    min_run: float = 0.04              # planted/moving runs shorter than this are noise, seconds
    min_stance: float = 0.05           # a contact shorter than this is not a stance, seconds (dash: ~0.07)
    clip_margin: float = 0.1           # a stance must start and end this far inside the clip, seconds
    min_swing_travel: float = 0.15     # a step travels this far between stances, L, ...
    min_swing_lift: float = 0.05       # ... or lifts the foot this high (stepping on the spot), L


@dataclass(frozen=True)
class FootSignals:
    """Per-foot signals, each (F,): heights above the joint's ground level (L), speeds (L/s), planted flags
    (low and slow: foot flat and heel off come from these), coarse contact of the foot, and at-spot flags
    (the raw joint sits where it is planted: stance start and end come from these)."""

    ankle_height: np.ndarray
    toe_height: np.ndarray
    ankle_speed: np.ndarray
    toe_speed: np.ndarray
    ankle_planted: np.ndarray
    toe_planted: np.ndarray
    contact: np.ndarray
    ankle_at_spot: np.ndarray
    toe_at_spot: np.ndarray


def smoothing(fps: float, params: KeyTimeParams) -> tuple[int, int]:
    """Savitzky-Golay window (odd, frames) and degree for this fps."""
    window = max(5, int(round(params.smoothing_window * fps)))
    window += 1 - window % 2
    degree = min(params.smoothing_degree, window - 3)
    return window, max(degree, 1)


def runs_of(flags: np.ndarray) -> np.ndarray:
    """(R, 2) start/stop (exclusive) of each run of True."""
    padded = np.concatenate([[False], flags, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(padded))
    return edges.reshape(-1, 2)


def _clean(flags: np.ndarray, frames: int) -> np.ndarray:
    """Flags (F,) or (F, C) (each column on its own) without gaps or blips shorter than `frames`."""
    if frames < 2:
        return flags
    structure = np.ones((frames,) + (1,) * (flags.ndim - 1), dtype=bool)
    # Closing fills short gaps, opening removes short blips; pad so clip edges are not eroded.
    padded = np.concatenate([np.repeat(flags[:1], frames, axis=0), flags, np.repeat(flags[-1:], frames, axis=0)])
    padded = binary_opening(binary_closing(padded, structure), structure)
    return padded[frames:-frames]


def _velocity_and_smooth(track: np.ndarray, fps: float, params: KeyTimeParams) -> tuple[np.ndarray, np.ndarray]:
    window, degree = smoothing(fps, params)
    if track.shape[0] <= window:
        velocity = np.gradient(track, axis=0) * fps if track.shape[0] > 1 else np.zeros_like(track)
        return velocity, track
    velocity_degree = min(params.velocity_degree, window - 2)
    return savgol(track, window, velocity_degree, 1) * fps, savgol(track, window, degree, 0)


@lru_cache(maxsize=64)
def _savgol_operator(window: int, degree: int, deriv: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """scipy's savgol_filter(mode="interp") as a linear map: its interior kernel and its two edge matrices
    (window // 2, window), read off the filter's own response to unit impulses."""
    impulses = savgol_filter(np.eye(window), window, degree, deriv=deriv, axis=0, mode="interp")
    half = window // 2
    return savgol_coeffs(window, degree, deriv=deriv), impulses[:half], impulses[window - half:]


def savgol(track: np.ndarray, window: int, degree: int, deriv: int) -> np.ndarray:
    """savgol_filter(track, window, degree, deriv, axis=0, mode="interp") for track (F, D), F >= window.

    The same numbers (to rounding): scipy fits a polynomial to each edge on every call, which costs
    more than the filtering itself on the few hundred frames of a loop cycle, and key times filter
    some hundred tracks per transfer.
    """
    kernel, first, last = _savgol_operator(window, degree, deriv)
    out = convolve1d(track, kernel, axis=0, mode="constant")
    half = first.shape[0]
    out[:half] = first @ track[:window]
    out[track.shape[0] - half:] = last @ track[track.shape[0] - window:]
    return out


def foot_signals(positions: tuple[np.ndarray, np.ndarray], body: BodyMeasures, fps: float,
                 params: KeyTimeParams) -> FootSignals:
    """Smoothed heights, speeds, coarse contact and fine planted flags of an (ankle, toe) pair of (F, 3) tracks."""
    heights, speeds, planted, contact = _planted_signals(positions, body, fps, params)
    reach = smoothing(fps, params)[0]
    at_spot = [_at_planted_spot(positions[k], planted[k], reach, fps, body.leg_length, params) for k in range(2)]
    return FootSignals(heights[0], heights[1], speeds[0], speeds[1], planted[0], planted[1], contact,
                       at_spot[0], at_spot[1])


def planted_flags(positions: tuple[np.ndarray, np.ndarray], body: BodyMeasures, fps: float,
                  params: KeyTimeParams) -> tuple[np.ndarray, np.ndarray]:
    """foot_signals' ankle and toe planted flags (F,) alone, without the at-spot refinement (foot skate needs no more)."""
    _, _, planted, _ = _planted_signals(positions, body, fps, params)
    return planted[0], planted[1]


def _planted_signals(positions: tuple[np.ndarray, np.ndarray], body: BodyMeasures, fps: float,
                     params: KeyTimeParams) -> tuple[list, list, list, np.ndarray]:
    """Heights, speeds and planted flags of ankle and toe (two of each, (F,)) and the foot's contact (F,)."""
    min_run = max(1, int(round(params.min_run * fps)))
    heights, speeds, coarse, fast = [], [], [], []
    for track in positions:
        velocity, smooth = _velocity_and_smooth(track, fps, params)
        speed = np.linalg.norm(velocity, axis=1) / body.leg_length
        height = body.height(smooth)
        height = (height - percentile(height, 5)) / body.leg_length
        fast.append(percentile(speed, 95))
        threshold = max(params.speed, params.relative_speed * fast[-1])
        low_and_slow = (speed < threshold) & (height < params.height)
        if params.acceleration > 0:
            sigma = max(params.log_sigma * fps, 0.5)
            accel = np.stack([gaussian_laplace(track[:, a], sigma) for a in range(3)], axis=1)
            low_and_slow &= np.linalg.norm(accel, axis=1) * fps * fps / body.leg_length < params.acceleration
        heights.append(height)
        speeds.append(speed)
        coarse.append(low_and_slow)
    contact = _clean(coarse[0] | coarse[1], min_run)
    fine_speed = [max(params.planted_speed, params.relative_planted_speed * f) for f in fast]
    planted = [np.zeros_like(contact), np.zeros_like(contact)]
    for start, stop in runs_of(contact):
        if min(heights[0][start:stop].min(), heights[1][start:stop].min()) > params.ground_height:
            contact[start:stop] = False  # slow but in the air (the top of a step on the spot)
            continue
        for k in range(2):
            local = heights[k][start:stop]
            fine = (local - local.min() < params.planted_height) & (speeds[k][start:stop] < fine_speed[k])
            planted[k][start:stop] = fine
    cleaned = _clean(np.stack(planted, axis=1), min_run) & contact[:, None]   # both joints in one pass
    planted = [cleaned[:, 0], cleaned[:, 1]]
    return heights, speeds, planted, contact


def percentile(values: np.ndarray, q: float) -> float:
    """np.percentile(values, q) of a 1-D finite array: the same number (numpy's linear method, step by step)
    without its per-call overhead, several times the work on the few hundred frames of a loop cycle."""
    count = values.size
    quantile = q / 100
    virtual = (count - 1) * quantile   # numpy's virtual index for the linear method
    if virtual >= count - 1:
        return float(values.max())
    if virtual < 0:
        return float(values.min())
    low = int(np.floor(virtual))
    ordered = np.partition(values, [low, low + 1])
    below, above = ordered[low], ordered[low + 1]
    gamma = virtual - low
    difference = above - below
    return float(above - difference * (1 - gamma) if gamma >= 0.5 else below + difference * gamma)


def _at_planted_spot(track: np.ndarray, planted: np.ndarray, reach: int, fps: float, leg_length: float,
                     params: KeyTimeParams) -> np.ndarray:
    """Sharpen each planted run to the frames where the raw joint sits at its planted spot.

    Smoothed speeds lag at contact and lift by half a filter window; the raw distance to the
    spot (median position of the run) does not, so each run is extended while the joint is
    still (or already) at its spot. The tolerance is the larger of a fixed fraction of the
    leg and a multiple of the noise measured on the run itself.
    """
    out = np.zeros_like(planted)
    sigma = params.spot_smoothing * fps
    radius = int(4.0 * sigma + 0.5) if sigma >= 0.5 else 0   # gaussian_filter1d's kernel radius (truncate=4)
    # Each run looks at most 2 * reach frames past its ends (extension, then the onset fit); the
    # distance is computed on that stretch plus the filter's radius, which gives the same values there
    # as filtering the whole clip.
    margin = 2 * reach + 2 + radius
    for run_start, run_stop in runs_of(planted):
        offset = max(run_start - margin, 0)
        stretch = track[offset:min(run_stop + margin, track.shape[0])]
        start, stop = run_start - offset, run_stop - offset
        spot = median_rows(stretch[start:stop])
        distance = np.linalg.norm(stretch - spot, axis=1) / leg_length
        if sigma >= 0.5:
            distance = gaussian_filter1d(distance, sigma, mode="nearest")
        resting = distance[start:stop]
        floor = float(median_rows(resting))
        spread = 1.4826 * float(median_rows(np.abs(resting - floor)))
        tolerance = max(params.spot_distance, floor + params.spot_noise * spread)
        near = distance < tolerance
        first, last = start, stop - 1
        while first > max(start - reach, 0) and near[first - 1]:
            first -= 1
        while last < min(stop - 1 + reach, near.size - 1) and near[last + 1]:
            last += 1
        if params.spot_onset:
            # Feet land with speed, so the tolerance test is sharp at SS; they lift off from rest, so
            # the distance grows like a parabola and crosses the tolerance late: ES needs the fit.
            last = max(_onset(distance, last, floor, tolerance, reach, arriving=False,
                              min_fit=params.spot_onset_fit), first)
        out[offset + first:offset + last + 1] = True
    return out


def planted_speeds(motion: Motion, rig: Rig, body: BodyMeasures, pose: Pose | None = None,
                   params: KeyTimeParams = KeyTimeParams(), signals: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal speeds (F - 1, 4) of left ankle, left toe, right ankle, right toe in leg lengths per
    second, and whether each joint is planted on both ends of that frame step (F - 1, 4).
    `signals` (foot -> FootSignals, as KeyTimes.signals) saves recomputing the planted flags."""
    pose = global_pose(motion) if pose is None else pose
    tracks = {side: foot_positions(motion, pose, rig, side) for side in SIDES}
    return track_planted_speeds(tracks, body, motion.fps, params, signals)


def track_planted_speeds(tracks: dict, body: BodyMeasures, fps: float, params: KeyTimeParams = KeyTimeParams(),
                         signals: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    """planted_speeds from foot tracks already at hand: side -> (ankle (F, 3), toe (F, 3)) global positions."""
    speeds, planted = [], []
    for side in SIDES:
        flags_of_side = ((signals[side].ankle_planted, signals[side].toe_planted) if signals
                         else planted_flags(tracks[side], body, fps, params))
        for track, flags in zip(tracks[side], flags_of_side):
            horizontal = body.horizontal(track)
            speeds.append(np.linalg.norm(np.diff(horizontal, axis=0), axis=1) * fps / body.leg_length)
            planted.append(flags[1:] & flags[:-1])
    return np.stack(speeds, axis=1), np.stack(planted, axis=1)


def median_rows(values: np.ndarray) -> np.ndarray:
    """np.median over axis 0 of finite values (the same numbers: the middle one, or the mean of the middle
    two), without its per-call overhead, which dominates on the short runs here."""
    ordered = np.sort(values, axis=0)
    half = ordered.shape[0] // 2
    return ordered[half] if ordered.shape[0] % 2 else (ordered[half - 1] + ordered[half]) / 2


def _onset(distance: np.ndarray, edge: int, floor: float, tolerance: float, reach: int, arriving: bool,
           min_fit: float = 0.95) -> int:
    """Where a joint really leaves (or reaches) its spot. From rest its distance to the spot grows like a
    parabola and crosses the tolerance a few frames after it starts moving; fit that parabola outside the
    run and return the frame where it meets the noise floor. The edge only ever moves toward the run."""
    step = -1 if arriving else 1
    outside = []
    frame = edge + step
    while 0 <= frame < distance.size and len(outside) < reach and distance[frame] < 8 * tolerance:
        outside.append(frame)
        frame += step
    if len(outside) < 2:
        return edge
    frames = np.array([edge - step * k for k in range(reach // 2, -1, -1)] + outside)
    frames = frames[(frames >= 0) & (frames < distance.size)]
    excess = np.maximum(distance[frames] - floor, 0.0)
    low, high, count = edge - step * (reach // 2), edge + step, 4 * (reach // 2 + 1) + 1
    # np.linspace(low, high, count), computed as it does (low != high), without its per-call overhead.
    candidates = np.arange(count) * ((high - low) / (count - 1)) + low
    candidates[-1] = high
    gap = np.maximum(step * (frames[None, :] - candidates[:, None]), 0.0) ** 2
    scale = (gap @ excess) / np.maximum((gap * gap).sum(axis=1), 1e-12)
    cost = ((excess[None, :] - scale[:, None] * gap) ** 2).sum(axis=1)
    best = int(np.argmin(cost))
    explained = 1.0 - cost[best] / max(float(((excess - excess.mean()) ** 2).sum()), 1e-12)
    if explained < min_fit:
        return edge  # not a clean lift from rest (a rolling toe): keep the tolerance crossing
    root = float(candidates[best])
    moved = int(np.ceil(root - 1e-9)) if arriving else int(np.floor(root + 1e-9))
    # Only ever pull the edge in toward the run; the tolerance test already bounds it outward.
    return max(moved, edge) if arriving else min(moved, edge)
