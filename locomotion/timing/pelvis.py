"""The pelvis's rhythm: its forward progress, bob and sway timed as the sources', before the feet are locked.

A time warp plays the input's pelvis path at the sources' phase durations: where the input travels far in a
phase the source keeps short, the pelvis surges at every strike (twice a real walk's speed variation), and
its bob and sway keep the input's timing against the feet, which a viewer reads as the input's style. Here,
as distance matching does in game engines, the pelvis's forward progress over the output cycle follows the
shape of the sources' speed profile, scaled to the input's stride; its bob (vertical, twice per cycle) and
sway (lateral, once) are shifted cyclically so each peaks where the sources' does against their key times,
with the input's amplitudes kept. Each source is laid on the output cycle by its key times: uniformly
scaled to the output's length and shifted by the circular mean offset of the matched key times (the way
contact.py lays the sources' contacts). The root-motion joint's translation changes, and both legs are solved
(two-bone IK) so that each foot keeps its path over the ground: a foot carried along with the pelvis would land
and lift at the pelvis's new speed, not its own. The foot lock then holds the planted feet as before.
"""
from __future__ import annotations

from dataclasses import replace
from typing import Sequence

import numpy as np

from locomotion.core.ik import Leg, solve_legs
from locomotion.core.ops import with_rotations, with_translations
from locomotion.core.quat import circular_mean
from locomotion.gait.analysis import Analysis
from locomotion.gait.contact import span_mask
from locomotion.gait.cycle import Cycle, cycle_spans, looped_track, parent_transform
from locomotion.gait.joints import walking_direction
from locomotion.gait.rig import SIDES, BodyMeasures, Rig
from locomotion.timing.match import match_keytimes
from locomotion.timing.types import TimingResult
from locomotion.timing.upper_body import harmonic

COHERENT = 0.5      # a bob or sway curve whose harmonic explains less of it than this keeps the input's timing
STILL = 0.004       # leg lengths of bob or sway amplitude below which its phase is noise
COMPONENTS = (("sway", 1, 1), ("bob", 2, 2))   # (component, its row in _frames' axes, cycles per gait cycle of
                                               # its dominant harmonic)


def _frames(cycle: Cycle, rig: Rig, body: BodyMeasures) -> tuple[np.ndarray, np.ndarray]:
    """The pelvis over a loop cycle with its wrap frame (N + 1, 3), and the cycle's (forward, lateral, up) axes
    (3, 3) as rows, lateral = up x forward for every clip alike."""
    track = looped_track(cycle.pose.positions[:, rig["pelvis"]], cycle.transform, wrap=True)
    forward = walking_direction(cycle, body)
    up = body.up
    return track, np.stack([forward, np.cross(up, forward), up])


def _components(cycle: Cycle, rig: Rig, body: BodyMeasures) -> dict[str, np.ndarray]:
    """The pelvis's progress (N + 1,) from frame 0 along the walking direction, and its bob and sway (N,) with
    the straight line from frame 0 to the wrap frame taken out (so they are cyclic), in leg lengths; and the
    cycle's axes (3, 3) they are read along (`_frames`)."""
    track, axes = _frames(cycle, rig, body)
    local = (track - track[0]) @ axes.T / body.leg_length
    n = cycle.frames
    line = np.linspace(0.0, 1.0, n + 1)[:, None] * local[-1]
    cyclic = (local - line)[:n]
    return {"progress": local[:, 0], "sway": cyclic[:, 1], "bob": cyclic[:, 2], "axes": axes}


def _alignment(result: TimingResult, target: Analysis, source: Analysis) -> tuple[float, bool]:
    """The output time of the source cycle's frame 0 once it is scaled to the output's length and laid on the
    output's key times (circular mean of the matched key times' offsets), and whether its feet are mirrored."""
    matched = match_keytimes(target.cycle, source.cycle)
    n_out = result.motion.frame_count
    scale = n_out / source.cycle.frames
    out_times = dict(zip(result.labels, result.target_times))
    offsets = [out_times[x] - scale * f for x, f in zip(matched.labels, matched.source_frames) if x in out_times]
    return circular_mean(offsets, period=n_out), matched.mirrored


def _laid(curve: np.ndarray, n_out: int, offset: float) -> np.ndarray:
    """A source's cyclic curve (N_src,) scaled to the output's length and delayed by `offset` output frames."""
    n_src = curve.size
    times = ((np.arange(n_out) - offset) * n_src / n_out) % n_src
    return np.interp(times, np.arange(n_src + 1), np.append(curve, curve[0]))


def _laid_progress(progress: np.ndarray, n_out: int, offset: float) -> np.ndarray:
    """A source's normalised progress (N_src + 1,) from 0 to 1, laid as `_laid`, from 0 at output frame 0 to 1
    at the wrap frame (N_out + 1,): the shape of its speed profile on the output cycle."""
    n_src = progress.size - 1
    share = progress / max(progress[-1], 1e-12)
    times = (np.arange(n_out + 1) - offset) * n_src / n_out
    laps = np.floor(times / n_src)
    laid = laps + np.interp(times - laps * n_src, np.arange(n_src + 1), share)
    return laid - laid[0]


def _cyclic_delay(curve: np.ndarray, frames: float) -> np.ndarray:
    """A cyclic curve (N,) delayed by a (fractional) number of frames."""
    n = curve.size
    times = (np.arange(n) - frames) % n
    return np.interp(times, np.arange(n + 1), np.append(curve, curve[0]))


def pelvis_rhythm(result: TimingResult, target: Analysis, sources: Sequence[tuple[Analysis, float]]
                  ) -> tuple[TimingResult, dict]:
    """The re-timed cycle with the pelvis's progress, bob and sway timed as the sources' (see the module text),
    and what was done: the progress's largest shift (leg lengths), and per bob and sway its harmonic's order,
    its shift in output frames and what kept it where it was ("still", "no clear rhythm"), if anything."""
    n_out = result.motion.frame_count
    body, rig = target.body, target.rig
    mine = _components(result.cycle, rig, body)
    laid: dict[str, list] = {"progress": [], "bob": [], "sway": []}
    weights = []
    for source, weight in sources:
        if weight <= 0:
            continue
        offset, mirrored = _alignment(result, target, source)
        theirs = _components(source.cycle, source.rig, source.body)
        laid["progress"].append(_laid_progress(theirs["progress"], n_out, offset))
        laid["bob"].append(_laid(theirs["bob"], n_out, offset))
        laid["sway"].append(_laid(theirs["sway"], n_out, offset) * (-1.0 if mirrored else 1.0))
        weights.append(float(weight))
    if not weights:
        return result, {}
    w = np.array(weights) / sum(weights)
    travel = mine["progress"][-1]
    shift = np.zeros((n_out, 3))
    report: dict = {}
    if travel > 1e-3:
        progress = travel * np.tensordot(w, np.array(laid["progress"]), axes=1)
        shift[:, 0] = (progress - mine["progress"])[:n_out]
        report["progress"] = {"largest_shift": round(float(np.abs(shift[:, 0]).max()), 4)}
    for name, k, order in COMPONENTS:
        source_curve = np.tensordot(w, np.array(laid[name]), axes=1)
        own, wanted = harmonic(mine[name], order), harmonic(source_curve, order)
        row = {"order": order, "shift_frames": 0.0, "limited_by": None}
        report[name] = row
        if min(abs(own), abs(wanted)) * 2 < STILL:
            row["limited_by"] = "still"
            continue
        explained = [2 * abs(h) ** 2 / max(float(np.var(c)), 1e-18) for h, c in ((own, mine[name]),
                                                                              (wanted, source_curve))]
        if min(explained) < COHERENT:
            row["limited_by"] = "no clear rhythm"
            continue
        period = n_out / order
        delay = (np.angle(own) - np.angle(wanted)) / (2 * np.pi * order) * n_out
        delay = float((delay + period / 2) % period - period / 2)
        shift[:, k] = _cyclic_delay(mine[name], delay) - mine[name]
        row["shift_frames"] = round(delay, 3)
    world = shift @ mine["axes"] * body.leg_length
    root = result.cycle.root_joint
    parent_rotation, _ = parent_transform(result.motion, root)
    translations = np.array(result.motion.translations, copy=True)
    translations[:, root] += world @ parent_rotation
    motion = with_translations(result.motion, [root], translations)
    motion = _feet_kept(motion, result.cycle, rig, body, translations, world)
    return replace(result, motion=motion, cycle=replace(result.cycle, motion=motion)), report


def _feet_kept(motion, cycle: Cycle, rig: Rig, body: BodyMeasures, translations: np.ndarray, shift: np.ndarray):
    """The motion with both legs solved (two-bone IK, every frame) so each foot keeps its path over the ground
    and its orientation from `cycle` (before the pelvis moved by `shift` (N, 3)), the whole path moved by the
    pelvis's mean ground shift over the foot's contact: a foot carried along with the pelvis would land and
    lift at the pelvis's new speed, not its own, and a foot left where it was would make the leg take up the
    whole shift; moved by the mean, the leg takes up only what the pelvis departs from it during the contact
    (a constant move of a whole foot path keeps the loop closed and the planted foot still)."""
    pose = cycle.pose
    spans = cycle_spans(cycle, rig, body)
    legs = []
    for side in SIDES:
        ankle = rig[f"{side}_ankle"]
        span = spans[side]
        inside = span_mask(span, cycle.frames) if span is not None else np.ones(cycle.frames, dtype=bool)
        moved = body.horizontal(shift[inside].mean(axis=0))
        legs.append(Leg(rig[f"{side}_hip"], rig[f"{side}_knee"], ankle, pose.positions[:, ankle] + moved,
                        np.ones(motion.frame_count), pose.rotations[:, ankle]))
    rotations = solve_legs(motion.skeleton, np.array(motion.rotations), translations, legs)
    joints = sorted({j for leg in legs for j in (leg.hip, leg.knee, leg.ankle)})
    return with_rotations(motion, joints, rotations)
