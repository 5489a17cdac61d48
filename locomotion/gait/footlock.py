"""The foot lock: planted feet held still on a re-timed loop cycle with two-bone IK on the legs.

On one warp for the whole body a foot is held where it first lies flat, over the contacts the
detector finds on the re-timed cycle. For legs on warps of their own (contact.py) each foot's
plan says where it goes (the input's foot at its leg's time) and over which frames it is held;
where a held foot is out of the leg's reach the pelvis sinks (at most PELVIS_DROP) and, on the
toe, the heel lifts (ik.toe_pivot). While a loop cycle is built (loop.py), its seam blend keeps
planted feet on the clip's own (`lock_blended_feet`, right after `lock_feet`).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.spatial.transform import Rotation

from locomotion.core.ik import Leg, pelvis_drop, solve_leg, solve_legs, toe_pivot
from locomotion.core.kinematics import Pose, forward_kinematics
from locomotion.core.ops import with_rotations, with_translations
from locomotion.core.skeleton import Motion
from locomotion.gait.contact import KeyTimeParams, held_through, planted_flags, runs_of
from locomotion.gait.cycle import Cycle, looped_track, parent_transform
from locomotion.gait.rig import SIDES, BodyMeasures, Rig, foot_positions


def _contact_corrections(ankle: np.ndarray, toe: np.ndarray, ankle_planted: np.ndarray, toe_planted: np.ndarray,
                         ramp: int) -> np.ndarray:
    """(F, 3) ground-plane shifts that hold each planted ankle where it first lies flat.

    Before the heel lands (a toe strike) the first ankle shift is held, so the foot rolls as it did;
    in push off, once the heel is up, the toe is held where it was; a contact without a planted
    ankle holds its toe throughout.
    Shifts ease in and out over `ramp` frames of the neighbouring swing so nothing jumps.
    """
    frames = ankle.shape[0]
    contact = ankle_planted | toe_planted
    corrections = np.zeros((frames, 3))
    fade = np.zeros(frames)
    for start, stop in runs_of(contact):
        span = np.arange(start, stop)
        planted = np.flatnonzero(ankle_planted[start:stop])
        if planted.size:
            both = np.flatnonzero(ankle_planted[start:stop] & toe_planted[start:stop])
            reference = start + int(both[0] if both.size else planted[0])
            held = ankle[reference] - ankle[span]
            # Hold the shift of the nearest planted-ankle frame over toe-only frames.
            nearest = planted[np.clip(np.searchsorted(planted, span - start), 0, planted.size - 1)]
            earlier = planted[np.clip(np.searchsorted(planted, span - start, side="right") - 1, 0, planted.size - 1)]
            nearest = np.where(span - start > planted[-1], earlier, nearest)
            held = held[nearest]
            # Push off: the heel is up and the foot turns on its toe, so from then on hold the toe.
            last = start + int(planted[-1])
            rolling = span > last
            held[rolling] = held[last - start] + (toe[last] - toe[span[rolling]])
        else:
            held = toe[start] - toe[span]
        corrections[span] = held
        fade[span] = 1.0
        for edge, direction in ((start, -1), (stop - 1, 1)):
            for k in range(1, ramp + 1):
                frame = edge + direction * k
                if not 0 <= frame < frames or contact[frame]:
                    break
                weight = 0.5 + 0.5 * np.cos(np.pi * k / (ramp + 1))
                if weight > fade[frame]:
                    fade[frame] = weight
                    corrections[frame] = corrections[edge] * weight
    return corrections


def _grown_into(span: np.ndarray, flags: np.ndarray) -> np.ndarray:
    """(F,) `span` grown, frame by frame, into the True frames of `flags` right next to it (no gap crossed)."""
    grown = span.copy()
    while True:
        step = grown | (flags & (np.roll(grown, 1) | np.roll(grown, -1)))
        if (step == grown).all():
            return grown
        grown = step


PELVIS_DROP = 0.08   # leg lengths: the most the foot lock lowers the pelvis for a leg on its own warp


def _lowered(motion: Motion, translations: np.ndarray, root: int, world_shift: np.ndarray) -> np.ndarray:
    """Local translations (F, J, 3) with the root-motion joint moved by world-space shifts (F, 3) (its parent is
    static: frame 0's transform)."""
    parent_rotation, _ = parent_transform(motion, root)
    out = np.array(translations, copy=True)
    out[:, root] -= world_shift @ parent_rotation
    return out


def _eased(mask: np.ndarray, frames: int) -> np.ndarray:
    """(F,) 1 on a cyclic mask's frames, falling linearly to 0 over `frames` frames either side of it."""
    weight = mask.astype(float)
    for k in range(1, frames + 1):
        step = mask.astype(float) * (1.0 - k / (frames + 1))
        weight = np.maximum(weight, np.maximum(np.roll(step, k), np.roll(step, -k)))
    return weight


def lock_feet(cycle: Cycle, rig: Rig, body: BodyMeasures,
              plans: dict | None = None) -> tuple[Motion, dict]:
    """Hold planted feet still on the re-timed loop with two-bone IK on the legs (leg joints only).

    Re-timing keeps each stance's slide but changes its duration, and slowing a landing makes
    the detector count frames as planted that still move: both raise foot skate per second.
    Contacts are found on three copies of the loop so that a stance over the seam is one contact.
    Unlike `lock_blended_feet` (the seam blend of a cycle being built), it holds each planted foot still at
    the spot where it first lies flat on a finished loop, or where a leg's plan puts it.
    """
    motion = cycle.motion
    n = motion.frame_count
    pose = cycle.pose
    params = KeyTimeParams()
    ramp = max(2, int(round(0.12 * motion.fps)))
    back = cycle.transform.rotation.inv()
    rotations = np.array(motion.rotations)
    translations = np.array(motion.translations)
    largest = 0.0
    locked_frames = 0
    requests = []
    for side in SIDES:
        plan = None if plans is None else plans[side]
        hip, knee, ankle_joint = rig[f"{side}_hip"], rig[f"{side}_knee"], rig[f"{side}_ankle"]
        # The foot's track: where the re-timed cycle has it, or, for a leg on a warp of its own, where its plan
        # puts it. Three copies laid end to end, from the ground transform alone (no second forward kinematics).
        moved = foot_positions(motion, pose, rig, side)
        ankle, toe = moved if plan is None else (plan.ankle, plan.toe)
        ankle3, toe3 = looped_track(ankle, cycle.transform, 3), looped_track(toe, cycle.transform, 3)
        ankle_planted, toe_planted = planted_flags((ankle3, toe3), body, motion.fps, params)
        if plan is not None:
            # The planned span, and the frames next to it where the foot is already down; the ankle is held
            # from each contact's start through the last frame it is planted on (the plan's or the detector's),
            # so a planted ankle never moves.
            near = _grown_into(np.tile(plan.toe_planted, 3), ankle_planted | toe_planted)
            ankle_planted = held_through(near, np.tile(plan.ankle_planted, 3) | (ankle_planted & near))
            toe_planted = near
        shifts = _contact_corrections(body.horizontal(ankle3), body.horizontal(toe3), ankle_planted,
                                      toe_planted, ramp if plan is None else 2 * ramp)[n:2 * n]
        shifts = body.horizontal(back.apply(shifts))   # middle copy -> the cycle's own frame
        goal = ankle + shifts
        size = np.linalg.norm(goal - moved[0], axis=1)
        active = size > 1e-9 * body.leg_length
        if not active.any():
            continue
        largest = max(largest, float(size.max()) / body.leg_length)
        locked_frames += int(active.sum())
        reach = 0.9993 * (np.linalg.norm(pose.positions[:, knee] - pose.positions[:, hip], axis=-1)
                         + np.linalg.norm(pose.positions[:, ankle_joint] - pose.positions[:, knee], axis=-1))
        orientation = pose.rotations[:, ankle_joint] if plan is None else plan.ankle_rotation
        contact = (ankle_planted | toe_planted)[n:2 * n]
        requests.append((Leg(hip, knee, ankle_joint, goal, active.astype(float), orientation), toe + shifts, reach,
                         contact))
    hips = [pose.positions[:, leg.hip] for leg, *_ in requests]
    if plans is not None and requests:
        # A leg on a warp of its own may hold its foot where the body has moved past the leg's reach: the pelvis
        # sinks (at most PELVIS_DROP leg lengths) so it reaches, as a body does in a longer stance.
        drop = pelvis_drop(np.stack(hips), np.stack([leg.target for leg, *_ in requests]),
                           0.9997 * np.stack([reach for _, _, reach, _ in requests]), body.up,
                           PELVIS_DROP * body.leg_length, max(1, int(round(0.1 * motion.fps))))
        translations = _lowered(motion, translations, cycle.root_joint, drop[:, None] * body.up)
        hips = [h - drop[:, None] * body.up for h in hips]
    legs_requested = []
    for (leg, toe_goal, reach, contact), hip_position in zip(requests, hips):
        # Where the held foot is past the leg's reach, the toe stays and the heel lifts: in contact, easing out
        # over the first frames of the swing (cut at the toe's lift, the ankle would jump and the knee snap).
        goal, orientation = toe_pivot(hip_position, leg.target, toe_goal, reach, leg.target_rotation,
                                      _eased(contact, ramp))
        legs_requested.append(replace(leg, target=goal, target_rotation=orientation))
    requests = legs_requested
    rotations = solve_legs(motion.skeleton, rotations, translations, requests)   # both legs in one pass
    legs = sorted({rig[f"{side}_{role}"] for side in SIDES for role in ("hip", "knee", "ankle")})
    locked = with_rotations(motion, legs, rotations) if locked_frames else motion
    if plans is not None and locked_frames:
        locked = with_translations(locked, [cycle.root_joint], translations)
    return locked, {"largest_correction": round(largest, 6), "frames": locked_frames}


def lock_blended_feet(motion: Motion, pose: Pose, rig: Rig, signals: dict, rotations: np.ndarray,
                      translations: np.ndarray, start: int, window: int, params: KeyTimeParams) -> np.ndarray:
    """Keep planted feet where stance i has them during the blend, so blending two poses does not slide them.

    Unlike `lock_feet`, it works on a cycle being built (loop.py), over its seam blend alone: each ankle is
    pulled onto the clip's own ankle at the same frame, weighted by the detector's planted flags and a ramp,
    with no held landing spot, no pelvis drop and no heel lift."""
    frames = np.arange(start, start + rotations.shape[0])
    ramp_in = max(2, int(round(params.min_run * motion.fps)) + 1)
    ramp = np.clip(np.arange(frames.size) / ramp_in, 0.0, 1.0) * (np.arange(frames.size) < window)
    legs = []
    for side in SIDES:
        contact = (signals[side].ankle_planted | signals[side].toe_planted)[frames].astype(float)
        weight = np.minimum(gaussian_filter1d(contact, max(1.0, 0.02 * motion.fps)), contact) * ramp
        ankle = rig[f"{side}_ankle"]
        legs.append(Leg(rig[f"{side}_hip"], rig[f"{side}_knee"], ankle, pose.positions[frames, ankle], weight,
                        pose.rotations[frames, ankle]))
    return solve_legs(motion.skeleton, rotations, translations, legs)


@dataclass(frozen=True)
class FootPlan:
    """What the foot lock does with one foot of the re-timed cycle: the planted ankle and toe flags (N_out,) it
    holds, and where the foot goes: the input's ankle and toe (N_out, 3 each) and ankle orientation
    (N_out, 3, 3) at the leg's time, moved on the ground by the pelvis's mean offset over the contact between
    the body's time and the leg's (so the foot moves over the ground as the input's did, and the leg reaches it
    as well at the contact's start as at its end)."""

    ankle_planted: np.ndarray
    toe_planted: np.ndarray
    ankle: np.ndarray
    toe: np.ndarray
    ankle_rotation: np.ndarray


# ------------------------------------------------------------------------------------ the path's lock
# lock_path (was path._lock_feet, _pivot_on_toe) stands beside lock_feet until the two are merged, so that
# the merge is one diff.

HEEL_OFF = 0.015   # leg lengths the ankle rises above its landing height before the foot turns on the toe


def lock_path(skeleton, rig: Rig, body: BodyMeasures, rotations: np.ndarray, translations: np.ndarray,
              lock: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """Hold each planted ankle at its landing spot (horizontally) and its landing yaw, by two-bone IK.

    Unlike lock_feet (a re-timed loop cycle: contacts detected on it or planned, each foot held where it first
    lies flat, ground shifts eased over the swing, the pelvis lowered where a leg cannot reach), this locks a
    walk along a path: the contacts are given as lock weights (2, F) (the cycles' lock curves, blended), each
    foot is held where and at the yaw it landed, the path's turn since `heading` (F,) at landing undone, and it
    turns about its toe once the heel rises (_pivot_on_toe), one leg at a time. Returns the rotations (F, J, 4).
    """
    pose = forward_kinematics(skeleton, rotations, translations)
    up = body.up
    frames = np.arange(rotations.shape[0])
    for k, side in enumerate(SIDES):
        weight = lock[k]
        ankle = rig[f"{side}_ankle"]
        active = weight > 1e-6
        if not active.any():
            continue
        run_start = active & ~np.concatenate([[False], active[:-1]])
        run_id = np.cumsum(run_start) - 1
        # The landing frame of each stance: the first frame where its lock weight is (nearly) full.
        full = active & (weight >= 0.999)
        first_full = np.full(run_id.max() + 1, -1)
        hits = np.flatnonzero(full)
        ids = run_id[hits]
        order = np.unique(ids, return_index=True)
        first_full[order[0]] = hits[order[1]]
        peak = np.zeros(run_id.max() + 1)
        np.maximum.at(peak, run_id[active], weight[active])
        missing = first_full < 0
        if missing.any():
            # Stances that never reach full weight land at their heaviest frame.
            for rid in np.flatnonzero(missing):
                members = frames[active & (run_id == rid)]
                first_full[rid] = members[np.argmax(weight[members])]
        landing = np.where(active, first_full[np.maximum(run_id, 0)], frames)
        position = pose.positions[:, ankle]
        target = body.horizontal(position[landing]) + (position - body.horizontal(position))
        unturn = Rotation.from_rotvec(np.outer(heading[landing] - heading, up)).as_matrix()
        target_rotation = unturn @ pose.rotations[:, ankle]
        target = _pivot_on_toe(skeleton, rig, body, side, pose, translations, target, target_rotation, active,
                               run_id, landing, frames)
        rotations = solve_leg(skeleton, rotations, translations, rig[f"{side}_hip"], rig[f"{side}_knee"], ankle,
                              target, np.where(active, weight, 0.0), target_rotation)
    return rotations


def _pivot_on_toe(skeleton, rig: Rig, body: BodyMeasures, side: str, pose, translations: np.ndarray,
                  target: np.ndarray, target_rotation: np.ndarray, active: np.ndarray, run_id: np.ndarray,
                  landing: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """Once the heel rises (push off), the foot turns about the toe, not the ankle: from then on place the
    ankle so that the toe stays where it was when the heel left the ground."""
    ankle, toe = rig[f"{side}_ankle"], rig[f"{side}_toe"]
    if toe is not None and skeleton.parents[toe] == ankle:
        toe_offset = translations[:, toe]
    elif toe is None and skeleton.end_site_of(ankle) is not None:
        toe_offset = np.broadcast_to(skeleton.end_site_of(ankle), translations[:, ankle].shape)
    else:
        return target  # toe not directly on the ankle: keep the ankle pivot
    height = body.height(pose.positions[:, ankle])
    heel_up = active & (frames >= landing) & (height - height[landing] > HEEL_OFF * body.leg_length)
    if not heel_up.any():
        return target
    first_up = np.full(run_id.max() + 1, frames.size)
    np.minimum.at(first_up, run_id[heel_up], frames[heel_up])
    pivot = first_up[np.maximum(run_id, 0)]
    toe_rel = np.einsum("fij,fj->fi", target_rotation, toe_offset)
    on_toe = active & (frames >= pivot)
    pivot_frame = np.minimum(pivot, frames.size - 1)
    toe_spot = body.horizontal(target[pivot_frame] + toe_rel[pivot_frame])
    moved = toe_spot - body.horizontal(toe_rel) + (target - body.horizontal(target))
    return np.where(on_toe[:, None], moved, target)
