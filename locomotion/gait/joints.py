from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from locomotion.core.kinematics import Pose
from locomotion.gait.cycle import Cycle
from locomotion.gait.rig import SIDES, BodyMeasures, Rig

HINGE_SLACK_DEG = 1.0    # a hinge counts as reversed when bent backwards by more than this


@dataclass(frozen=True)
class Hinge:
    """One hinge joint: its index, the child whose offset is the lower bone, and its axis (3,) in the parent frame."""

    name: str
    joint: int
    child: int
    axis: np.ndarray


def _hinge_chain(rig: Rig, side: str) -> list[tuple[str, str, str]]:
    return [(f"{side}_elbow", f"{side}_forearm", f"{side}_hand"), (f"{side}_knee", f"{side}_knee", f"{side}_ankle")]


def bend_vectors(rotations: np.ndarray, translations: np.ndarray, joint: int, child: int) -> tuple[np.ndarray, np.ndarray]:
    """Upper bone (F, 3) and lower bone (F, 3) directions of a hinge, both in the hinge's parent frame."""
    upper = translations[:, joint]
    lower = Rotation.from_quat(rotations[:, joint]).apply(translations[:, child])
    return upper, lower


def signed_bend(rotations: np.ndarray, translations: np.ndarray, hinge: Hinge) -> np.ndarray:
    """(F,) bend of a hinge in degrees, positive in the reference's bending direction."""
    upper, lower = bend_vectors(rotations, translations, hinge.joint, hinge.child)
    cross = np.cross(upper, lower)
    return np.degrees(np.arctan2(cross @ hinge.axis, np.sum(upper * lower, axis=1)))


def find_hinges(motion, rig: Rig) -> tuple[Hinge, ...]:
    """Elbows and knees of a clip, each with the axis it bends about (the mean bend direction)."""
    rotations, translations = np.array(motion.rotations), np.array(motion.translations)
    hinges = []
    for side in SIDES:
        for name, joint_role, child_role in _hinge_chain(rig, side):
            joint, child = rig.joints.get(joint_role), rig.joints.get(child_role)
            if joint is None or child is None or motion.skeleton.parents[child] != joint:
                continue
            upper, lower = bend_vectors(rotations, translations, joint, child)
            cross = np.cross(upper, lower)
            axis = cross.sum(axis=0)
            if np.linalg.norm(axis) < 1e-9:
                continue
            hinges.append(Hinge(name, joint, child, axis / np.linalg.norm(axis)))
    return tuple(hinges)


def walking_direction(cycle: Cycle, body: BodyMeasures) -> np.ndarray:
    """(3,) unit ground-plane direction the cycle travels (the body's forward when it stays in place)."""
    shift = body.horizontal(cycle.displacement)
    size = np.linalg.norm(shift)
    return shift / size if size > 1e-6 * body.leg_length else body.forward


def arm_leg_correlation(pose: Pose, rig: Rig, forward: np.ndarray) -> dict[str, float | None]:
    """Per arm, the correlation of the wrist's forward offset from the pelvis with the opposite ankle's."""
    pelvis = pose.positions[:, rig["pelvis"]]
    out: dict[str, float | None] = {}
    for side, other in zip(SIDES, SIDES[::-1]):
        wrist = rig.joints.get(f"{side}_hand")
        ankle = rig.joints.get(f"{other}_ankle")
        if wrist is None or ankle is None:
            out[side] = None
            continue
        a = (pose.positions[:, wrist] - pelvis) @ forward
        b = (pose.positions[:, ankle] - pelvis) @ forward
        if a.std() < 1e-12 or b.std() < 1e-12:
            out[side] = 0.0
            continue
        out[side] = float(np.corrcoef(a, b)[0, 1])
    return out


def head_range_deg(pose: Pose, head: int) -> float:
    """Largest angle between the head's world orientation and its mean orientation, degrees.

    The mean is the chordal one (the rotation nearest the summed matrices), as for quaternions.
    """
    matrices = pose.rotations[:, head]
    u, _, vt = np.linalg.svd(matrices.sum(axis=0))
    mean = u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt
    cosine = (np.einsum("ij,fij->f", mean, matrices) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cosine, -1.0, 1.0)).max()))
