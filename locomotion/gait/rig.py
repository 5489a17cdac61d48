"""Rig roles (which joint is the left ankle, the chest, ...) and body measures.

Roles are found from joint names in any common naming style (Bandai-Namco, CMU,
Mixamo, Blender `.L`, `_l`, `L_`, camel case) and confirmed by topology: each limb is
a parent-child chain, the legs leave the pelvis and end lower than the hips.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from locomotion.core.kinematics import Pose, ancestors, end_site_positions, global_pose, joints_below
from locomotion.core.skeleton import Motion, Skeleton
from locomotion.errors import RigError

SIDES = ("left", "right")
LEG_ROLES = ("hip", "knee", "ankle", "toe")
ARM_ROLES = ("shoulder", "upper_arm", "forearm", "hand")
SINGLE_ROLES = ("pelvis", "neck", "head", "chest")
ALL_ROLES = (("pelvis",) + tuple(f"{s}_{r}" for s in SIDES for r in LEG_ROLES) + ("spine", "chest", "neck", "head")
             + tuple(f"{s}_{r}" for s in SIDES for r in ARM_ROLES))

_ROLE_WORDS = {
    "hip": {"upleg", "upperleg", "thigh", "hip", "femur", "uleg"},
    "knee": {"leg", "lowerleg", "knee", "shin", "calf", "lowleg", "loleg", "tibia", "crus", "lleg"},
    "ankle": {"foot", "ankle"},
    "toe": {"toe", "toes", "toebase", "ball", "toe0", "toe1", "toes0"},
    "shoulder": {"shoulder", "clavicle", "collar", "clav"},
    "upper_arm": {"arm", "upperarm", "uparm", "humerus", "uarm"},
    "forearm": {"forearm", "lowerarm", "elbow", "lowarm", "loarm", "farm"},
    "hand": {"hand", "wrist"},
    "pelvis": {"hips", "hip", "pelvis"},
    "neck": {"neck", "neck1"},
    "head": {"head"},
    "spine": {"spine", "chest", "torso", "abdomen", "back", "upperchest", "spine1", "spine2", "spine3", "chest1",
              "chest2", "lowerback", "upperback", "spine0", "waist"},
}
_LEFT = {"left", "l", "lft", "lt"}
_RIGHT = {"right", "r", "rgt", "rt"}
_IGNORED = {"mixamorig", "bip01", "bip", "joint", "jnt", "bone", "def", "b", "j", "ctrl", "sk"}


def split_name(name: str) -> tuple[str | None, str]:
    """Side ("left"/"right"/None) and body word of a joint name ("mixamorig:LeftUpLeg" -> left, "upleg")."""
    base = name.rsplit(":", 1)[-1]
    spaced = re.sub(r"(?<=[a-z0-9])(?=[A-Z])|(?<=[A-Z])(?=[A-Z][a-z])", " ", base)
    tokens = [t.lower() for t in re.split(r"[^A-Za-z0-9]+", spaced) if t]
    side = None
    words = []
    for token in tokens:
        if token in _LEFT and side is None:
            side = "left"
        elif token in _RIGHT and side is None:
            side = "right"
        elif token in _IGNORED:
            continue
        else:
            for prefix, prefix_side in (("left", "left"), ("right", "right")):
                if token.startswith(prefix) and len(token) > len(prefix) and side is None:
                    side, token = prefix_side, token[len(prefix):]
            words.append(token)
    word = "".join(words)
    word = re.sub(r"(?<=[a-z])0+$", "", word) if word not in _ROLE_WORDS["toe"] else word
    return side, word


def _matches(word: str, role: str) -> bool:
    return word in _ROLE_WORDS[role]


@dataclass(frozen=True)
class Rig:
    """Joint index of every role; `toe` may be None where the foot ends in an End Site.

    joints: role name ("pelvis", "left_ankle", ...) -> joint index (or None for a toe
    End Site); spine: indices from just above the pelvis up to (not including) the neck.
    """

    joints: dict[str, int | None]
    spine: tuple[int, ...]
    skeleton_names: tuple[str, ...] = field(repr=False, default=())

    def __getitem__(self, role: str) -> int | None:
        return self.joints[role]

    def names(self) -> dict:
        """Role -> joint name as in the file (lists for the spine, "<ankle> End Site" for a toe End Site)."""
        out: dict = {}
        for role in ALL_ROLES:
            if role == "spine":
                out[role] = [self.skeleton_names[j] for j in self.spine]
                continue
            index = self.joints.get(role)
            if index is None and role.endswith("_toe"):
                out[role] = f"{self.skeleton_names[self.joints[role.replace('toe', 'ankle')]]} End Site"
            else:
                out[role] = None if index is None else self.skeleton_names[index]
        return out

    def upper_body_pairs(self) -> list[tuple[int, int]]:
        """Parent-child pairs from the pelvis outward: spine chain to head, chest to each hand."""
        chain = [self.joints["pelvis"], *self.spine, self.joints["neck"], self.joints["head"]]
        chain = [j for k, j in enumerate(chain) if k == 0 or j != chain[k - 1]]
        pairs = list(zip(chain[:-1], chain[1:]))
        for side in SIDES:
            arm = [self.joints["chest"]] + [self.joints[f"{side}_{r}"] for r in ARM_ROLES]
            arm = [j for j in arm if j is not None]
            pairs.extend(zip(arm[:-1], arm[1:]))
        return pairs


def _given_or_above(skeleton: Skeleton, given: dict, role: str, below: int, side: str, parsed) -> int:
    """The joint of `{side}_{role}`: as given, else the nearest ancestor of `below` named so, else `below`'s
    parent."""
    joint = given.get(f"{side}_{role}")
    if joint is None:
        joint = _nearest_ancestor(skeleton, below, role, side, parsed)
        joint = int(skeleton.parents[below]) if joint is None else joint
    return joint


def _nearest_ancestor(skeleton: Skeleton, joint: int, role: str, side: str | None, parsed, limit: int = 3):
    for steps, candidate in enumerate(ancestors(skeleton, joint)):
        if steps >= limit:
            break
        candidate_side, word = parsed[candidate]
        if _matches(word, role) and (side is None or candidate_side == side):
            return candidate
    return None


def find_rig(skeleton: Skeleton, overrides: dict[str, str] | None = None) -> Rig:
    """Find every role from names and topology; `overrides` (role -> joint name) always win."""
    overrides = dict(overrides or {})
    unknown = set(overrides) - set(ALL_ROLES)
    if unknown:
        raise RigError(f"unknown role(s) {sorted(unknown)}; roles are {list(ALL_ROLES)}")
    given: dict[str, int] = {}
    for role, name in overrides.items():
        if role == "spine":
            continue
        if name not in skeleton.names:
            raise RigError(f"role {role!r} is mapped to {name!r}, which is not a joint of this skeleton")
        given[role] = skeleton.names.index(name)
    parsed = [split_name(n) for n in skeleton.names]
    joints: dict[str, int | None] = {}

    def candidates(role: str, side: str | None) -> list[int]:
        return [j for j, (s, w) in enumerate(parsed) if _matches(w, role) and s == side]

    def missing(role: str, seen: list[int]) -> RigError:
        shown = ", ".join(skeleton.names[j] for j in seen) or "none"
        return RigError(f"could not find the {role.replace('_', ' ')} joint (candidates seen: {shown}); "
                        f"name it with an explicit role mapping, e.g. {{\"{role}\": \"JointName\"}}")

    for side in SIDES:
        ankle = given.get(f"{side}_ankle")
        if ankle is None:
            found = candidates("ankle", side)
            if not found:
                raise missing(f"{side}_ankle", [j for j, (s, w) in enumerate(parsed) if _matches(w, "ankle")])
            ankle = min(found, key=lambda j: len(ancestors(skeleton, j)))
        knee = _given_or_above(skeleton, given, "knee", ankle, side, parsed)
        hip = _given_or_above(skeleton, given, "hip", knee, side, parsed)
        if hip < 0 or knee < 0 or parsed[hip][0] != side and f"{side}_hip" not in given:
            raise missing(f"{side}_hip", [j for j, (s, w) in enumerate(parsed) if _matches(w, "hip")])
        toe = given.get(f"{side}_toe")
        if toe is None:
            children = skeleton.children(ankle)
            named = [c for c in children if _matches(parsed[c][1], "toe")]
            toe = named[0] if named else (children[0] if children else None)
            if toe is None and skeleton.end_site_of(ankle) is None:
                raise missing(f"{side}_toe", [])
        joints.update({f"{side}_hip": hip, f"{side}_knee": knee, f"{side}_ankle": ankle, f"{side}_toe": toe})
        for upper, lower in ((hip, knee), (knee, ankle)):
            if upper not in ancestors(skeleton, lower):
                raise RigError(f"{skeleton.names[upper]} is not above {skeleton.names[lower]} in the hierarchy: "
                               f"the {side} leg is not a chain")

    pelvis = given.get("pelvis")
    if pelvis is None:
        left_up = set(ancestors(skeleton, joints["left_hip"]))
        pelvis = next((a for a in ancestors(skeleton, joints["right_hip"]) if a in left_up), None)
        if pelvis is None:
            raise RigError("the left and right legs share no ancestor: no pelvis")
    joints["pelvis"] = pelvis

    head = given.get("head")
    if head is None:
        found = [j for j in candidates("head", None) if pelvis in ancestors(skeleton, j)]
        if not found:
            raise missing("head", [j for j, (s, w) in enumerate(parsed) if "head" in w])
        head = min(found, key=lambda j: len(ancestors(skeleton, j)))
    joints["head"] = head

    for side in SIDES:
        hand = given.get(f"{side}_hand")
        if hand is None:
            found = [j for j in candidates("hand", side) if pelvis in ancestors(skeleton, j)]
            if not found:
                raise missing(f"{side}_hand", [j for j, (s, w) in enumerate(parsed) if _matches(w, "hand")])
            hand = min(found, key=lambda j: len(ancestors(skeleton, j)))
        forearm = _given_or_above(skeleton, given, "forearm", hand, side, parsed)
        upper_arm = _given_or_above(skeleton, given, "upper_arm", forearm, side, parsed)
        shoulder = given.get(f"{side}_shoulder")
        if shoulder is None:
            shoulder = _nearest_ancestor(skeleton, upper_arm, "shoulder", side, parsed, limit=2)
            parent = int(skeleton.parents[upper_arm])
            if shoulder is None and parent >= 0 and parsed[parent][0] == side:
                shoulder = parent
        joints.update({f"{side}_shoulder": shoulder, f"{side}_upper_arm": upper_arm,
                       f"{side}_forearm": forearm, f"{side}_hand": hand})

    spine_path = list(reversed(ancestors(skeleton, head)))
    if pelvis not in spine_path:
        raise RigError(f"the head {skeleton.names[head]} is not above the pelvis {skeleton.names[pelvis]}")
    spine_path = spine_path[spine_path.index(pelvis) + 1:]
    neck = given.get("neck")
    if neck is None:
        named = [j for j in spine_path if _matches(parsed[j][1], "neck")]
        neck = named[0] if named else (spine_path[-1] if spine_path else pelvis)
    joints["neck"] = neck
    if "spine" in overrides:
        spine = tuple(skeleton.names.index(n) for n in overrides["spine"])
    else:
        spine = tuple(spine_path[:spine_path.index(neck)] if neck in spine_path else spine_path)
    chest = given.get("chest")
    if chest is None:
        arm_roots = [joints[f"{s}_shoulder"] or joints[f"{s}_upper_arm"] for s in SIDES]
        left_up = ancestors(skeleton, arm_roots[0])
        chest = next((a for a in ancestors(skeleton, arm_roots[1]) if a in left_up), spine[-1] if spine else neck)
    joints["chest"] = chest
    return Rig(joints, spine, skeleton.names)


@dataclass(frozen=True)
class BodyMeasures:
    """Where up is, where the ground is and how big the body is.

    up_axis: 0/1/2 for x/y/z; up_sign: +1 or -1; ground: height of the ground along
    the signed up axis; leg_length: hip-knee-ankle bone length; forward: (3,) unit
    ground-plane direction of travel (or facing, for in-place clips).
    """

    up_axis: int
    up_sign: float
    ground: float
    leg_length: float
    forward: np.ndarray
    units: str
    metres_per_unit: float

    @property
    def up(self) -> np.ndarray:
        vector = np.zeros(3)
        vector[self.up_axis] = self.up_sign
        return vector

    @property
    def ground_axes(self) -> tuple[int, int]:
        """The two horizontal axes in x, y, z order."""
        axes = [a for a in range(3) if a != self.up_axis]
        return axes[0], axes[1]

    def height(self, positions: np.ndarray) -> np.ndarray:
        """Height above the ground of (..., 3) positions."""
        return positions[..., self.up_axis] * self.up_sign - self.ground

    def horizontal(self, positions: np.ndarray) -> np.ndarray:
        """(..., 3) positions with the up component removed."""
        out = np.array(positions, dtype=np.float64, copy=True)
        out[..., self.up_axis] = 0.0
        return out


_UNIT_RANGES = (("m", 0.3, 2.0, 1.0), ("feet", 2.0, 5.0, 0.3048), ("cmu", 8.0, 22.0, 0.056444),
                ("inches", 22.0, 50.0, 0.0254), ("cm", 50.0, 200.0, 0.01), ("mm", 300.0, 2000.0, 0.001))


def guess_units(leg_length: float) -> tuple[str, float]:
    """Units guess from an adult leg (hip to ankle about 0.85 m): name and metres per unit."""
    for name, low, high, scale in _UNIT_RANGES:
        if low <= leg_length < high:
            return name, scale
    return "unknown", float("nan")


def foot_positions(motion: Motion, pose: Pose, rig: Rig, side: str) -> tuple[np.ndarray, np.ndarray]:
    """Global ankle and toe positions of one foot, each (F, 3); the End Site stands in for a missing toe."""
    ankle = rig[f"{side}_ankle"]
    toe = rig[f"{side}_toe"]
    toe_positions = pose.positions[:, toe] if toe is not None else end_site_positions(motion, pose, ankle)
    return pose.positions[:, ankle], toe_positions


def measure_body(motion: Motion, rig: Rig, pose: Pose | None = None) -> BodyMeasures:
    """Up axis, ground height, leg length, direction of travel and a units guess."""
    if motion.frame_count == 0:
        raise RigError("the clip has no frames: nothing to measure the body on")
    pose = global_pose(motion) if pose is None else pose
    positions = pose.positions
    feet = np.stack([p for side in SIDES for p in foot_positions(motion, pose, rig, side)], axis=1)
    head_above_feet = positions[0, rig["head"]] - feet[0].mean(axis=0)
    up_axis = int(np.argmax(np.abs(head_above_feet)))
    up_sign = 1.0 if head_above_feet[up_axis] >= 0 else -1.0
    ground = float((feet[..., up_axis] * up_sign).min())
    lengths = []
    for side in SIDES:
        hip, knee, ankle = (positions[0, rig[f"{side}_{r}"]] for r in ("hip", "knee", "ankle"))
        lengths.append(np.linalg.norm(knee - hip) + np.linalg.norm(ankle - knee))
    leg_length = float(np.mean(lengths))
    if not leg_length > 0:
        raise RigError("the legs have zero length in the first frame")
    if motion.skeleton.parents[rig["left_hip"]] < 0 or np.allclose(positions[0, rig["left_hip"]],
                                                                   positions[0, rig["right_hip"]]):
        raise RigError("the left and right hips coincide: cannot tell which way the body faces")
    travel = positions[-1, rig["pelvis"]] - positions[0, rig["pelvis"]]
    travel[up_axis] = 0.0
    if np.linalg.norm(travel) < 0.1 * leg_length:
        left = positions[:, rig["left_hip"]] - positions[:, rig["right_hip"]]
        up = np.zeros(3)
        up[up_axis] = up_sign
        travel = np.cross(left.mean(axis=0), up)
        travel[up_axis] = 0.0
    forward = travel / max(np.linalg.norm(travel), 1e-12)
    units, scale = guess_units(leg_length)
    return BodyMeasures(up_axis, up_sign, ground, leg_length, forward, units, scale)


def facing(pose: Pose, rig: Rig, body: BodyMeasures) -> np.ndarray:
    """(F, 3) unit ground-plane facing direction of the pelvis (from the hips' left-right axis)."""
    left = pose.positions[:, rig["left_hip"]] - pose.positions[:, rig["right_hip"]]
    forward = np.cross(left, body.up)
    forward[:, body.up_axis] = 0.0
    return forward / np.maximum(np.linalg.norm(forward, axis=1, keepdims=True), 1e-12)


def signed_angle(a: np.ndarray, b: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Signed angle from ground vectors a to b about `up`, radians (broadcasting over leading axes)."""
    return np.arctan2(np.cross(a, b) @ up, np.sum(a * b, axis=-1))


def role_names(rig: Rig) -> dict[int, str]:
    """Joint index -> role name, spine joints numbered from the pelvis up and from the neck down."""
    roles = {}
    for role, joint in rig.joints.items():
        if joint is not None:
            roles.setdefault(joint, role)
    count = len(rig.spine)
    for k, joint in enumerate(rig.spine):
        roles.setdefault(joint, f"spine{k}" if k < count - 1 else "spine_top")
    return roles


def leg_joints(rig: Rig, skeleton: Skeleton, side: str | None = None) -> list[int]:
    """The hip of one side (None: of both) and every joint below it, ascending."""
    hips = [rig[f"{s}_hip"] for s in (SIDES if side is None else (side,))]
    return sorted({int(j) for hip in hips for j in joints_below(skeleton, hip)})


def upper_pairs(rig: Rig, skeleton: Skeleton) -> list[tuple[int, int]]:
    """rig.upper_body_pairs() without any pair whose child is a leg joint (parents first)."""
    legs = set(leg_joints(rig, skeleton))
    return [(p, c) for p, c in rig.upper_body_pairs() if c not in legs and p not in legs and p != c]


