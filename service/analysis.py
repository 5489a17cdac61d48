"""The service's only door into `locomotion`: parse, describe and analyse clips.

`locomotion.pipeline` is imported on first use (it is heavy and it is also what job
worker processes import); its errors become problem documents here.
"""
from __future__ import annotations

import importlib
import math
from types import ModuleType
from typing import Any

import numpy as np

from locomotion.errors import BvhError, LocomotionError
from locomotion.io.bvh import BvhLimits, read_bvh
from locomotion.core.skeleton import Motion

from .problems import ApiError


def pipeline() -> ModuleType:
    """The `locomotion.pipeline` module (imported lazily)."""
    return importlib.import_module("locomotion.pipeline")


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
        from dataclasses import asdict
        return jsonable(asdict(value))
    return str(value)


def parse_bvh(data: bytes, name: str, limits: BvhLimits) -> Motion:
    """Parse uploaded bytes; a BvhError becomes a 422 problem that names the line."""
    if b"\x00" in data[:4096]:
        raise ApiError("invalid-bvh", f"{name}: the upload is binary data, not BVH text", line=None)
    try:
        motion = read_bvh(data, limits)
    except BvhError as error:
        raise ApiError("invalid-bvh", f"{name}: {error}", line=error.line) from None
    return Motion(motion.skeleton, motion.frame_time, motion.channels, name=name, meta=dict(motion.meta))


def describe(motion: Motion, roles: dict | None = None,
             stances: list[dict] | None = None) -> tuple[dict, dict]:
    """(clip_info, analysis) of a motion, as plain JSON; user-facing failures become 422."""
    module = pipeline()
    try:
        info, analysis = module.describe_clip(motion, roles, stances)
    except user_errors() as error:
        raise ApiError("analysis-failed", f"{motion.name or 'clip'}: {error}") from None
    return jsonable(info), jsonable(analysis)


def with_clip_meta(motion: Motion, roles: dict | None, stances: list[dict] | None) -> Motion:
    """The motion carrying its clip's rig roles and key-time overrides in `meta` for the pipeline."""
    meta = dict(motion.meta)
    if roles:
        meta["roles"] = roles
    if stances is not None:
        meta["stances"] = stances
    return Motion(motion.skeleton, motion.frame_time, motion.channels, name=motion.name, meta=meta)
