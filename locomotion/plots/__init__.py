"""Plots of clips and of transfer / synthesize reports, as PNG or SVG bytes (matplotlib, Agg).

    render_clip_plot(motion, analysis, kind, fmt, name, size)      kinds: CLIP_KINDS
    render_report_plot(report, clips, kind, fmt, size)              kinds: REPORT_KINDS

`clips` maps roles to motions: "input", "output", and the timing sources as "source0", "source1", ...
("source" also names the first). Which kinds a given report can draw: `report_kinds(report)`.
Every key-time mark, knot and footprint carries an SVG id (gid) so that tests and pages can find them.
"""
from __future__ import annotations

from locomotion.core.skeleton import Motion
from locomotion.errors import PlotError
from locomotion.gait.analysis import Analysis
from locomotion.plots.style import DEFAULT_SIZE, FORMATS, check_format, to_bytes

CLIP_KINDS = ("gait", "curves", "path")
REPORT_KINDS = ("gait", "curves", "phases", "upper-body", "warp", "path", "quality")

__all__ = ["CLIP_KINDS", "REPORT_KINDS", "FORMATS", "PlotError", "render_clip_plot", "render_report_plot",
           "report_kinds"]


def _analysis_of(motion: Motion, what: str) -> Analysis:
    from locomotion.gait.analysis import analyse
    try:
        return analyse(motion)
    except (KeyError, ValueError) as error:  # RigError and bad key-time overrides are ValueErrors
        raise PlotError(f"cannot analyse the {what}: {error}") from None


def _clip_figure(motion: Motion, result: Analysis, kind: str, name: str, size, loop=None):
    from locomotion.plots.gait import curves_figure, gait_figure
    from locomotion.plots.top_view import clip_path_figure
    if kind == "gait":
        return gait_figure(result, name, size, loop)
    if kind == "curves":
        return curves_figure(result, name, size, loop)
    return clip_path_figure(result, name, size)


def render_clip_plot(motion: Motion, analysis: Analysis | None, kind: str, fmt: str, name: str = "",
                     size: tuple[int, int] = DEFAULT_SIZE) -> bytes:
    """One plot of a clip (`analysis` is its Analysis, computed here when None), as PNG or SVG bytes."""
    if kind not in CLIP_KINDS:
        raise PlotError(f"unknown clip plot {kind!r}; clip plots: {', '.join(CLIP_KINDS)}")
    fmt = check_format(fmt)
    result = analysis if analysis is not None else _analysis_of(motion, f"clip {name or motion.name!r}")
    return to_bytes(_clip_figure(motion, result, kind, name or motion.name, size), fmt)


def report_kinds(report: dict) -> tuple[str, ...]:
    """The kinds this report can draw (given its clips): transfer reports all but maybe quality,
    synthesize reports gait, curves, path (and quality when they have it)."""
    kinds = ["gait", "curves"]
    if "labels" in report and "input_phases" in report:
        kinds += ["phases", "upper-body", "warp"]
    kinds.append("path")
    if isinstance(report.get("quality"), dict):
        kinds.append("quality")
    return tuple(k for k in REPORT_KINDS if k in kinds)


def render_report_plot(report: dict, clips: dict[str, Motion], kind: str, fmt: str,
                       size: tuple[int, int] = DEFAULT_SIZE, names: dict[str, str] | None = None) -> bytes:
    """One plot of a transfer or synthesize report with its clips, as PNG or SVG bytes.

    names: display names by role (default: each clip's `name`, then the report's "clips" paths).
    """
    from locomotion.plots.report import report_figure
    if kind not in REPORT_KINDS:
        raise PlotError(f"unknown report plot {kind!r}; report plots: {', '.join(REPORT_KINDS)}")
    fmt = check_format(fmt)
    if not isinstance(report, dict):
        raise PlotError("the report must be a JSON object (a transfer or synthesize report)")
    available = report_kinds(report)
    if kind not in available:
        what = "quality block" if kind == "quality" else "phase data (it is not a transfer report)"
        raise PlotError(f"this report has no {what}, so it cannot draw {kind!r}; it can draw "
                        f"{', '.join(available)}")
    if kind in ("gait", "curves"):
        from locomotion.plots.looped import looped_output
        motion, loop = looped_output(report, _clip(clips, "output", kind))
        result = _analysis_of(motion, "output")
        return to_bytes(_clip_figure(motion, result, kind, _names(report, clips, names)["output"], size, loop), fmt)
    return to_bytes(report_figure(report, clips, kind, _names(report, clips, names), size), fmt)


def _clip(clips: dict[str, Motion], role: str, kind: str) -> Motion:
    motion = clips.get(role) or (clips.get("source") if role == "source0" else None)
    if motion is None:
        raise PlotError(f"the {kind!r} plot needs the {role} clip, which was not given")
    return motion


def _names(report: dict, clips: dict[str, Motion], names: dict[str, str] | None) -> dict[str, str]:
    from pathlib import PurePath
    given = dict(names or {})
    paths = report.get("clips") if isinstance(report.get("clips"), dict) else {}
    sources = paths.get("timing") or []
    if isinstance(sources, dict):
        sources = list(sources.values())
    out = {}
    count = max(len(report.get("weights") or []), len(sources), 1)
    for role in ["input", "output"] + [f"source{k}" for k in range(count)]:
        path = paths.get(role) if role in ("input", "output") else (
            sources[int(role[6:])] if int(role[6:]) < len(sources) else None)
        motion = clips.get(role) or (clips.get("source") if role == "source0" else None)
        out[role] = (given.get(role) or (motion.name if motion is not None and motion.name else None)
                     or (PurePath(path).stem if isinstance(path, str) else ""))
    return out
