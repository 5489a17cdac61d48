"""One-frame knee snaps eased out of a locked, re-timed loop cycle.

Where a leg plays on a warp of its own, or the foot lock lets a held foot go, a knee can change its bend
within a frame or two far faster than either clip ever bends it (a snap at the loop seam or at toe-off).
Here each leg's frames whose knee accelerates past SNAP_EASE times the largest knee acceleration of input
and sources, and their neighbours, are smoothed over time (each leg joint's rotation a Gaussian-weighted
mean of its neighbours', cyclic). Frames where the foot is down keep their rotations, so nothing planted
moves (nor the frame either side); the loop stays closed.
"""
from __future__ import annotations

from dataclasses import replace
from typing import Sequence

import numpy as np
from scipy.ndimage import binary_dilation

from locomotion.core.ops import with_rotations
from locomotion.core.quat import continuous
from locomotion.gait.analysis import Analysis
from locomotion.gait.contact import contact_mask
from locomotion.gait.joints import find_hinges, signed_bend
from locomotion.gait.rig import SIDES, foot_positions, leg_joints
from locomotion.quality.measures import angular_acceleration
from locomotion.timing.types import TimingResult

SNAP_EASE = 1.3      # a knee accelerating past this times the largest of input's and sources' is eased
NEIGHBOURS = 2       # frames either side of a snapping frame that are smoothed with it
PASSES = 3           # smoothing passes at most


def _largest(analysis: Analysis) -> float:
    """The largest knee acceleration of an analysed clip's loop cycle (degrees/s²), once per cycle."""
    cycle = analysis.cycle

    def compute() -> float:
        rotations, translations = np.array(cycle.motion.rotations), np.array(cycle.motion.translations)
        knees = [h for h in find_hinges(cycle.motion, analysis.rig) if h.name.endswith("_knee")]
        return max([float(np.abs(angular_acceleration(signed_bend(rotations, translations, h),
                                                    cycle.motion.fps)).max()) for h in knees] or [0.0])
    return cycle.memoised("largest_knee_acceleration", compute, analysis.rig)


def _smoothed(track: np.ndarray) -> np.ndarray:
    """(N, K, 4) cyclic quaternion tracks, each frame the Gaussian-weighted (sigma 1 frame) mean of itself and
    its neighbours, each neighbour taken on the frame's own hemisphere (the loop's seam may flip a sign)."""
    offsets = np.arange(-NEIGHBOURS, NEIGHBOURS + 1)
    weights = np.exp(-0.5 * offsets.astype(float) ** 2)
    near = np.stack([np.roll(track, -k, axis=0) for k in offsets])             # (2n+1, N, K, 4)
    near *= np.where(np.sum(near * track[None], axis=-1, keepdims=True) < 0, -1.0, 1.0)
    mean = np.tensordot(weights, near, axes=1)
    return mean / np.linalg.norm(mean, axis=-1, keepdims=True)


def ease_snaps(result: TimingResult, target: Analysis, sources: Sequence[tuple[Analysis, float]]
               ) -> tuple[TimingResult, dict]:
    """The result with its legs' snapping frames smoothed (see the module text), and how many were."""
    motion = result.motion
    limit = SNAP_EASE * max([_largest(target)] + [_largest(a) for a, _ in sources])
    if not limit > 0:
        return result, {"frames": 0}
    knees = {h.name.split("_")[0]: h for h in find_hinges(target.cycle.motion, target.rig) if h.name.endswith("_knee")}
    rotations = continuous(np.array(motion.rotations), axis=0)
    translations = np.array(motion.translations)
    pose = result.cycle.pose
    eased = 0
    changed: set[int] = set()
    for side in SIDES:
        hinge = knees.get(side)
        if hinge is None:
            continue
        ankle, toe = foot_positions(motion, pose, target.rig, side)
        # The foot's contact and a frame either side (where the skate measure may still count it down).
        planted = binary_dilation(contact_mask(ankle, toe, target.body, motion.fps), iterations=1)
        joints = leg_joints(target.rig, motion.skeleton, side)
        for _ in range(PASSES):
            bend = signed_bend(rotations, translations, hinge)
            snapping = np.abs(angular_acceleration(bend, motion.fps)) > limit
            frames = binary_dilation(snapping, iterations=NEIGHBOURS) & ~planted
            if not frames.any():
                break
            smooth = _smoothed(rotations[:, joints])
            at = np.flatnonzero(frames)
            rotations[np.ix_(at, joints)] = smooth[at]
            eased += int(at.size)
            changed.update(joints)
    if not changed:
        return result, {"frames": 0}
    out = with_rotations(motion, sorted(changed), rotations)
    return replace(result, motion=out, cycle=replace(result.cycle, motion=out)), {"frames": eased}
