"""Rig roles in every naming style, body measures on Y-up and Z-up skeletons in several units,
and BVH round trips of those synthetic skeletons."""
from __future__ import annotations

import numpy as np
import pytest

from locomotion import Motion, Skeleton, read_bvh, write_bvh
from locomotion.core.kinematics import global_pose
from locomotion.errors import RigError
from locomotion.gait.rig import find_rig, foot_positions, measure_body, split_name

ROLE_ORDER = ("pelvis", "spine", "chest", "neck", "head",
              "left_shoulder", "left_upper_arm", "left_forearm", "left_hand",
              "right_shoulder", "right_upper_arm", "right_forearm", "right_hand",
              "left_hip", "left_knee", "left_ankle", "left_toe",
              "right_hip", "right_knee", "right_ankle", "right_toe")
PARENT_ROLE = {"spine": "pelvis", "chest": "spine", "neck": "chest", "head": "neck",
               "left_shoulder": "chest", "left_upper_arm": "left_shoulder", "left_forearm": "left_upper_arm",
               "left_hand": "left_forearm", "left_hip": "pelvis", "left_knee": "left_hip",
               "left_ankle": "left_knee", "left_toe": "left_ankle"}
PARENT_ROLE.update({k.replace("left", "right"): v.replace("left", "right") for k, v in PARENT_ROLE.items()})


def _side_names(left_names: dict[str, str], right: callable) -> dict[str, str]:
    names = dict(left_names)
    for role, name in left_names.items():
        if role.startswith("left_"):
            names[role.replace("left_", "right_")] = right(name)
    return names


def _swap(old: str, new: str):
    return lambda name: name.replace(old, new)


# Joint name per role for each naming style (left side given, right side derived).
STYLES = {
    "bandai": _side_names({"pelvis": "Hips", "spine": "Spine", "chest": "Chest", "neck": "Neck", "head": "Head",
                           "left_shoulder": "Shoulder_L", "left_upper_arm": "UpperArm_L",
                           "left_forearm": "LowerArm_L", "left_hand": "Hand_L", "left_hip": "UpperLeg_L",
                           "left_knee": "LowerLeg_L", "left_ankle": "Foot_L", "left_toe": "Toes_L"},
                          lambda n: n[:-1] + "R"),
    "cmu": _side_names({"pelvis": "Hips", "spine": "Spine", "chest": "Spine1", "neck": "Neck", "head": "Head",
                        "left_shoulder": "LeftShoulder", "left_upper_arm": "LeftArm", "left_forearm": "LeftForeArm",
                        "left_hand": "LeftHand", "left_hip": "LeftUpLeg", "left_knee": "LeftLeg",
                        "left_ankle": "LeftFoot", "left_toe": "LeftToeBase"}, _swap("Left", "Right")),
    "cmu_hip_knee": _side_names({"pelvis": "Hips", "spine": "Chest", "chest": "Chest2", "neck": "Neck",
                                 "head": "Head", "left_shoulder": "LeftCollar", "left_upper_arm": "LeftShoulder",
                                 "left_forearm": "LeftElbow", "left_hand": "LeftWrist", "left_hip": "LeftHip",
                                 "left_knee": "LeftKnee", "left_ankle": "LeftAnkle", "left_toe": "LeftToe"},
                                _swap("Left", "Right")),
    "mixamo": _side_names({"pelvis": "mixamorig:Hips", "spine": "mixamorig:Spine", "chest": "mixamorig:Spine1",
                           "neck": "mixamorig:Neck", "head": "mixamorig:Head",
                           "left_shoulder": "mixamorig:LeftShoulder", "left_upper_arm": "mixamorig:LeftArm",
                           "left_forearm": "mixamorig:LeftForeArm", "left_hand": "mixamorig:LeftHand",
                           "left_hip": "mixamorig:LeftUpLeg", "left_knee": "mixamorig:LeftLeg",
                           "left_ankle": "mixamorig:LeftFoot", "left_toe": "mixamorig:LeftToeBase"},
                          _swap("Left", "Right")),
    "snake": _side_names({"pelvis": "hips", "spine": "spine", "chest": "chest", "neck": "neck", "head": "head",
                          "left_shoulder": "left_shoulder", "left_upper_arm": "left_upper_arm",
                          "left_forearm": "left_forearm", "left_hand": "left_hand", "left_hip": "left_upper_leg",
                          "left_knee": "left_lower_leg", "left_ankle": "left_foot", "left_toe": "left_toe"},
                         _swap("left", "right")),
    "prefix_L_": _side_names({"pelvis": "Pelvis", "spine": "Spine", "chest": "Chest", "neck": "Neck",
                              "head": "Head", "left_shoulder": "L_Clavicle", "left_upper_arm": "L_UpperArm",
                              "left_forearm": "L_Forearm", "left_hand": "L_Hand", "left_hip": "L_Thigh",
                              "left_knee": "L_Calf", "left_ankle": "L_Foot", "left_toe": "L_Toe"},
                             _swap("L_", "R_")),
    "blender_dot": _side_names({"pelvis": "hips", "spine": "spine", "chest": "chest", "neck": "neck",
                                "head": "head", "left_shoulder": "shoulder.L", "left_upper_arm": "upper_arm.L",
                                "left_forearm": "forearm.L", "left_hand": "hand.L", "left_hip": "thigh.L",
                                "left_knee": "shin.L", "left_ankle": "foot.L", "left_toe": "toe.L"},
                               _swap(".L", ".R")),
    "suffix_camel": _side_names({"pelvis": "Hips", "spine": "Spine", "chest": "Chest", "neck": "Neck",
                                 "head": "Head", "left_shoulder": "ShoulderL", "left_upper_arm": "UpperArmL",
                                 "left_forearm": "ForeArmL", "left_hand": "HandL", "left_hip": "UpLegL",
                                 "left_knee": "LegL", "left_ankle": "FootL", "left_toe": "ToeL"},
                                lambda n: n[:-1] + "R"),
    "unreal": _side_names({"pelvis": "pelvis", "spine": "spine_01", "chest": "spine_02", "neck": "neck_01",
                           "head": "head", "left_shoulder": "clavicle_l", "left_upper_arm": "upperarm_l",
                           "left_forearm": "lowerarm_l", "left_hand": "hand_l", "left_hip": "thigh_l",
                           "left_knee": "calf_l", "left_ankle": "foot_l", "left_toe": "ball_l"},
                          lambda n: n[:-1] + "r"),
}

# Y-up offsets in centimetres; the body faces +Z, so its left is +X.
OFFSETS_CM = {"pelvis": (0, 95, 0), "spine": (0, 10, 0), "chest": (0, 15, 0), "neck": (0, 20, 0),
              "head": (0, 10, 0), "left_shoulder": (4, 18, 0), "left_upper_arm": (12, 0, 0),
              "left_forearm": (28, 0, 0), "left_hand": (25, 0, 0), "left_hip": (9, -5, 0),
              "left_knee": (0, -42, 0), "left_ankle": (0, -42, 0), "left_toe": (0, -8, 12)}
OFFSETS_CM.update({k.replace("left", "right"): (-x, y, z) for k, (x, y, z) in OFFSETS_CM.items()
                   if k.startswith("left")})
END_SITES_CM = {"head": (0, 15, 0), "left_hand": (8, 0, 0), "right_hand": (-8, 0, 0),
                "left_toe": (0, 0, 5), "right_toe": (0, 0, 5)}
LEG_LENGTH_CM = 84.0
UNITS = {"cm": 1.0, "m": 0.01, "inches": 1 / 2.54}
# Y-up to Z-up: +90 degrees about X maps y to z and z to -y.
Z_UP = np.array([[1, 0, 0], [0, 0, -1], [0, 1, 0]], dtype=float)
ROTATION_ORDERS = ("ZXY", "XYZ", "YZX", "ZYX", "XZY", "YXZ")


def humanoid(style: str = "bandai", up: str = "y", units: str = "cm", toes: bool = True,
             frames: int = 12, names: dict[str, str] | None = None) -> Motion:
    """A walking-forward humanoid: 6 channels on the pelvis, 3 rotations in varied orders elsewhere."""
    names = dict(names or STYLES[style])
    roles = [r for r in ROLE_ORDER if toes or not r.endswith("_toe")]
    axes = Z_UP if up == "z" else np.eye(3)
    scale = UNITS[units]
    index = {role: k for k, role in enumerate(roles)}
    parents = [index[PARENT_ROLE[r]] if r in PARENT_ROLE else -1 for r in roles]
    offsets = np.array([axes @ OFFSETS_CM[r] for r in roles]) * scale
    channels = []
    for k, role in enumerate(roles):
        order = ROTATION_ORDERS[k % len(ROTATION_ORDERS)]
        rotation = tuple(f"{a}rotation" for a in order)
        channels.append(("Xposition", "Yposition", "Zposition") + rotation if k == 0 else rotation)
    end_sites = []
    for role, offset in END_SITES_CM.items():
        site_role = role if toes or not role.endswith("_toe") else role.replace("toe", "ankle")
        if site_role in index:
            end_sites.append((index[site_role], axes @ np.array(offset, dtype=float) * scale))
    skeleton = Skeleton(tuple(names[r] for r in roles), np.array(parents), offsets, tuple(channels),
                        tuple(end_sites))
    phase = np.linspace(0, 2 * np.pi, frames)
    values = np.zeros((frames, skeleton.channel_count))
    values[:, :3] = offsets[0] + np.outer(np.arange(frames) * 2.0 * scale, axes @ [0, 0, 1])
    for k in range(1, len(roles)):
        start = int(skeleton.channel_starts[k])
        values[:, start:start + 3] = 10 * np.sin(phase + k)[:, None] * np.array([1.0, 0.5, 0.25])
    return Motion(skeleton, 1 / 30, values, name=f"{style}-{up}-{units}")


@pytest.mark.parametrize("style", sorted(STYLES))
def test_roles_are_found_in_every_naming_style(style):
    expected = STYLES[style]
    rig = find_rig(humanoid(style).skeleton)
    names = rig.names()
    for role, name in expected.items():
        if role == "spine":
            continue
        assert names[role] == name, f"{style}: {role}"
    assert names["spine"] == [expected["spine"], expected["chest"]]
    assert rig.upper_body_pairs()[0] == (rig["pelvis"], rig.spine[0])


def test_foot_without_toe_uses_its_end_site():
    motion = humanoid("cmu", toes=False)
    rig = find_rig(motion.skeleton)
    assert rig["left_toe"] is None and rig["right_toe"] is None
    assert rig.names()["left_toe"] == "LeftFoot End Site"
    pose = global_pose(motion)
    ankle, toe = foot_positions(motion, pose, rig, "left")
    ankle_index = motion.skeleton.index("LeftFoot")
    site = motion.skeleton.end_site_of(ankle_index)
    np.testing.assert_allclose(toe, ankle + pose.rotations[:, ankle_index] @ site)
    assert measure_body(motion, rig).leg_length == pytest.approx(LEG_LENGTH_CM)


def test_explicit_roles_win():
    skeleton = humanoid("cmu").skeleton
    rig = find_rig(skeleton, {"left_hand": "LeftForeArm", "left_toe": "LeftFoot", "spine": ["Spine"]})
    assert rig["left_hand"] == skeleton.index("LeftForeArm")
    assert rig["left_toe"] == skeleton.index("LeftFoot")
    assert rig.spine == (skeleton.index("Spine"),)
    assert rig["right_hand"] == skeleton.index("RightHand")


def test_explicit_role_for_unrecognised_names():
    names = dict(STYLES["bandai"], left_ankle="Paw_L", right_ankle="Paw_R")
    skeleton = humanoid(names=names).skeleton
    with pytest.raises(RigError) as error:
        find_rig(skeleton)
    assert "left ankle" in str(error.value) and "left_ankle" in str(error.value)
    rig = find_rig(skeleton, {"left_ankle": "Paw_L", "right_ankle": "Paw_R"})
    assert rig.names()["left_ankle"] == "Paw_L" and rig.names()["left_knee"] == "LowerLeg_L"


def test_missing_role_names_role_and_candidates():
    names = dict(STYLES["bandai"], left_hand="Paddle_L")
    with pytest.raises(RigError) as error:
        find_rig(humanoid(names=names).skeleton)
    message = str(error.value)
    assert "left hand" in message and "Hand_R" in message


def test_bad_overrides_are_reported():
    skeleton = humanoid("cmu").skeleton
    with pytest.raises(RigError, match="'left_elbow'"):
        find_rig(skeleton, {"left_elbow": "LeftForeArm"})
    with pytest.raises(RigError, match="'NoSuchJoint'"):
        find_rig(skeleton, {"left_hand": "NoSuchJoint"})


@pytest.mark.parametrize("name, side, word", [
    ("mixamorig:LeftUpLeg", "left", "upleg"), ("L_Foot", "left", "foot"), ("Foot.L", "left", "foot"),
    ("FootL", "left", "foot"), ("foot_l", "left", "foot"), ("RightToeBase", "right", "toebase"),
    ("UpperLeg_R", "right", "upperleg"), ("Hips", None, "hips"), ("left_foot", "left", "foot")])
def test_split_name(name, side, word):
    assert split_name(name) == (side, word)


@pytest.mark.parametrize("up, axis", [("y", 1), ("z", 2)])
@pytest.mark.parametrize("units", sorted(UNITS))
def test_measure_body(up, axis, units):
    motion = humanoid("mixamo", up=up, units=units)
    body = measure_body(motion, find_rig(motion.skeleton))
    scale = UNITS[units]
    assert body.up_axis == axis and body.up_sign == 1.0
    assert body.leg_length == pytest.approx(LEG_LENGTH_CM * scale)
    assert body.units == units
    assert body.metres_per_unit == pytest.approx(0.01 / scale, rel=1e-3)
    forward = Z_UP @ [0, 0, 1] if up == "z" else np.array([0.0, 0.0, 1.0])
    np.testing.assert_allclose(body.forward, forward, atol=1e-9)
    # Hips at 95 cm over legs of 84 cm and feet 8 cm deep: the feet touch the ground near 0.
    assert abs(body.ground) < 0.15 * body.leg_length
    pose = global_pose(motion)
    feet = np.concatenate([np.stack(foot_positions(motion, pose, find_rig(motion.skeleton), s)) for s in
                           ("left", "right")])
    assert body.ground == pytest.approx(float(feet[..., axis].min()))
    assert np.all(body.height(pose.positions[:, find_rig(motion.skeleton)["head"]]) > 1.5 * body.leg_length)


def test_in_place_clip_faces_forward():
    motion = humanoid("cmu", up="z")
    still = motion.with_channels(np.where(np.arange(motion.skeleton.channel_count) < 3,
                                          motion.channels[:1], motion.channels))
    body = measure_body(still, find_rig(still.skeleton))
    np.testing.assert_allclose(body.forward, Z_UP @ [0, 0, 1], atol=1e-6)


@pytest.mark.parametrize("style", sorted(STYLES))
@pytest.mark.parametrize("up", ["y", "z"])
@pytest.mark.parametrize("units", sorted(UNITS))
def test_synthetic_variants_round_trip(style, up, units):
    motion = humanoid(style, up=up, units=units, toes=style != "snake")
    text = write_bvh(motion, precision=9)
    back = read_bvh(text)
    assert back.skeleton.names == motion.skeleton.names
    assert back.skeleton.channels == motion.skeleton.channels
    np.testing.assert_array_equal(back.skeleton.parents, motion.skeleton.parents)
    np.testing.assert_allclose(back.skeleton.offsets, motion.skeleton.offsets, rtol=1e-8, atol=1e-12)
    np.testing.assert_allclose(back.channels, motion.channels, rtol=1e-8, atol=1e-9)
    assert [j for j, _ in back.skeleton.end_sites] == [j for j, _ in motion.skeleton.end_sites]
    assert back.frame_time == pytest.approx(motion.frame_time, rel=1e-8)
    assert find_rig(back.skeleton).names() == find_rig(motion.skeleton).names()


def test_real_clip_roles_and_measures(bandai_clips):
    for path in bandai_clips:
        motion = read_bvh(path)
        rig = find_rig(motion.skeleton)
        assert rig.names() == {
            "pelvis": "Hips", "left_hip": "UpperLeg_L", "left_knee": "LowerLeg_L", "left_ankle": "Foot_L",
            "left_toe": "Toes_L", "right_hip": "UpperLeg_R", "right_knee": "LowerLeg_R",
            "right_ankle": "Foot_R", "right_toe": "Toes_R", "spine": ["Spine", "Chest"], "chest": "Chest",
            "neck": "Neck", "head": "Head", "left_shoulder": "Shoulder_L", "left_upper_arm": "UpperArm_L",
            "left_forearm": "LowerArm_L", "left_hand": "Hand_L", "right_shoulder": "Shoulder_R",
            "right_upper_arm": "UpperArm_R", "right_forearm": "LowerArm_R", "right_hand": "Hand_R"}, path.name
        body = measure_body(motion, rig)
        assert body.up_axis == 1 and body.up_sign == 1.0, path.name
        assert body.units == "cm" and 60 < body.leg_length < 100, path.name
        expected = {"walk-back": [0, 0, -1], "walk-left": [1, 0, 0]}.get(path.name.split("_")[0], [0, 0, 1])
        if not path.name.startswith("bow"):
            assert np.dot(body.forward, expected) > 0.95, path.name
