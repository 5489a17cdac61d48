"""Left-right mirroring, and the `--mirror-half` loop: a half gait cycle and its mirror.

A take that holds SS of one foot and the other foot's next SS (half a gait cycle, plus the
start of that stance) but not the first foot's next SS has no loop cycle of its own. Mirrored,
the half cycle of the left foot is a half cycle of the right one; laid after the real half so
that the mirrored support foot lands on the real one, the two make a whole cycle. The gait of
that loop is symmetric by construction (both steps are the same step), which is why it is a
fallback the caller asks for, never the default.

Mirroring swaps each left joint with its right twin (by name) and reflects every joint's
local rotation and translation through the skeleton's rest-pose symmetry plane (the plane
between the two hips): for a rest pose with every joint's frame aligned, as BVH rest poses
are, that is the whole body reflected through the world plane with the same normal.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from locomotion.core.kinematics import Pose, global_pose
from locomotion.core.ops import smoothstep
from locomotion.core.quat import continuous, slerp
from locomotion.core.skeleton import Motion, Skeleton
from locomotion.errors import CycleError
from locomotion.gait.contact import KeyTimeParams
from locomotion.gait.cycle import Cycle, GroundTransform, move_root, parent_transform
from locomotion.gait.keytimes import KeyTimes, detect_keytimes
from locomotion.gait.loop import MIN_BLEND, build_cycle, holdings, root_motion_joint
from locomotion.gait.rig import BodyMeasures, Rig, foot_positions, signed_angle, split_name


def twin_joints(skeleton: Skeleton) -> np.ndarray:
    """(J,) index of each joint's left-right twin (the joint itself on the midline); CycleError when a
    sided joint has no twin of the same name on the other side."""
    parsed = [split_name(name) for name in skeleton.names]
    lookup = {(side, word): k for k, (side, word) in enumerate(parsed) if side is not None}
    twins = np.arange(skeleton.joint_count)
    for k, (side, word) in enumerate(parsed):
        if side is None:
            continue
        other = lookup.get(("right" if side == "left" else "left", word))
        if other is None:
            missing = "right" if side == "left" else "left"
            raise CycleError(f"cannot mirror the skeleton: joint {skeleton.names[k]!r} has no {missing} twin")
        twins[k] = other
    return twins


def symmetry_normal(skeleton: Skeleton, rig: Rig, body: BodyMeasures) -> np.ndarray:
    """(3,) unit normal of the rest pose's left-right symmetry plane (from the hips' offsets); CycleError
    when that plane is not upright, so that a reflection through it would not be a mirror on the ground."""
    left, right = skeleton.offsets[rig["left_hip"]], skeleton.offsets[rig["right_hip"]]
    normal = np.asarray(left - right, dtype=float)
    length = np.linalg.norm(normal)
    if length < 1e-9:
        raise CycleError("cannot mirror the skeleton: its hips have the same rest offset")
    normal /= length
    if abs(float(normal @ body.up)) > 0.2:
        raise CycleError("cannot mirror the skeleton: its rest pose's left-right axis is not level")
    return normal


def mirror_pose(rotations: np.ndarray, translations: np.ndarray, twins: np.ndarray,
                normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Local rotations (F, J, 4) and translations (F, J, 3) with left and right swapped and reflected
    through the plane with `normal`: a rotation R becomes M R M (axis -M a, same angle)."""
    rot = rotations[:, twins].copy()
    vector = rot[..., :3]
    rot[..., :3] = 2.0 * (vector @ normal)[..., None] * normal - vector
    trans = translations[:, twins].copy()
    trans -= 2.0 * (trans @ normal)[..., None] * normal
    return rot, trans


def _planted(track: np.ndarray, frames: slice) -> np.ndarray:
    return track[frames].mean(axis=0)


def _half_cycles(keytimes: KeyTimes, min_window: int) -> list[tuple[str, int, int, int]]:
    """(foot, SS of a complete stance, the other foot's next SS, frames of that stance the clip holds)."""
    out = []
    landings = [(s.foot, s.ss) for s in keytimes.stances] + [(p.foot, p.ss) for p in keytimes.partial
                                                              if p.cut == "end"]
    for stance in keytimes.stances:
        later = [ss for foot, ss in landings if foot != stance.foot and ss > stance.ss]
        if later:
            other = min(later)
            held = keytimes.frames - other
            if held >= min_window:
                out.append((stance.foot, stance.ss, other, held))
    return sorted(out, key=lambda h: -h[3])


def mirrored_half_cycle(motion: Motion, keytimes: KeyTimes, rig: Rig, body: BodyMeasures, pose: Pose | None = None,
                        foot: str | None = None, params: KeyTimeParams = KeyTimeParams()) -> Cycle:
    """A loop from the clip's half cycle SS of one foot .. the other foot's next SS and its left-right mirror
    (see the module note); CycleError when the clip holds no half cycle with enough of the next stance."""
    pose = global_pose(motion) if pose is None else pose
    fps = motion.fps
    min_window = max(2, int(np.ceil(MIN_BLEND * fps - 1e-9)))
    halves = [h for h in _half_cycles(keytimes, min_window) if foot is None or h[0] == foot]
    if not halves:
        raise CycleError(f"the clip holds {holdings(keytimes)}; a mirrored half cycle needs SS of one foot and "
                         f"the other foot's next SS, with at least {MIN_BLEND:.2f} s of that stance")
    side, start, other_ss, held = halves[0]
    other_side = "right" if side == "left" else "left"
    half = other_ss - start
    stance = next(s for s in keytimes.stances if s.foot == side and s.ss == start)
    twins = twin_joints(motion.skeleton)
    normal = symmetry_normal(motion.skeleton, rig, body)
    rotations = continuous(np.array(motion.rotations), axis=0)
    translations = np.array(motion.translations)
    mirror_rot, mirror_trans = mirror_pose(rotations, translations, twins, normal)
    mirrored = Motion.from_pose(motion.skeleton, motion.frame_time, mirror_rot, mirror_trans)
    mirror_global = global_pose(mirrored)
    # Lay the mirror of `side`'s stance (now the other foot's) onto the real stance of the other foot.
    window = int(min(held, stance.es - stance.ss + 1, half))
    real_frames = slice(other_ss, other_ss + window)
    mirror_frames = slice(start, start + window)
    real_ankle, _ = (body.horizontal(t) for t in foot_positions(motion, pose, rig, other_side))
    mirror_ankle, _ = (body.horizontal(t) for t in foot_positions(mirrored, mirror_global, rig, other_side))
    # The mirrored half travels the way the real half does (its chord, pelvis SS to SS): a mirrored loop
    # cannot keep a turn, since the mirror of a half that turns left turns right.
    pelvis = rig["pelvis"]
    chord_real = body.horizontal(pose.positions[other_ss, pelvis] - pose.positions[start, pelvis])
    chord_mirror = body.horizontal(mirror_global.positions[other_ss, pelvis] - mirror_global.positions[start, pelvis])
    angle = float(signed_angle(chord_mirror, chord_real, body.up))
    rotation = Rotation.from_rotvec(angle * body.up)
    pivot = body.horizontal(mirror_global.positions[start, rig["pelvis"]])
    shift = _planted(real_ankle, real_frames) - pivot - rotation.apply(_planted(mirror_ankle, mirror_frames) - pivot)
    root = root_motion_joint(motion, rig)
    placed_rot, placed_trans = move_root(mirror_rot, mirror_trans, root, parent_transform(motion, root),
                                         GroundTransform(rotation, pivot, shift))
    # The real clip up to the other foot's SS, then a blend from its real poses into the mirrored ones.
    weight = smoothstep(np.arange(window) / max(window - 1, 1))
    blend_rot = slerp(rotations[real_frames], placed_rot[mirror_frames],
                      np.broadcast_to(weight[:, None], (window, rotations.shape[1])))
    real_trans = translations[real_frames]
    blend_trans = real_trans + (placed_trans[mirror_frames] - real_trans) * weight[:, None, None]
    joined_rot = continuous(np.concatenate([rotations[:other_ss], blend_rot, placed_rot[start + window:]]), axis=0)
    joined_trans = np.concatenate([translations[:other_ss], blend_trans, placed_trans[start + window:]])
    joined = Motion.from_pose(motion.skeleton, motion.frame_time, joined_rot, joined_trans,
                              name=f"{motion.name}_mirrored" if motion.name else "mirrored")
    joined_pose = global_pose(joined)
    joined_keys = detect_keytimes(joined, rig, body, params, joined_pose)
    starts = [k for k, s in enumerate(joined_keys.stances) if s.foot == side and abs(s.ss - start) <= 2]
    if not starts:
        raise CycleError(f"the mirrored half cycle lost the {side} stance at frame {start}")
    try:
        cycle = build_cycle(joined, joined_keys, rig, body, starts[0], foot=side, pose=joined_pose, params=params,
                            straight=True)
    except CycleError as error:
        raise CycleError(f"the half cycle and its mirror give no loop: {error}") from None
    reason = (f"mirrored half cycle: the clip holds {holdings(keytimes)}, not a whole gait cycle; the loop is the "
              f"{side} half cycle (frames {start}-{other_ss}, {half / fps:.2f} s) followed by its left-right mirror, "
              f"walking straight. "
              f"Warning: the gait becomes symmetric (the {side} and {other_side} steps are the same step)")
    return Cycle(cycle.motion, cycle.foot, cycle.start, cycle.end, cycle.keytimes, cycle.transform, cycle.root_joint,
                 cycle.stance_index, cycle.dtw_cost, cycle.stances, reason, cycle.blend_frames, True)
