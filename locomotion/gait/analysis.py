"""One clip's whole analysis: rig roles, body measures, pose, key times and loop cycle.

Roles and key times can be given by the caller; where they are not, a Motion's
`meta["roles"]` (role -> joint name) and `meta["stances"]` (key-time overrides, as
`keytimes.override_stances` takes them) are used, so that overrides made once (for
example on a stored clip) follow the clip into every operation.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

from locomotion.core.kinematics import Pose, global_pose
from locomotion.core.skeleton import Motion
from locomotion.errors import CycleError
from locomotion.gait.contact import KeyTimeParams
from locomotion.gait.cycle import Cycle
from locomotion.gait.keytimes import KeyTimes, detect_keytimes, override_stances
from locomotion.gait.loop import build_cycle, infer_start_stances
from locomotion.gait.mirror import mirrored_half_cycle
from locomotion.gait.rig import BodyMeasures, Rig, find_rig, measure_body
from locomotion.gait.steadiness import Steadiness, assess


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
    RigError when the rig cannot be found and KeyTimeError for bad overrides; a clip without a loop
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
    found = Analysis(motion, rig, body, pose, keytimes, None, None, steadiness)
    return with_cycle(found, start_stance, foot, params, mirror_half)


def with_cycle(analysis: Analysis, start_stance: int | None = None, foot: str | None = None,
               params: KeyTimeParams = KeyTimeParams(), mirror_half: bool = False) -> Analysis:
    """The analysis with its loop cycle built (again) from its key times: starting at `start_stance`, on
    `foot` if given, from a mirrored half cycle under `mirror_half`. Everything but the cycle is kept, so
    a stored analysis serves a caller that wants the cycle on the other foot without a second detection."""
    a = analysis
    try:
        cycle = build_cycle(a.motion, a.keytimes, a.rig, a.body, start_stance, foot=foot, pose=a.pose, params=params,
                            steadiness=a.steadiness)
        cycle_error = None
    except CycleError as error:
        cycle, cycle_error = None, str(error)
        if mirror_half and a.keytimes.stances:
            try:
                cycle = mirrored_half_cycle(a.motion, a.keytimes, a.rig, a.body, a.pose, foot, params)
                cycle_error = None
            except CycleError as mirror_error:
                cycle_error = f"{error}; --mirror-half: {mirror_error}"
    return replace(analysis, cycle=cycle, cycle_error=cycle_error)
