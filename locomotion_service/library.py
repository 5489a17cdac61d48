"""The service's one door into `locomotion`: every name of the library the service uses comes from here.

Parse, describe and load clips, run a job's operation (`pipeline()`), the plots (`plots()`), the
example library (`synth()`, `library_fingerprint()`) and the few library types and checks the job
budget needs. No other module of the service imports `locomotion`, so a move inside the library
changes the imports of this file alone.

`locomotion.pipeline`, `locomotion.plots` and `locomotion.synth` are imported on first use (they are
heavy, and the worker processes are what import them); the library's user-facing errors become
problem documents here.
"""
from __future__ import annotations

import functools
import hashlib
import importlib
import pickle
import math
from dataclasses import asdict
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

import locomotion
from locomotion.core.skeleton import Motion
from locomotion.errors import BvhError, LocomotionError, PathError, ScheduleError, TransferError
from locomotion.io.bvh import BvhLayoutWarning, BvhLimits, read_bvh, write_bvh
from locomotion.path.geometry import path_points
from locomotion.path.schedule import Segment, parse_schedule
from locomotion.timing.options import FIELDS as TRANSFER_FIELDS
from locomotion.timing.options import METHODS as TRANSFER_METHODS
from locomotion.timing.options import SUCCESSION_METHODS, WARPS
from locomotion.timing.phases import parse_stretch

from .http.problems import ApiError

__all__ = [
    # the library's types and functions, as the service uses them
    "BvhError", "BvhLayoutWarning", "BvhLimits", "Motion", "read_bvh", "write_bvh",
    "PathError", "ScheduleError", "Segment", "parse_schedule", "path_points", "TransferError", "parse_stretch",
    # the library's heavy modules, imported on first use
    "pipeline", "plots", "synth", "library_fingerprint",
    # the service's use of them
    "bvh_limits", "user_errors", "jsonable", "parse_bvh", "named", "load_clip", "describe", "with_clip_meta",
    "analysed_clip", "stored_analysis", "motion_of",
    # the transfer's options, one definition for the job schema (TransferJob) and the library
    "TRANSFER_METHODS", "SUCCESSION_METHODS", "WARPS", "transfer_help",
]


def pipeline() -> ModuleType:
    """The `locomotion.pipeline` module (imported lazily)."""
    return importlib.import_module("locomotion.pipeline")


def plots() -> ModuleType:
    """The `locomotion.plots` package (imported lazily: matplotlib, in the render process only)."""
    return importlib.import_module("locomotion.plots")


def synth() -> ModuleType:
    """The `locomotion.synth` module (imported lazily: only to generate the example library)."""
    return importlib.import_module("locomotion.samples.synth")


@functools.cache   # the sources do not change while a process runs
def library_fingerprint() -> str:
    """Hash of the locomotion sources (every module, subpackages too): a change in synthesis or analysis
    regenerates the examples."""
    root = Path(locomotion.__file__).parent
    digest = hashlib.sha256()
    for source in sorted(root.rglob("*.py")):
        digest.update(source.relative_to(root).as_posix().encode())
        digest.update(source.read_bytes())
    return digest.hexdigest()[:16]


def bvh_limits(settings) -> BvhLimits:
    """The BVH parser's limits from the service's settings (LOCOMOTION_MAX_JOINTS, ...)."""
    return BvhLimits(max_joints=settings.max_joints, max_depth=settings.max_depth,
                     max_frames=settings.max_frames, max_bytes=settings.max_upload_bytes,
                     min_frame_time=settings.min_frame_time, max_frame_time=settings.max_frame_time)


def user_errors() -> tuple[type[BaseException], ...]:
    """Exceptions whose message is meant for the user: the library's root error (bad BVH, rig, key times,
    cycle, transfer, path, plot)."""
    return (LocomotionError,)


def jsonable(value: Any) -> Any:
    """Plain JSON types from what the library returns (numpy scalars/arrays, tuples, NaN -> None)."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        number = float(value)
        return number if math.isfinite(number) else None
    if value is None or isinstance(value, str):
        return value
    if hasattr(value, "__dataclass_fields__"):
        return jsonable(asdict(value))
    return str(value)


def named(motion: Motion, name: str) -> Motion:
    """The motion under the clip's name (and no other metadata)."""
    return Motion(motion.skeleton, motion.frame_time, motion.channels, name=name)


def parse_bvh(data: bytes, name: str, limits: BvhLimits) -> Motion:
    """Parse uploaded bytes; a BvhError becomes a 422 problem that names the line."""
    if b"\x00" in data[:4096]:
        raise ApiError("invalid-bvh", f"{name}: the upload is binary data, not BVH text", line=None)
    try:
        motion = read_bvh(data, limits)
    except BvhError as error:
        raise ApiError("invalid-bvh", f"{name}: {error}", line=error.line) from None
    return Motion(motion.skeleton, motion.frame_time, motion.channels, name=name, meta=dict(motion.meta))


def load_clip(source: bytes | str | Path, limits: BvhLimits, name: str, roles: dict | None,
              stances: list[dict] | None) -> Motion:
    """A stored clip (its bytes or file) as the pipeline takes it: named, with its roles and key times."""
    return with_clip_meta(named(read_bvh(source, limits), name), roles, stances)


def describe(motion: Motion, roles: dict | None = None,
             stances: list[dict] | None = None) -> tuple[dict, dict]:
    """(clip_info, analysis) of a motion, as plain JSON; user-facing failures become 422."""
    module = pipeline()
    try:
        info, analysis = module.describe_clip(motion, roles, stances)
    except user_errors() as error:
        raise ApiError("analysis-failed", f"{motion.name or 'clip'}: {error}") from None
    return jsonable(info), jsonable(analysis)


ANALYSIS_FORMAT = "locomotion-analysis/1"


def analysed_clip(data: bytes, name: str, roles: dict | None, stances: list[dict] | None,
                  limits: BvhLimits) -> tuple[dict, dict, bytes]:
    """(clip_info, analysis) of an uploaded clip as plain JSON, and the Analysis itself packed for the clip's
    jobs (`stored_analysis`): made from the clip exactly as a job loads it (`load_clip`), with the loop cycles
    on both feet built, so that a job on the clip detects and builds nothing again. 422 on bad BVH or a clip
    the analysis refuses."""
    clip = with_clip_meta(named(parse_bvh(data, name, limits), name), roles, stances)
    module = pipeline()
    try:
        analysis = module.analyse(clip)
        for foot in ("left", "right"):   # a transfer asks a source for its cycle on the input's foot
            module.analyse(analysis, foot=foot)
        info, document = module.describe_analysed(analysis)
    except user_errors() as error:
        raise ApiError("analysis-failed", f"{name or 'clip'}: {error}") from None
    packed = pickle.dumps((ANALYSIS_FORMAT, library_fingerprint(), roles, stances, analysis), protocol=5)
    return jsonable(info), jsonable(document), packed


def transfer_help(name: str) -> str:
    """The library's help text of one TransferOptions field (the job schema's description)."""
    return TRANSFER_FIELDS[name].metadata["help"]


def motion_of(clip) -> Motion:
    """The Motion of a clip a job loaded (a Motion, or the Analysis stored at upload)."""
    return clip if isinstance(clip, Motion) else clip.motion


def stored_analysis(packed: bytes, roles: dict | None, stances: list[dict] | None):
    """The Analysis `analysed_clip` packed, or None where it cannot serve: made by other library code (its
    fingerprint differs), for other roles or key-time overrides than the clip has now, or unreadable.
    The bytes are the service's own (written at upload, never taken from a client)."""
    try:
        form, fingerprint, made_roles, made_stances, analysis = pickle.loads(packed)
    except Exception:   # a truncated or older blob: the job analyses the clip instead
        return None
    if form != ANALYSIS_FORMAT or fingerprint != library_fingerprint():
        return None
    if made_roles != roles or made_stances != stances:
        return None
    return analysis


def with_clip_meta(motion: Motion, roles: dict | None, stances: list[dict] | None) -> Motion:
    """The motion carrying its clip's rig roles and key-time overrides in `meta` for the pipeline."""
    meta = dict(motion.meta)
    if roles:
        meta["roles"] = roles
    if stances is not None:
        meta["stances"] = stances
    return Motion(motion.skeleton, motion.frame_time, motion.channels, name=motion.name, meta=meta)
