"""A walk's rhythm as a time warp predicts it, and the choice among candidate re-timings (method "rhythm").

Rhythm features (3,): each foot's stance share (SS to ES over the cycle) and the coefficient of
variation of the pelvis's ground speed over the cycle. For a candidate warp both follow from the
warp alone: the stance shares from where it puts the key times, the pelvis speed from the input's
pelvis arc sampled at the warp's times. A source or input cycle reads them off its own key times
and arc.

Why choose at all: the source's own phase shares (method "shares") carry its stance timing, but
they play the input's pelvis path at the source's phase durations, so the pelvis surges wherever the
input travels far in a phase the source keeps short (its speed varies more than either clip's). The
paper's Eq. (1) (method "ratio") keeps each phase's pelvis speed, but also most of the input's
shares. "rhythm" re-times with blends of the two and several pacing strengths and keeps the
candidate whose rhythm is most clearly the source's rather than the input's: the smallest distance
to the source's features minus the distance to the input's.

Weights: a stance-share difference of STANCE_SCALE counts as much as a pelvis-speed CV difference
of CV_SCALE. That is about each one's spread among walking styles (0.05-0.06 and 0.07 over the
15 Bandai-Namco walks), the CV's halved: the warp predicts the pelvis speed exactly, while the
stance by key times differs from where the foot bears weight by a frame or two.
"""
from __future__ import annotations

from typing import Sequence

import numpy as np

from locomotion.gait.cycle import Cycle, mirrored_label
from locomotion.timing.warp import PACE_SHARE, Warp, WarpSetup, guarded_warp

STANCE_SCALE = 0.05
CV_SCALE = 0.035
SCALES = np.array([STANCE_SCALE, STANCE_SCALE, CV_SCALE])
BLENDS = (("shares", 1.0), ("mean", 0.5), ("ratio", 0.0))   # name, weight of the source's own shares
PACE_SHARES = (0.0, PACE_SHARE, 1.0)   # paced warp strengths tried


def rhythm(labels: Sequence[str], knots: np.ndarray, arc_at_frames: np.ndarray) -> np.ndarray:
    """(3,) stance share of the left and right foot, pelvis-speed CV. `knots` (K + 1,): the key times of
    `labels` and the cycle length; `arc_at_frames` (N + 1,): the pelvis's cumulative ground arc at each
    frame and the wrap. A foot without both SS and ES gets NaN."""
    length = float(knots[-1])
    at = dict(zip(labels, np.asarray(knots, dtype=float)[:-1]))
    stance = []
    for foot in "LR":
        start, end = at.get(f"SS_{foot}"), at.get(f"ES_{foot}")
        stance.append(np.nan if start is None or end is None else ((end - start) % length) / length)
    speed = np.diff(np.asarray(arc_at_frames, dtype=float))
    return np.array([*stance, speed.std() / max(float(speed.mean()), 1e-12)])


def cycle_rhythm(cycle: Cycle, arc: np.ndarray, mirrored: bool = False) -> np.ndarray:
    """`rhythm` of a loop cycle from its own key times and pelvis arc (N + 1,); `mirrored` swaps the feet."""
    labels = [mirrored_label(k.label) if mirrored else k.label for k in cycle.keytimes]
    knots = np.append([float(k.frame) for k in cycle.keytimes], float(cycle.frames))
    return rhythm(labels, knots, arc)


def blend(shares: np.ndarray, ratio: np.ndarray, weight: float) -> np.ndarray:
    """Phase lengths (K,) between the source's shares and Eq. (1)'s, geometric (`weight` 1: the shares),
    lasting as long as the shares do."""
    mixed = np.exp(weight * np.log(np.maximum(shares, 1e-9)) + (1.0 - weight) * np.log(np.maximum(ratio, 1e-9)))
    return mixed * float(np.sum(shares)) / float(np.sum(mixed))


def preference(candidate: np.ndarray, source: np.ndarray, given: np.ndarray) -> float:
    """How clearly a candidate's rhythm is the source's rather than the input's (`given`): the weighted
    distance to the source's minus the distance to the input's; lower is better. NaN features are left out."""
    def distance(other: np.ndarray) -> float:
        difference = (candidate - other) / SCALES
        return float(np.sqrt(np.nansum(difference * difference)))
    return distance(source) - distance(given)


def rhythm_choice(targets: list, ratio_targets: list, w: np.ndarray, sources: Sequence, correspondences: Sequence,
                   input_cycle: Cycle, input_arc: np.ndarray, source_arcs: list,
                   setup: WarpSetup, pelvis_follows: bool = False) -> tuple[dict, Warp]:
    """Method "rhythm": of the blends of the source's shares and Eq. (1) (with the default pacing), then of the
    pacing strengths for the best blend, the guarded warp whose predicted rhythm is most clearly the source's
    (see rhythm.py); its report entry and the warp. `pelvis_follows`: the pelvis takes the sources' speed
    profile after the warp (pelvis.py), so every candidate's pelvis-speed variation is predicted as theirs."""
    shares = np.sum([wk * t for wk, t in zip(w, targets)], axis=0)
    ratio = np.sum([wk * t for wk, t in zip(w, ratio_targets)], axis=0)
    source = np.sum([wk * cycle_rhythm(s[0], arc, c.mirrored)
                     for wk, s, c, arc in zip(w, sources, correspondences, source_arcs)], axis=0)
    given = cycle_rhythm(input_cycle, input_arc)
    frames = np.arange(input_arc.size, dtype=float)
    best: tuple | None = None

    def consider(name: str, weight: float, pace: float) -> None:
        nonlocal best
        candidate = guarded_warp(blend(shares, ratio, weight), pace, setup, None)
        predicted = rhythm(setup.labels, candidate.knots, np.interp(candidate.warp, frames, input_arc))
        if pelvis_follows:
            predicted[2] = source[2]
        score = preference(predicted, source, given)
        if best is None or score < best[0]:
            best = (score, candidate, {"blend": name, "pace": pace, "input": _listed(given),
                                       "source": _listed(source), "output": _listed(predicted)})

    for name, weight in BLENDS:
        consider(name, weight, PACE_SHARE)
    if setup.warp_kind == "paced":
        name = best[2]["blend"]
        for pace in PACE_SHARES:
            if pace != PACE_SHARE:
                consider(name, dict(BLENDS)[name], pace)
    return best[2], best[1]


def _listed(features: np.ndarray) -> list:
    """Rhythm features for a report (NaN as None)."""
    return [None if not np.isfinite(v) else round(float(v), 4) for v in features]
