"""Test clips made from the shared ones (never written into the repository): cuts, joins, standing starts."""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from locomotion.gait.cycle import GroundTransform, move_root, parent_transform
from locomotion.gait.loop import root_motion_joint
from locomotion.gait.rig import facing, signed_angle
from locomotion.core.kinematics import global_pose
from locomotion.core.ops import slice_motion, smoothstep
from locomotion.core.quat import continuous, slerp
from locomotion.gait.rig import find_rig, measure_body
from locomotion.core.skeleton import Motion


def cut(motion: Motion, start: int, stop: int) -> Motion:
    """Frames start..stop-1."""
    return slice_motion(motion, start, stop)


def _placed(motion: Motion, frame: int, onto: Motion, onto_frame: int) -> tuple[np.ndarray, np.ndarray, int]:
    """Local rotations and translations of `motion`, moved on the ground so that its pelvis at `frame` stands
    where `onto`'s pelvis is at `onto_frame`, facing the same way; and the root-motion joint."""
    rig = find_rig(motion.skeleton)
    pose, onto_pose = global_pose(motion), global_pose(onto)
    body = measure_body(onto, rig, onto_pose)
    angle = float(signed_angle(facing(pose, rig, body)[frame], facing(onto_pose, rig, body)[onto_frame], body.up))
    pivot = body.horizontal(pose.positions[frame, rig["pelvis"]])
    target = body.horizontal(onto_pose.positions[onto_frame, rig["pelvis"]])
    root = root_motion_joint(onto, rig)
    transform = GroundTransform(Rotation.from_rotvec(angle * body.up), pivot, target - pivot)
    rotations, translations = move_root(np.array(motion.rotations), np.array(motion.translations), root,
                                        parent_transform(motion, root), transform)
    return rotations, translations, root


def _blend(a_rot, a_trans, b_rot, b_trans) -> tuple[np.ndarray, np.ndarray]:
    """Frame-by-frame blend from pose a to pose b (smoothstep weights over the frames)."""
    count = a_rot.shape[0]
    weight = smoothstep(np.arange(count) / max(count - 1, 1))
    rot = slerp(a_rot, b_rot, np.broadcast_to(weight[:, None], a_rot.shape[:2]))
    return rot, a_trans + (b_trans - a_trans) * weight[:, None, None]


def join(first: Motion, cut_at: int, second: Motion, start_at: int, blend: float) -> tuple[Motion, int]:
    """`first` up to frame cut_at, then `second` from frame start_at on, moved to continue from it, with
    `blend` seconds of both cross-faded; and the frame of the join's middle in the result."""
    window = max(2, int(round(blend * first.fps)))
    rot_b, trans_b, _ = _placed(second, start_at, first, cut_at)
    rot_a, trans_a = np.array(first.rotations), np.array(first.translations)
    mixed_rot, mixed_trans = _blend(rot_a[cut_at:cut_at + window], trans_a[cut_at:cut_at + window],
                                    rot_b[start_at:start_at + window], trans_b[start_at:start_at + window])
    rotations = continuous(np.concatenate([rot_a[:cut_at], mixed_rot, rot_b[start_at + window:]]), axis=0)
    translations = np.concatenate([trans_a[:cut_at], mixed_trans, trans_b[start_at + window:]])
    joined = Motion.from_pose(first.skeleton, first.frame_time, rotations, translations, name="joined")
    return joined, cut_at + window // 2


def standing_start(walk: Motion, standing: Motion, hold: float, blend: float) -> tuple[Motion, int]:
    """`standing`'s first pose held for `hold` seconds where `walk` begins, then blended over `blend` seconds
    into the walk; and the frame where the walk is fully in."""
    held = max(1, int(round(hold * walk.fps)))
    window = max(2, int(round(blend * walk.fps)))
    rot_s, trans_s, _ = _placed(standing, 0, walk, 0)
    still_rot = np.repeat(rot_s[:1], held + window, axis=0)
    still_trans = np.repeat(trans_s[:1], held + window, axis=0)
    rot_w, trans_w = np.array(walk.rotations), np.array(walk.translations)
    mixed_rot, mixed_trans = _blend(still_rot[held:], still_trans[held:], rot_w[:window], trans_w[:window])
    rotations = continuous(np.concatenate([still_rot[:held], mixed_rot, rot_w[window:]]), axis=0)
    translations = np.concatenate([still_trans[:held], mixed_trans, trans_w[window:]])
    return Motion.from_pose(walk.skeleton, walk.frame_time, rotations, translations, name="standing_start"), \
        held + window


def turned(motion: Motion, degrees_per_second: float) -> Motion:
    """The walk bent into a steady turn: frame by frame, the root's ground velocity and heading are turned by
    an angle growing at `degrees_per_second` (a curved walk with the take's own steps)."""
    rig = find_rig(motion.skeleton)
    body = measure_body(motion, rig, global_pose(motion))
    root = root_motion_joint(motion, rig)
    parent = parent_transform(motion, root)
    rotations, translations = np.array(motion.rotations), np.array(motion.translations)
    parent_rot, parent_pos = parent
    world = parent_pos + translations[:, root] @ parent_rot.T
    angles = np.radians(degrees_per_second) * np.arange(motion.frame_count) / motion.fps
    turns = Rotation.from_rotvec(angles[:, None] * body.up)
    steps = np.diff(body.horizontal(world), axis=0, prepend=body.horizontal(world[:1]))
    bent = body.horizontal(world[:1]) + np.cumsum(turns.apply(steps), axis=0)
    bent[:, body.up_axis] = world[:, body.up_axis]
    out_rot, out_trans = rotations.copy(), translations.copy()
    for frame in range(motion.frame_count):
        # Turn the body about its own root, then put the root where the bent path has it.
        moved_rot, moved_trans = move_root(rotations[frame:frame + 1], translations[frame:frame + 1], root, parent,
                                           GroundTransform(turns[frame], world[frame], bent[frame] - world[frame]))
        out_rot[frame], out_trans[frame] = moved_rot[0], moved_trans[0]
    return Motion.from_pose(motion.skeleton, motion.frame_time, continuous(out_rot, axis=0), out_trans, name="turned")
