"""Top view of the ground: the wanted path, the root track and the footprints, in leg lengths."""
from __future__ import annotations

from pathlib import PurePath

import numpy as np
from matplotlib.lines import Line2D

from locomotion.gait.analysis import Analysis
from locomotion.gait.rig import foot_positions
from locomotion.plots.style import FOOT_COLOURS, ROLE_COLOURS, SEGMENT_PALETTE, fit_title, new_figure, pixel_margins

AXES = "xyz"


def _screen_axes(result: Analysis) -> tuple[int, int, bool]:
    """The two ground axes drawn right and up, and whether the second must be flipped so that the
    picture is seen from above (not mirrored)."""
    body = result.body
    first, second = body.ground_axes
    normal = np.cross(np.eye(3)[first], np.eye(3)[second])
    return first, second, bool(normal @ body.up < 0)


def draw_track(axes, result: Analysis, role: str, label: str, footprints: bool = True) -> np.ndarray:
    """Root track and footprints of one clip on `axes`; returns the (F, 2) track in leg lengths."""
    first, second, flip = _screen_axes(result)
    leg = result.body.leg_length
    sign = -1.0 if flip else 1.0
    root = result.pose.positions[:, result.rig["pelvis"]]
    track = np.stack([root[:, first], sign * root[:, second]], axis=1) / leg
    axes.plot(track[:, 0], track[:, 1], color=ROLE_COLOURS[role], linewidth=1.4, label=f"root track, {label}")
    axes.plot(*track[0], marker="o", color=ROLE_COLOURS[role], markersize=6)
    axes.plot(*track[-1], marker="s", color=ROLE_COLOURS[role], markersize=6)
    if not footprints:
        return track
    for foot in ("left", "right"):
        ankle, toe = foot_positions(result.motion, result.pose, result.rig, foot)
        for stance in result.keytimes.of_foot(foot):
            k = stance.ms
            ends = np.array([[ankle[k, first], sign * ankle[k, second]], [toe[k, first], sign * toe[k, second]]]) / leg
            (print_,) = axes.plot(ends[:, 0], ends[:, 1], color=FOOT_COLOURS[foot], linewidth=4,
                                  solid_capstyle="round", alpha=0.8)
            print_.set_gid(f"footprint-{role}-{foot}-{k}")
    return track


def _finish(axes, result: Analysis, title: str) -> None:
    first, second, flip = _screen_axes(result)
    axes.set_aspect("equal", adjustable="datalim")
    axes.set_xlabel(f"{AXES[first]} (leg lengths)")
    axes.set_ylabel(f"{'-' if flip else ''}{AXES[second]} (leg lengths)")
    axes.grid(True, color="#e8e8e8", linewidth=0.6)
    axes.set_title(title)
    handles = axes.get_legend_handles_labels()[0]
    handles += [Line2D([], [], color=FOOT_COLOURS[f], linewidth=4, label=f"{f} footprint (at mid-stance)")
                for f in ("left", "right")]
    handles += [Line2D([], [], linestyle="none", marker="o", color="grey", label="start"),
                Line2D([], [], linestyle="none", marker="s", color="grey", label="end")]
    axes.legend(handles=handles, loc="best", fontsize="small")


def clip_path_figure(result: Analysis, name: str, size):
    """A clip's root track and footprints seen from above."""
    figure = new_figure(size, layout=None)
    axes = figure.add_subplot()
    pixel_margins(figure, left=75)
    axes.set_gid("axes-path")
    draw_track(axes, result, "input", name or "clip")
    _finish(axes, result, fit_title(f"Top view of {name}" if name else "Top view", figure.get_figwidth() * figure.dpi))
    return figure


def _timing_label(segment: dict) -> str:
    """A schedule segment's timing by clip name (file stems, not whole paths)."""
    sources = segment.get("sources") or []
    stems = [(PurePath(str(s.get("clip", ""))).stem, s.get("weight", 1.0)) for s in sources]
    if len(stems) == 1:
        return stems[0][0]
    return " + ".join(f"{w:g} {name}" for name, w in stems) if stems else str(segment.get("timing", ""))


def report_path_figure(report: dict, output: Analysis, names: dict[str, str], size):
    """The path a synthesize report asked for, the output's root track and footprints, and where each
    schedule segment starts."""
    figure = new_figure(size)
    axes = figure.add_subplot()
    axes.set_gid("axes-path")
    first, second, flip = _screen_axes(output)
    leg = output.body.leg_length
    sign = -1.0 if flip else 1.0
    wanted = (report.get("ground_path") or {}).get("points")
    if wanted:
        points = np.asarray(wanted, dtype=float)
        (line,) = axes.plot(points[:, first] / leg, sign * points[:, second] / leg, color="black",
                            linestyle=(0, (4, 4)), linewidth=1.0, label="wanted path", zorder=4)
        line.set_gid("wanted-path")
    track = draw_track(axes, output, "output", names.get("output", ""))
    for k, segment in enumerate(report.get("segments") or []):
        start = int(segment["frames"][0])
        if start >= len(track):
            continue
        colour = SEGMENT_PALETTE[k % len(SEGMENT_PALETTE)]
        (mark,) = axes.plot(*track[start], marker="D", markersize=9, color=colour, markeredgecolor="black")
        mark.set_gid(f"segment-{k}")
        axes.annotate(f"segment {k}: {_timing_label(segment)}", track[start], xytext=(8, 8),
                      textcoords="offset points", fontsize="small",
                      bbox={"boxstyle": "round", "facecolor": colour, "alpha": 0.7, "edgecolor": "none"})
    title = "Top view of the path walked"
    if names.get("output"):
        title += f" by {names['output']}"
    if "path_error" in report:
        title += f"  (mean distance to the path {report['path_error']['mean_legs']:.3g} leg lengths)"
    _finish(axes, output, title)
    return figure
