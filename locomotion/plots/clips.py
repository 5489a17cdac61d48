"""The clips a plot draws, by role ("input", "output", "source0", ...; "source" also names the first).

A role maps to a Motion or to its Analysis; an Analysis given (stored at upload, or kept from the
transfer) is drawn from as it is, and a Motion is analysed here once.
"""
from __future__ import annotations

from collections.abc import Mapping
from pathlib import PurePath

from locomotion.core.skeleton import Motion
from locomotion.errors import PlotError
from locomotion.gait.analysis import Analysis, analyse

Clip = Motion | Analysis
Clips = Mapping[str, Clip]


def given(clips: Clips, role: str) -> Clip | None:
    """The clip given for `role`, or None."""
    return clips.get(role) or (clips.get("source") if role == "source0" else None)


def motion_of(clip: Clip) -> Motion:
    return clip.motion if isinstance(clip, Analysis) else clip


def clip_motion(clips: Clips, role: str, kind: str) -> Motion:
    """The Motion of `role`, or PlotError saying which plot needs it."""
    clip = given(clips, role)
    if clip is None:
        raise PlotError(f"the {kind!r} plot needs the {role} clip, which was not given")
    return motion_of(clip)


def analysis_of(clip: Clip, what: str) -> Analysis:
    """The clip's analysis: an Analysis as it is, a Motion analysed (errors name `what`)."""
    return analyse(clip, what=f"the {what}")


def clip_analysis(clips: Clips, role: str, kind: str) -> Analysis:
    """The analysis of `role` (see analysis_of), or PlotError when the clip was not given."""
    clip = given(clips, role)
    if clip is None:
        raise PlotError(f"the {kind!r} plot needs the {role} clip, which was not given")
    return analysis_of(clip, role)


def display_names(report: dict, clips: Clips, names: Mapping[str, str] | None) -> dict[str, str]:
    """Display names by role: the caller's, else each clip's own name, else the report's "clips" paths."""
    chosen = dict(names or {})
    paths = report.get("clips") if isinstance(report.get("clips"), dict) else {}
    sources = paths.get("timing") or []
    if isinstance(sources, dict):
        sources = list(sources.values())
    out = {}
    count = max(len(report.get("weights") or []), len(sources), 1)
    for role in ["input", "output"] + [f"source{k}" for k in range(count)]:
        path = paths.get(role) if role in ("input", "output") else (
            sources[int(role[6:])] if int(role[6:]) < len(sources) else None)
        clip = given(clips, role)
        motion = motion_of(clip) if clip is not None else None
        out[role] = (chosen.get(role) or (motion.name if motion is not None and motion.name else None)
                     or (PurePath(path).stem if isinstance(path, str) else ""))
    return out
