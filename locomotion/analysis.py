"""One clip's whole analysis: rig roles, body measures, pose, key times and loop cycle.

Roles and key times can be given by the caller; where they are not, a Motion's
`meta["roles"]` (role -> joint name) and `meta["stances"]` (key-time overrides, as
`keytimes.override_stances` takes them) are used, so that overrides made once (for
example on a stored clip) follow the clip into every operation.
"""
from __future__ import annotations

from dataclasses import dataclass

from .cycle import Cycle, CycleError, build_cycle, infer_start_stances
from .keytimes import KeyTimeParams, KeyTimes, detect_keytimes, override_stances
from .kinematics import Pose, global_pose
from .mirror import mirrored_half_cycle
from .rig import BodyMeasures, Rig, find_rig, measure_body
from .skeleton import Motion
from .steadiness import Steadiness, assess


@dataclass(frozen=True)
class Analysis:
    """Everything known about one clip; `cycle` is None (and `cycle_error` says why) when it has none;
    `steadiness` says which of `keytimes.stances` are steady walking."""

    motion: Motion
    rig: Rig
    body: BodyMeasures
    pose: Pose
    keytimes: KeyTimes
    cycle: Cycle | None
    cycle_error: str | None
    steadiness: Steadiness | None = None

    @property
    def fps(self) -> float:
        return self.motion.fps


def analyse(motion: Motion, roles: dict | None = None, stances: list[dict] | None = None,
            start_stance: int | None = None, foot: str | None = None,
            params: KeyTimeParams = KeyTimeParams(), mirror_half: bool = False) -> Analysis:
    """Rig, key times (detected, or the caller's `stances`), steady stances and the loop cycle of a clip.

    With `mirror_half`, a clip that holds only half a gait cycle gets a loop from that half and its
    left-right mirror (the cycle's reason then warns that the gait becomes symmetric). Raises
    RigError when the rig cannot be found and ValueError for bad overrides; a clip without a loop
    cycle is not an error here (see `cycle_error`).
    """
    roles = motion.meta.get("roles") if roles is None else roles
    stances = motion.meta.get("stances") if stances is None else stances
    rig = find_rig(motion.skeleton, roles)
    pose = global_pose(motion)
    body = measure_body(motion, rig, pose)
    keytimes = detect_keytimes(motion, rig, body, params, pose)
    if stances is not None:
        keytimes = override_stances(keytimes, stances)
    keytimes = infer_start_stances(keytimes, motion.skeleton, pose, rig, body)
    steadiness = assess(keytimes, motion.skeleton, pose, rig, body)
    try:
        cycle = build_cycle(motion, keytimes, rig, body, start_stance, foot=foot, pose=pose, params=params,
                            steadiness=steadiness)
        cycle_error = None
    except CycleError as error:
        cycle, cycle_error = None, str(error)
        if mirror_half and keytimes.stances:
            try:
                cycle, cycle_error = mirrored_half_cycle(motion, keytimes, rig, body, pose, foot, params), None
            except CycleError as mirror_error:
                cycle_error = f"{error}; --mirror-half: {mirror_error}"
    return Analysis(motion, rig, body, pose, keytimes, cycle, cycle_error, steadiness)
