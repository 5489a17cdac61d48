"""The library's front door: whole operations on clips, shared by the CLI and the service.

Every function takes Motions and plain parameters and returns JSON-ready dicts (and a
Motion where one is made); every user-facing failure is a LocomotionError with a message
that says what is wrong.
"""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Callable

from locomotion.core.kinematics import Pose, global_pose
from locomotion.core.skeleton import Motion
from locomotion.errors import LocomotionError, TransferError
from locomotion.gait.analysis import Analysis, analyse
from locomotion.gait.cycle import repeat
from locomotion.gait.rig import BodyMeasures, Rig, find_rig, measure_body
from locomotion.path.options import SynthesisOptions
from locomotion.path.schedule import schedule_clip_keys  # noqa: F401  (the CLI and the service load clips by it)
from locomotion.path.synthesize import synthesize
from locomotion.timing.options import TransferOptions
from locomotion.timing.transfer import Clip, transfer

Progress = Callable[..., None]
AXES = "xyz"


def _no_progress(fraction: float, message: str = "") -> None:
    return None


def rig_of(motion: Motion, roles: dict | None = None) -> tuple[Rig, BodyMeasures, Pose]:
    """Rig roles (the given ones, else the clip's `meta["roles"]`), body measures and global pose."""
    roles = motion.meta.get("roles") if roles is None else roles
    rig = find_rig(motion.skeleton, roles)
    pose = global_pose(motion)
    return rig, measure_body(motion, rig, pose), pose


def clip_info(motion: Motion, roles: dict | None = None, result: Analysis | None = None) -> dict:
    """Frames, fps, duration, joints, channels, up axis, leg length, units guess and rig roles
    (from `result`, the clip's analysis, when the caller has it already)."""
    rig, body = (result.rig, result.body) if result is not None else rig_of(motion, roles)[:2]
    return {
        "name": motion.name,
        "frames": motion.frame_count,
        "fps": round(motion.fps, 6),
        "frame_time": motion.frame_time,
        "duration": round(motion.duration, 6),
        "joints": motion.skeleton.joint_count,
        "channels": motion.skeleton.channel_count,
        "up_axis": AXES[body.up_axis],
        "leg_length": round(body.leg_length, 6),
        "units": body.units,
        "metres_per_unit": body.metres_per_unit if body.units != "unknown" else None,
        "forward": [round(float(v), 6) for v in body.forward],
        "rig": rig.names(),
    }


def analysis_dict(result: Analysis) -> dict:
    """The JSON form of an analysis (what `locomotion analyze --json` prints)."""
    keytimes = result.keytimes.to_dict()
    steadiness = result.steadiness
    for k, row in enumerate(keytimes["stances"]):
        if steadiness is not None and k < steadiness.steady.size:
            row["steady"] = bool(steadiness.steady[k])
            row["unsteady_because"] = steadiness.notes[k] or None
    for row in keytimes["partial_stances"]:
        row["steady"] = False   # a stance the clip cuts cannot be judged
    return {
        "name": result.motion.name,
        "frames": result.motion.frame_count,
        "fps": round(result.motion.fps, 6),
        "leg_length": round(result.body.leg_length, 6),
        "up_axis": AXES[result.body.up_axis],
        "units": result.body.units,
        "rig": result.rig.names(),
        "stances": keytimes["stances"],
        "phases": keytimes["phases"],
        "phase_table": result.keytimes.phase_table(),
        "stance_reason": keytimes["reason"],
        "partial_stances": keytimes["partial_stances"],
        "steady": None if steadiness is None else steadiness.summary(result.keytimes.stances, result.fps),
        "cycle": None if result.cycle is None else result.cycle.to_dict(),
        "cycle_error": result.cycle_error,
    }


def analyze_clip(motion: Motion, roles: dict | None = None, stances: list[dict] | None = None) -> dict:
    """Key times, foot phases and loop cycle of a clip as JSON-ready data."""
    return analysis_dict(analyse(motion, roles, stances))


def describe_clip(motion: Motion, roles: dict | None = None, stances: list[dict] | None = None) -> tuple[dict, dict]:
    """`clip_info` and `analyze_clip` of a clip from one analysis (one rig search, one forward kinematics)."""
    return describe_analysed(analyse(motion, roles, stances))


def describe_analysed(result: Analysis) -> tuple[dict, dict]:
    """`clip_info` and `analysis_dict` of an analysis made already (kept by the caller for later jobs)."""
    return clip_info(result.motion, result=result), analysis_dict(result)


def run_cycle(clip: Clip, params: dict | None = None, progress: Progress = _no_progress) -> tuple[Motion, dict]:
    """The clip's loop cycle repeated `repeat` times (default 1), starting at `start_stance` if given;
    `mirror_half`: a clip without a whole gait cycle loops a half cycle and its mirror (with a warning).
    `clip` is a Motion or its Analysis (reused unless `params` bring roles or stances of their own)."""
    params = dict(params or {})
    motion = clip.motion if isinstance(clip, Analysis) else clip
    if isinstance(clip, Analysis) and (params.get("roles") is not None or params.get("stances") is not None):
        clip = motion
    repeats = int(params.get("repeat", 1))
    if repeats < 1:
        raise LocomotionError(f"repeat must be at least 1, got {repeats}")
    progress(0.1, "analysing")
    result = analyse(clip, params.get("roles"), params.get("stances"), params.get("start_stance"),
                     mirror_half=bool(params.get("mirror_half", False)))
    if result.cycle is None:
        raise LocomotionError(result.cycle_error or "no loop cycle")
    progress(0.7, "repeating")
    out = repeat(result.cycle, repeats)
    progress(1.0, "done")
    report = {"cycle": result.cycle.to_dict(), "repeat": repeats, "output_frames": out.frame_count,
              "input_frames": motion.frame_count,
              "warnings": [result.cycle.reason] if result.cycle.mirrored else []}
    return out, report


def run_transfer(input_motion: Clip, timing: list[tuple[Clip, float]],
                 params: Mapping[str, Any] | TransferOptions | None = None,
                 progress: Progress = _no_progress) -> tuple[Motion, dict]:
    """Re-time `input_motion` with the weighted timing of the sources (global + upper-body transfer).

    params: a TransferOptions, or its public fields as a mapping (a job's JSON; unknown keys are an error):
    method, warp, succession, leg_timing, shift, scale, cycles, stretch ({"MS-ES": 1.5, ...}), fps,
    mirror_half. The clips are Motions or their Analyses (reused). The report's `quality` block judges the
    output against input and sources. With no timing source, `stretch` alone edits the input's own phase
    lengths.
    """
    options = params if isinstance(params, TransferOptions) else TransferOptions.from_mapping(params)
    if not timing and not options.stretch:
        raise TransferError("give at least one timing source, or a stretch to edit the input's own timing")
    return transfer(input_motion, list(timing), options, progress=progress)


def run_synthesize(input_motion: Motion, path: dict, schedule: list[dict], timing_clips: dict[str, Motion],
                   params: Mapping[str, Any] | SynthesisOptions | None = None,
                   progress: Progress = _no_progress) -> tuple[Motion, dict]:
    """Walk the input along `path`, re-timed segment by segment as `schedule` says.

    params: a SynthesisOptions, or its fields as a mapping (a job's JSON; unknown keys are an error):
    foot_lock (default true), end ("finish"|"trim"), handover (seconds, default 0.25), mirror_half.
    """
    options = params if isinstance(params, SynthesisOptions) else SynthesisOptions.from_mapping(params)
    out, report = synthesize(input_motion, path, schedule, timing_clips, options, progress=progress)
    clips = {"input": input_motion, **{f"timing {k!r}": m for k, m in timing_clips.items()}}
    report["warnings"] = _mirror_warnings(clips) if options.mirror_half else []
    return out, report


def _mirror_warnings(clips: dict[str, Motion]) -> list[str]:
    """For each clip whose loop cycle comes from a mirrored half cycle, the cycle's reason (with its warning)."""
    warnings = []
    for what, motion in clips.items():
        result = analyse(motion, mirror_half=True)
        if result.cycle is not None and result.cycle.mirrored:
            warnings.append(f"{what}: {result.cycle.reason}")
    return warnings
