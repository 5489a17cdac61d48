"""Plots of clips and of transfer / synthesize reports, as PNG or SVG bytes (matplotlib, Agg).

    render_clip_plot(motion, analysis, kind, fmt, name, size)      kinds: CLIP_KINDS
    render_report_plot(report, clips, kind, fmt, size)              kinds: REPORT_KINDS

`clips` maps roles to Motions or their Analyses (used as they are, not analysed again): "input",
"output", and the timing sources as "source0", "source1", ... ("source" also names the first). Which kinds a given report can draw: `report_kinds(report)`.
Every key-time mark, knot and footprint carries an SVG id (gid) so that tests and pages can find them.
"""
from __future__ import annotations

from locomotion.core.skeleton import Motion
from locomotion.errors import PlotError
from locomotion.gait.analysis import Analysis
from locomotion.plots.clips import Clips, analysis_of, clip_motion, display_names
from locomotion.plots.gait import curves_figure, gait_figure
from locomotion.plots.looped import looped_output
from locomotion.plots.report import report_figure
from locomotion.plots.style import DEFAULT_SIZE, FORMATS, check_format, to_bytes
from locomotion.plots.top_view import clip_path_figure

CLIP_KINDS = ("gait", "curves", "path")
REPORT_KINDS = ("gait", "curves", "phases", "upper-body", "warp", "path", "quality")

__all__ = ["CLIP_KINDS", "REPORT_KINDS", "FORMATS", "PlotError", "render_clip_plot", "render_report_plot",
           "report_kinds"]


def _clip_figure(motion: Motion, result: Analysis, kind: str, name: str, size, loop=None):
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
    result = analysis if analysis is not None else analysis_of(motion, f"clip {name or motion.name!r}")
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


def render_report_plot(report: dict, clips: Clips, kind: str, fmt: str,
                       size: tuple[int, int] = DEFAULT_SIZE, names: dict[str, str] | None = None) -> bytes:
    """One plot of a transfer or synthesize report with its clips, as PNG or SVG bytes.

    names: display names by role (default: each clip's `name`, then the report's "clips" paths).
    """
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
        motion, loop = looped_output(report, clip_motion(clips, "output", kind))
        result = analysis_of(motion, "output")
        return to_bytes(_clip_figure(motion, result, kind, display_names(report, clips, names)["output"], size,
                                     loop), fmt)
    return to_bytes(report_figure(report, clips, kind, display_names(report, clips, names), size), fmt)
