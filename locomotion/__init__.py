"""Temporal transfer of locomotion style for BVH motion capture.

The names below are the library's promise; everything else stays importable from its
subpackage (``locomotion.timing.warp.paced_warp``, ...) but may move between releases.

Data
    Motion, Skeleton        a clip: joint hierarchy and per-frame channels (core)
    Analysis                a clip read as a walk: rig, body measures, key times, loop cycle (gait)
    Cycle, KeyTimes, Stance, Rig

Input and output
    read_bvh, write_bvh, BvhLimits

Operations
    analyse                 rig, key times and loop cycle of a clip
    build_cycle, repeat     a seamless loop cycle, and copies of it end to end
    transfer                re-time a clip with the rhythm of others (TransferOptions)
    synthesize              walk re-timed cycles along a ground path (SynthesisOptions)
    synth_walk              synthetic walks whose key times are known

Errors
    LocomotionError         the root of every error the caller can cause; BvhError, RigError,
                            KeyTimeError, CycleError, TransferError, PathError, ScheduleError, PlotError

The names are loaded on first use, so ``import locomotion.client`` (the HTTP client) does not
pull numpy and scipy in.
"""
from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

_PUBLIC = {
    "Motion": "locomotion.core.skeleton",
    "Skeleton": "locomotion.core.skeleton",
    "Analysis": "locomotion.gait.analysis",
    "analyse": "locomotion.gait.analysis",
    "Cycle": "locomotion.gait.cycle",
    "build_cycle": "locomotion.gait.loop",
    "repeat": "locomotion.gait.cycle",
    "KeyTimes": "locomotion.gait.keytimes",
    "Stance": "locomotion.gait.keytimes",
    "Rig": "locomotion.gait.rig",
    "read_bvh": "locomotion.io.bvh",
    "write_bvh": "locomotion.io.bvh",
    "BvhLimits": "locomotion.io.bvh",
    "transfer": "locomotion.timing.transfer",
    "TransferOptions": "locomotion.timing.options",
    "synthesize": "locomotion.path.synthesize",
    "SynthesisOptions": "locomotion.path.options",
    "synth_walk": "locomotion.samples.synth",
    "LocomotionError": "locomotion.errors",
    "BvhError": "locomotion.errors",
    "RigError": "locomotion.errors",
    "KeyTimeError": "locomotion.errors",
    "CycleError": "locomotion.errors",
    "TransferError": "locomotion.errors",
    "PathError": "locomotion.errors",
    "ScheduleError": "locomotion.errors",
    "PlotError": "locomotion.errors",
}

__all__ = sorted(_PUBLIC)


def __getattr__(name: str) -> Any:
    module = _PUBLIC.get(name)
    if module is None:
        raise AttributeError(f"module 'locomotion' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value   # later look-ups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


if TYPE_CHECKING:  # for type checkers and IDEs, which do not run __getattr__
    from locomotion.core.skeleton import Motion, Skeleton
    from locomotion.errors import (BvhError, CycleError, KeyTimeError, LocomotionError, PathError, PlotError, RigError,
                                   ScheduleError, TransferError)
    from locomotion.gait.analysis import Analysis, analyse
    from locomotion.gait.cycle import Cycle, repeat
    from locomotion.gait.keytimes import KeyTimes, Stance
    from locomotion.gait.loop import build_cycle
    from locomotion.gait.rig import Rig
    from locomotion.io.bvh import BvhLimits, read_bvh, write_bvh
    from locomotion.path.options import SynthesisOptions
    from locomotion.path.synthesize import synthesize
    from locomotion.samples.synth import synth_walk
    from locomotion.timing.options import TransferOptions
    from locomotion.timing.transfer import transfer
