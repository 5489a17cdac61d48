"""Seamless loop cycles (paper III-2).

A cycle spans SS of stance i to SS of the next stance of the same foot. Stance i and
stance i+1 are aligned by dynamic time warping over root-relative joint positions;
the start of the cycle is replaced by a blend that begins on stance i+1's poses
(moved back by one cycle's root displacement and heading change) and ends on stance
i's, so that copies laid end to end have no seam.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.spatial.distance import cdist
from scipy.spatial.transform import Rotation

from .ik import solve_leg
from .keytimes import KeyTimeParams, KeyTimes, Stance, foot_signals
from .kinematics import Pose, end_site_positions, forward_kinematics, global_pose
from .metrics import planted_speeds, track_planted_speeds
from .ops import sample_track, smoothstep
from .quat import continuous, multiply, slerp
from .rig import SIDES, BodyMeasures, Rig, foot_positions
from .skeleton import POSITION_CHANNELS, Motion, quat_to_euler


class CycleError(ValueError):
    """No loop cycle can be built from this clip's stances."""


@dataclass(frozen=True)
class KeyTime:
    """A key time of the cycle: kind "SS"/"MS"/"ES", foot, frame relative to the cycle start."""

    kind: str
    foot: str
    frame: int

    @property
    def label(self) -> str:
        return f"{self.kind}_{self.foot[0].upper()}"


@dataclass(frozen=True)
class GroundTransform:
    """A rotation about the up axis through `pivot`, then a translation: x -> R (x - pivot) + pivot + shift."""

    rotation: Rotation
    pivot: np.ndarray
    shift: np.ndarray

    def inverse(self) -> "GroundTransform":
        inverse = self.rotation.inv()
        # x = R (y - p) + p + s  =>  y = R^-1 (x - p - s) + p
        return GroundTransform(inverse, self.pivot + self.shift, -self.shift)

    def then(self, other: "GroundTransform") -> "GroundTransform":
        """This transform followed by `other`, as a rotation about this pivot plus a shift."""
        rotation = other.rotation * self.rotation
        origin = self.apply(self.pivot[None])[0]
        moved = other.apply(origin[None])[0]
        return GroundTransform(rotation, self.pivot, moved - self.pivot)

    def apply(self, points: np.ndarray) -> np.ndarray:
        return self.rotation.apply(points - self.pivot) + self.pivot + self.shift


@dataclass(frozen=True)
class Cycle:
    """A loop cycle: `motion` holds N frames; frame N would be frame 0 moved by `transform`.

    start/end: the clip frames [start, end) it was cut from; keytimes: its ordered key
    times; transform: the root displacement and heading change of one cycle.
    """

    motion: Motion
    foot: str
    start: int
    end: int
    keytimes: list[KeyTime]
    transform: GroundTransform
    root_joint: int
    stance_index: int
    dtw_cost: float = 0.0
    stances: list[Stance] = field(default_factory=list)

    @property
    def frames(self) -> int:
        return self.motion.frame_count

    @property
    def displacement(self) -> np.ndarray:
        return self.transform.shift

    @property
    def heading_change(self) -> float:
        """Heading change per cycle, radians about the up axis."""
        return float(np.linalg.norm(self.transform.rotation.as_rotvec()))

    def to_dict(self) -> dict:
        return {"foot": self.foot, "start": self.start, "end": self.end, "frames": self.frames,
                "stance_index": self.stance_index,
                "keytimes": [{"kind": k.kind, "foot": k.foot, "frame": k.frame} for k in self.keytimes],
                "displacement": [round(float(v), 6) for v in self.displacement],
                "heading_change_degrees": round(float(np.degrees(self.heading_change)), 4)}


def root_motion_joint(motion: Motion, rig: Rig) -> int:
    """The highest joint above (or at) the pelvis whose transform changes over the clip."""
    chain = []
    joint = rig["pelvis"]
    while joint >= 0:
        chain.append(joint)
        joint = int(motion.skeleton.parents[joint])
    for joint in reversed(chain):
        start = motion.skeleton.channel_starts[joint]
        stop = motion.skeleton.channel_starts[joint + 1]
        if stop > start and np.ptp(motion.channels[:, start:stop], axis=0).max() > 1e-9:
            return joint
    return rig["pelvis"]


def facing(pose: Pose, rig: Rig, body: BodyMeasures) -> np.ndarray:
    """(F, 3) unit ground-plane facing direction of the pelvis (from the hips' left-right axis)."""
    left = pose.positions[:, rig["left_hip"]] - pose.positions[:, rig["right_hip"]]
    forward = np.cross(left, body.up)
    forward[:, body.up_axis] = 0.0
    return forward / np.maximum(np.linalg.norm(forward, axis=1, keepdims=True), 1e-12)


def signed_angle(a: np.ndarray, b: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Signed angle from ground vectors a to b about `up`, radians (broadcasting over leading axes)."""
    return np.arctan2(np.cross(a, b) @ up, np.sum(a * b, axis=-1))


def ground_transform(motion: Motion, pose: Pose, rig: Rig, body: BodyMeasures, first: Stance,
                     second: Stance) -> GroundTransform:
    """The ground-plane motion of one cycle: the pelvis heading change from SS of `first` to SS of `second`,
    and the shift that lays the planted foot of `first` onto the planted foot of `second` (so a blend
    between the two stances does not slide the support foot)."""
    ankle, toe = (body.horizontal(track) for track in foot_positions(motion, pose, rig, first.foot))

    def planted(track: np.ndarray, stance: Stance) -> np.ndarray:
        return track[stance.ff:max(stance.ho, stance.ff + 1)].mean(axis=0)

    # Heading from the planted foot itself, so the whole foot (heel and toe) lands on its twin.
    angle = float(signed_angle(planted(toe, first) - planted(ankle, first),
                               planted(toe, second) - planted(ankle, second), body.up))
    rotation = Rotation.from_rotvec(angle * body.up)
    pivot = body.horizontal(pose.positions[first.ss, rig["pelvis"]])
    shift = planted(ankle, second) - pivot - rotation.apply(planted(ankle, first) - pivot)
    return GroundTransform(rotation, pivot, shift)


def parent_transform(motion: Motion, joint: int) -> tuple[np.ndarray, np.ndarray]:
    """Global rotation matrix (3, 3) and position (3,) of the joint's parent in frame 0 (identity for a root)."""
    parent = int(motion.skeleton.parents[joint])
    if parent < 0:
        return np.eye(3), np.zeros(3)
    # Only the parent's chain, and only frame 0: the same values as a whole-body pass.
    pose = forward_kinematics(motion.skeleton, motion.rotations[:1], motion.translations[:1], joints=[parent])
    return pose.rotations[0, parent], pose.positions[0, parent]


def move_root(rotations: np.ndarray, translations: np.ndarray, joint: int, parent: tuple[np.ndarray, np.ndarray],
              transform: GroundTransform) -> tuple[np.ndarray, np.ndarray]:
    """Apply a ground transform to the whole body through the root-motion joint's local channels.

    rotations (F, J, 4) and translations (F, J, 3) are local; the joint's static parent
    transform `parent` (rotation matrix, position) is taken into account.
    """
    parent_rot, parent_pos = parent
    rotations = rotations.copy()
    translations = translations.copy()
    global_pos = parent_pos + translations[:, joint] @ parent_rot.T
    moved = transform.apply(global_pos)
    translations[:, joint] = (moved - parent_pos) @ parent_rot
    conjugated = Rotation.from_matrix(parent_rot.T @ transform.rotation.as_matrix() @ parent_rot)
    rotations[:, joint] = multiply(np.broadcast_to(conjugated.as_quat(), rotations[:, joint].shape),
                                   rotations[:, joint])
    return rotations, translations


def dtw_path(cost: np.ndarray) -> tuple[np.ndarray, float]:
    """Dynamic time warping over an (A, B) cost matrix: for each row, the mean matched column; mean path cost.

    The accumulated cost is filled one anti-diagonal at a time, so the Python loop runs A + B times.
    """
    rows, cols = cost.shape
    # Skewed layout: skew[d, i] is total[i, d - i], so each anti-diagonal and both of its predecessors
    # are contiguous slices (no fancy indexing in the loop).
    skew = np.full((rows + cols + 1, rows + 1), np.inf)
    skew[0, 0] = 0.0
    flat = cost.ravel()
    for diagonal in range(2, rows + cols + 1):
        lo, hi = max(1, diagonal - cols), min(rows, diagonal - 1)
        # cost[i - 1, j - 1] with j = diagonal - i, for i = lo..hi: a strided slice of the flat matrix.
        first = (lo - 1) * cols + (diagonal - lo - 1)
        local = flat[first:first + (hi - lo) * (cols - 1) + 1:cols - 1] if hi > lo else flat[first:first + 1]
        best = np.minimum(np.minimum(skew[diagonal - 2, lo - 1:hi], skew[diagonal - 1, lo - 1:hi]),
                          skew[diagonal - 1, lo:hi + 1])
        skew[diagonal, lo:hi + 1] = local + best
    table = skew.tolist()  # the walk back is scalar work: plain floats are several times faster
    i, j = rows, cols
    matched: list[list[int]] = [[] for _ in range(rows)]
    steps = 0
    while i > 0 and j > 0:
        matched[i - 1].append(j - 1)
        steps += 1
        d = i + j
        diagonal, up, left = table[d - 2][i - 1], table[d - 1][i - 1], table[d - 1][i]
        if diagonal <= up and diagonal <= left:
            i, j = i - 1, j - 1
        elif up <= left:
            i -= 1
        else:
            j -= 1
    # Column indices are small integers: their float sum is exact, so this equals np.mean.
    mapping = np.array([sum(m) / len(m) if m else 0.0 for m in matched])
    return mapping, float(skew[rows + cols, rows] / max(steps, 1))


def _events(stances: list[Stance], start: int, end: int) -> list[KeyTime]:
    """Key times in [start, end), completed by events one period later where missing."""
    period = end - start
    events: dict[tuple[str, str], int] = {}
    all_events = [((kind, s.foot), frame) for s in stances for kind, frame in (("SS", s.ss), ("MS", s.ms), ("ES", s.es))]
    for key, frame in all_events:
        if start <= frame < end:
            events.setdefault(key, frame - start)
    for key, frame in all_events:
        if key not in events and end <= frame < end + period:
            events[key] = frame - end
        elif key not in events and start - period <= frame < start:
            events[key] = frame - start + period
    ordered = sorted(events.items(), key=lambda item: (item[1], item[0][0] != "SS"))
    return [KeyTime(kind, foot, frame) for (kind, foot), frame in ordered]


def _root_relative(pose: Pose, pelvis: int) -> np.ndarray:
    return (pose.positions - pose.positions[:, pelvis:pelvis + 1]).reshape(pose.positions.shape[0], -1)


def candidate_cycles(keytimes: KeyTimes) -> list[tuple[int, Stance, Stance]]:
    """(index in keytimes.stances, stance i, stance i+1) for consecutive stances of one foot."""
    out = []
    for foot in SIDES:
        indexed = [(k, s) for k, s in enumerate(keytimes.stances) if s.foot == foot]
        out.extend((k, a, b) for (k, a), (_, b) in zip(indexed[:-1], indexed[1:]))
    return sorted(out, key=lambda c: c[1].ss)


def build_cycle(motion: Motion, keytimes: KeyTimes, rig: Rig, body: BodyMeasures, start_stance: int | None = None,
                foot: str | None = None, pose: Pose | None = None, params: KeyTimeParams = KeyTimeParams(),
                shortlist: int = 3) -> Cycle:
    """The loop cycle starting at stance `start_stance` (index into keytimes.stances), or else the best of the
    `shortlist` most regular ones (lowest DTW cost, typical period, complete key times, least loop skate)."""
    pose = global_pose(motion) if pose is None else pose
    candidates = candidate_cycles(keytimes)
    if foot is not None:
        candidates = [c for c in candidates if c[1].foot == foot]
    if not candidates:
        counts = {side: len(keytimes.of_foot(side)) for side in SIDES}
        extra = f" ({keytimes.reason})" if keytimes.reason else ""
        raise CycleError(f"found {counts['left']} left and {counts['right']} right stance"
                         f"{'s' if counts['right'] != 1 else ''}; a loop cycle needs two complete stances of "
                         f"the same foot{' (' + foot + ')' if foot else ''}{extra}")
    if start_stance is not None:
        chosen = [c for c in candidates if c[0] == start_stance]
        if not chosen:
            valid = ", ".join(str(c[0]) for c in candidates)
            raise CycleError(f"stance {start_stance} cannot start a cycle: it needs a later stance of the same "
                             f"foot; stances that can: {valid}")
        candidates = chosen
    relative = _root_relative(pose, rig["pelvis"])
    speeds, planted = planted_speeds(motion, rig, body, pose, params, keytimes.signals)
    clip_skate = max(float(speeds[planted].mean()) if planted.any() else 0.0, 1e-9)
    periods = np.array([b.ss - a.ss for _, a, b in candidates], dtype=float)
    typical = float(np.median(periods))
    scored = []
    for (index, first, second), period in zip(candidates, periods):
        window = int(min(first.es - first.ss, second.es - second.ss, period))
        a = relative[first.ss:first.ss + window]
        b = relative[second.ss:second.ss + window]
        cost = np.sqrt(cdist(a, b, "sqeuclidean") / relative.shape[1] * 3)
        mapping, path_cost = dtw_path(cost)
        events = _events(keytimes.stances, first.ss, second.ss)
        missing = 6 - len(events)
        score = path_cost / body.leg_length + abs(period - typical) / typical + 0.5 * max(missing, 0)
        scored.append((score, index, first, second, window, mapping, path_cost, events))
    scored.sort(key=lambda entry: entry[0])
    root = root_motion_joint(motion, rig)
    parent = parent_transform(motion, root)
    rotations = continuous(np.array(motion.rotations), axis=0)
    translations = np.array(motion.translations)
    signals = keytimes.signals or {side: foot_signals(foot_positions(motion, pose, rig, side), body, motion.fps,
                                                      params) for side in SIDES}
    best, best_total = None, np.inf
    # The most regular candidates are built for real; the loop's own foot skate decides between them,
    # since a blend of two irregular stances can skate more than either. Candidates stay local poses
    # (quaternions) until one is chosen: only the winner goes through Euler channels.
    for entry in scored[:max(1, shortlist)]:
        score, index, first, second, window, mapping, path_cost, events = entry
        cycle_rot, cycle_trans, transform = _cycle_pose(motion, pose, rig, body, signals, params, rotations,
                                                        translations, root, parent, first, second, window, mapping)
        total = score
        if len(scored) > 1 and shortlist > 1:
            loop_skate = _loop_skate(motion, cycle_rot, cycle_trans, transform, rig, body, params) / clip_skate
            total += 2.0 * max(loop_skate - 0.9, 0.0)
        if total < best_total:
            best, best_total = (entry, cycle_rot, cycle_trans, transform), total
    (_, index, first, second, _, _, path_cost, events), cycle_rot, cycle_trans, transform = best
    return _make_cycle(motion, keytimes, cycle_rot, cycle_trans, transform, root, index, first, second, path_cost,
                       events)


def _cycle_pose(motion: Motion, pose: Pose, rig: Rig, body: BodyMeasures, signals: dict, params: KeyTimeParams,
                rotations: np.ndarray, translations: np.ndarray, root: int, parent, first: Stance, second: Stance,
                window: int, mapping: np.ndarray) -> tuple[np.ndarray, np.ndarray, GroundTransform]:
    """Local rotations (N, J, 4) and translations (N, J, 3) of the cycle SS_i..SS_i+1 whose first `window`
    frames are the blend from stance i+1 to stance i, and the cycle's ground transform."""
    start, end = first.ss, second.ss
    transform = ground_transform(motion, pose, rig, body, first, second)
    cycle_rot = rotations[start:end].copy()
    cycle_trans = translations[start:end].copy()
    if window >= 2:
        later_rot, later_trans = sample_track(rotations, translations, second.ss + mapping)
        later_rot, later_trans = move_root(later_rot, later_trans, root, parent, transform.inverse())
        ramp = np.arange(window) / (window - 1)
        weight = smoothstep(ramp)
        cycle_rot[:window] = slerp(later_rot, cycle_rot[:window], np.broadcast_to(weight[:, None], (window, rotations.shape[1])))
        cycle_trans[:window] = later_trans + (cycle_trans[:window] - later_trans) * weight[:, None, None]
        cycle_rot = _lock_blended_feet(motion, pose, rig, signals, cycle_rot, cycle_trans, start, window, params)
    return cycle_rot, cycle_trans, transform


def _loop_skate(motion: Motion, rotations: np.ndarray, translations: np.ndarray, transform: GroundTransform,
                rig: Rig, body: BodyMeasures, params: KeyTimeParams) -> float:
    """Foot skate of two copies of a cycle laid end to end (as `foot_skate(repeat(cycle, 2))`), from its local
    pose: forward kinematics of the feet alone, the second copy moved by the ground transform."""
    skeleton = motion.skeleton
    feet = [rig[f"{side}_{role}"] for side in SIDES for role in ("ankle", "toe") if rig[f"{side}_{role}"] is not None]
    pose = forward_kinematics(skeleton, rotations, translations, joints=feet)
    tracks = {}
    for side in SIDES:
        ankle = rig[f"{side}_ankle"]
        toe = rig[f"{side}_toe"]
        ankle_track = pose.positions[:, ankle]
        toe_track = pose.positions[:, toe] if toe is not None else end_site_positions(motion, pose, ankle)
        tracks[side] = tuple(np.concatenate([track, transform.apply(track)]) for track in (ankle_track, toe_track))
    speeds, planted = track_planted_speeds(tracks, body, motion.fps, params)
    return float(speeds[planted].mean()) if planted.any() else 0.0


def _make_cycle(motion: Motion, keytimes: KeyTimes, cycle_rot: np.ndarray, cycle_trans: np.ndarray,
                transform: GroundTransform, root: int, index: int, first: Stance, second: Stance, path_cost: float,
                events: list[KeyTime]) -> Cycle:
    """The Cycle of a chosen candidate, its local pose turned into the skeleton's channels."""
    start, end = first.ss, second.ss
    cycle_motion = Motion.from_pose(motion.skeleton, motion.frame_time, cycle_rot, cycle_trans,
                                    name=f"{motion.name}_cycle" if motion.name else "cycle")
    relative_stances = [Stance(s.foot, s.ss - start, s.ff - start, s.ms - start, s.ho - start, s.es - start, s.strike)
                        for s in keytimes.stances if s.es > start and s.ss < end]
    return Cycle(cycle_motion, first.foot, start, end, events, transform, root, index, path_cost, relative_stances)


def _lock_blended_feet(motion: Motion, pose: Pose, rig: Rig, signals: dict, rotations: np.ndarray,
                       translations: np.ndarray, start: int, window: int, params: KeyTimeParams) -> np.ndarray:
    """Keep planted feet where stance i has them during the blend, so blending two poses does not slide them."""
    frames = np.arange(start, start + rotations.shape[0])
    ramp_in = max(2, int(round(params.min_run * motion.fps)) + 1)
    ramp = np.clip(np.arange(frames.size) / ramp_in, 0.0, 1.0) * (np.arange(frames.size) < window)
    for side in SIDES:
        contact = (signals[side].ankle_planted | signals[side].toe_planted)[frames].astype(float)
        weight = np.minimum(gaussian_filter1d(contact, max(1.0, 0.02 * motion.fps)), contact) * ramp
        ankle = rig[f"{side}_ankle"]
        rotations = solve_leg(motion.skeleton, rotations, translations, rig[f"{side}_hip"], rig[f"{side}_knee"],
                              ankle, pose.positions[frames, ankle], weight, pose.rotations[frames, ankle])
    return rotations


def repeat(cycle: Cycle, count: int) -> Motion:
    """`count` copies of the cycle laid end to end, each continuing from where the last one ended."""
    if count < 1:
        raise ValueError(f"repeat count must be at least 1, got {count}")
    motion = cycle.motion
    root = cycle.root_joint
    parent = parent_transform(motion, root)
    if count > 1 and _copies_continue(motion, root):
        # Only the root-motion joint changes from copy to copy; every other joint's Euler curves run on
        # from one copy into the next, so they are the cycle's own channels again.
        rotations, translations = _laid_end_to_end(cycle, motion.rotations[:, root:root + 1],
                                                   motion.translations[:, root:root + 1], 0, parent, count)
        return _with_joint_pose(motion, np.tile(motion.channels, (count, 1)), root, rotations[:, 0],
                                translations[:, 0])
    rotations, translations = _laid_end_to_end(cycle, motion.rotations, motion.translations, root, parent, count)
    return Motion.from_pose(motion.skeleton, motion.frame_time, rotations, translations, name=motion.name)


def _laid_end_to_end(cycle: Cycle, rotations: np.ndarray, translations: np.ndarray, joint: int, parent,
                     count: int) -> tuple[np.ndarray, np.ndarray]:
    """Local rotations and translations of `count` copies, each moved by one more cycle transform."""
    rotations, translations = np.array(rotations), np.array(translations)
    identity = GroundTransform(Rotation.identity(), cycle.transform.pivot, np.zeros(3))
    parts_rot, parts_trans = [], []
    step = identity
    for _ in range(count):
        rot, trans = move_root(rotations, translations, joint, parent, step)
        parts_rot.append(rot)
        parts_trans.append(trans)
        step = step.then(cycle.transform)
    return np.concatenate(parts_rot), np.concatenate(parts_trans)


def _copies_continue(motion: Motion, root: int, tolerance: float = 1e-6) -> bool:
    """Whether converting copies of the cycle to Euler angles (as Motion.from_pose does over the whole
    repeat) gives every joint but `root` the cycle's own channels again: they are already in that
    form, and the first frame of the next copy continues onto the same values (no 360-degree or
    alternative-solution jump at the seam)."""
    skeleton = motion.skeleton
    if motion.frame_count < 1:
        return False
    rotations = motion.rotations
    for order, joints, columns in skeleton.rotation_groups:
        keep = joints != root
        if not keep.any():
            continue
        joints, columns = joints[keep], columns[keep]
        quaternions = np.concatenate([rotations[:, joints], rotations[:1, joints]])
        angles = quat_to_euler(order, quaternions)
        own = motion.channels[:, columns]
        if not (np.abs(angles[:-1] - own).max() < tolerance and np.abs(angles[-1] - own[0]).max() < tolerance):
            return False
    return True


def _with_joint_pose(motion: Motion, channels: np.ndarray, joint: int, rotations: np.ndarray,
                     translations: np.ndarray) -> Motion:
    """A motion with `channels`, the channels of `joint` replaced by local rotations (F, 4) and translations (F, 3)."""
    skeleton = motion.skeleton
    start = int(skeleton.channel_starts[joint])
    names = skeleton.channels[joint]
    order = skeleton.rotation_order(joint)
    if order:
        angles = quat_to_euler(order, rotations)
        for k, axis in enumerate(order):
            channels[:, start + names.index(axis + "rotation")] = angles[:, k]
    for axis, channel in enumerate(POSITION_CHANNELS):
        if channel in names:
            channels[:, start + names.index(channel)] = translations[:, axis]
    return Motion(skeleton, motion.frame_time, channels, name=motion.name)


def repeated_pose(cycle: Cycle, pose: Pose, count: int) -> Pose:
    """The global pose of `repeat(cycle, count)` from the cycle's own pose (F, J, ...): each copy is the
    last moved by the cycle's ground transform (the root-motion joint and everything below it)."""
    skeleton = cycle.motion.skeleton
    moving = np.array([cycle.root_joint in _chain(skeleton, j) for j in range(skeleton.joint_count)])
    positions, rotations = [pose.positions], [pose.rotations]
    step = cycle.transform
    for _ in range(1, count):
        moved_pos = pose.positions.copy()
        moved_rot = pose.rotations.copy()
        moved_pos[:, moving] = step.apply(pose.positions[:, moving].reshape(-1, 3)).reshape(-1, int(moving.sum()), 3)
        moved_rot[:, moving] = step.rotation.as_matrix() @ pose.rotations[:, moving]
        positions.append(moved_pos)
        rotations.append(moved_rot)
        step = step.then(cycle.transform)
    return Pose(np.concatenate(positions), np.concatenate(rotations))


def _chain(skeleton, joint: int) -> list[int]:
    """The joint and its ancestors."""
    out = []
    while joint >= 0:
        out.append(joint)
        joint = int(skeleton.parents[joint])
    return out
