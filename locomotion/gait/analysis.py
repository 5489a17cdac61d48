"""One clip's whole analysis: rig roles, body measures, pose, key times and loop cycle.

Roles and key times can be given by the caller; where they are not, a Motion's
`meta["roles"]` (role -> joint name) and `meta["stances"]` (key-time overrides, as
`keytimes.override_stances` takes them) are used, so that overrides made once (for
example on a stored clip) follow the clip into every operation.
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

from locomotion.core.kinematics import Pose, global_pose
from locomotion.core.skeleton import Motion
from locomotion.errors import CycleError, LocomotionError, RigError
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
    `steadiness` says which of `keytimes.stances` are steady walking. `cycles` keeps every loop cycle
    built from these key times, by (start stance, foot, mirror_half, params), shared by the analyses
    `with_cycle` derives: a stored analysis asked for the other foot's cycle builds it once."""

    motion: Motion
    rig: Rig
    body: BodyMeasures
    pose: Pose
    keytimes: KeyTimes
    cycle: Cycle | None
    cycle_error: str | None
    steadiness: Steadiness | None = None
    cycles: dict = field(default_factory=dict, compare=False, repr=False)

    @property
    def fps(self) -> float:
        return self.motion.fps


def analyse(clip: Motion | Analysis, roles: dict | None = None, stances: list[dict] | None = None,
            start_stance: int | None = None, foot: str | None = None, params: KeyTimeParams = KeyTimeParams(),
            mirror_half: bool = False, *, require_cycle: bool = False, what: str | None = None) -> Analysis:
    """Rig, key times (detected, or the caller's `stances`), steady stances and the loop cycle of a clip.

    `clip` is a Motion, or an Analysis made before (at upload, for an earlier plot): that one is reused as
    it is, and only its loop cycle is built again where `start_stance`, `foot` or `mirror_half` ask for
    another (its roles and stances are the ones it was made with). With `mirror_half`, a clip that holds
    only half a gait cycle gets a loop from that half and its left-right mirror (the cycle's reason then
    warns that the gait becomes symmetric). A clip without a loop cycle is not an error (see
    `cycle_error`) unless `require_cycle`; then it raises CycleError. RigError and KeyTimeError (bad
    overrides) as they come; `what` ("input", "timing source 1") and the clip's name lead every message.
    """
    try:
        if isinstance(clip, Analysis):
            result = clip if _cycle_fits(clip, start_stance, foot, mirror_half) else \
                with_cycle(clip, start_stance, foot, params, mirror_half)
        else:
            result = with_cycle(_detected(clip, roles, stances, params), start_stance, foot, params, mirror_half)
    except (LocomotionError, KeyError) as error:   # KeyError: a role mapped to a joint the skeleton lacks
        if what is None:
            raise
        kind = type(error) if isinstance(error, LocomotionError) else RigError
        raise kind(f"{_label(clip, what)}: {error}") from None
    if require_cycle and result.cycle is None:
        raise CycleError(f"{_label(clip, what)}: {result.cycle_error}" if what is not None else result.cycle_error)
    return result


def _label(clip: Motion | Analysis, what: str) -> str:
    name = (clip.motion if isinstance(clip, Analysis) else clip).name
    return f"{what} {name!r}" if name else what


def _cycle_fits(analysis: Analysis, start_stance: int | None, foot: str | None, mirror_half: bool) -> bool:
    """Whether the analysis's own cycle is the one asked for (else only the cycle is built again)."""
    cycle = analysis.cycle
    if cycle is None:
        return not (mirror_half and analysis.keytimes.stances)   # no cycle, and none a mirror could give
    return start_stance is None and (foot is None or cycle.foot == foot) and (mirror_half or not cycle.mirrored)


def _detected(motion: Motion, roles: dict | None, stances: list[dict] | None, params: KeyTimeParams) -> Analysis:
    """Everything but the loop cycle: roles (given, else `meta["roles"]`), body measures, pose, key times
    (detected, then the caller's or `meta["stances"]` overrides), inferred start stances, steadiness."""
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
    return Analysis(motion, rig, body, pose, keytimes, None, None, steadiness)


def with_cycle(analysis: Analysis, start_stance: int | None = None, foot: str | None = None,
               params: KeyTimeParams = KeyTimeParams(), mirror_half: bool = False) -> Analysis:
    """The analysis with its loop cycle built (again) from its key times: starting at `start_stance`, on
    `foot` if given, from a mirrored half cycle under `mirror_half`. Everything but the cycle is kept, so
    a stored analysis serves a caller that wants the cycle on the other foot without a second detection."""
    key = (start_stance, foot, mirror_half, params)
    if key in analysis.cycles:
        cycle, cycle_error = analysis.cycles[key]
        return replace(analysis, cycle=cycle, cycle_error=cycle_error)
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
    analysis.cycles[key] = (cycle, cycle_error)
    return replace(analysis, cycle=cycle, cycle_error=cycle_error)
