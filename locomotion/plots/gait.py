"""Plots of one clip's analysis: the gait diagram and the foot curves with their key times."""
from __future__ import annotations

import textwrap

import numpy as np
from matplotlib.lines import Line2D
from matplotlib.patches import Patch

from locomotion.gait.analysis import Analysis
from locomotion.gait.rig import SIDES
from locomotion.plots.style import (
    CYCLE_COLOUR,
    FOOT_COLOURS,
    KEY_MARKS,
    PHASE_NAMES,
    PHASE_SHADES,
    fit_title,
    new_figure,
    pixel_margins,
    seconds_axis,
)

KEY_KINDS = ("SS", "MS", "ES")


def key_gid(foot: str, kind: str, frame: int) -> str:
    """The SVG id of one key-time mark (one per stance and kind)."""
    return f"keytime-{foot}-{kind}-{frame}"


def _stance_keys(stance) -> dict[str, int]:
    return {"SS": stance.ss, "MS": stance.ms, "ES": stance.es}


def _cycle_span(result: Analysis, loop: tuple[int, int] | None) -> tuple[int, int] | None:
    if loop is not None:
        return loop
    return None if result.cycle is None else (result.cycle.start, result.cycle.end)


def _mark_cycle(axes, result: Analysis, gid: str | None, loop: tuple[int, int] | None) -> None:
    span = _cycle_span(result, loop)
    if span is None:
        return
    fps = result.fps
    band = axes.axvspan(span[0] / fps, span[1] / fps, color=CYCLE_COLOUR, alpha=0.08, zorder=0)
    if gid:
        band.set_gid(gid)


def _title(result: Analysis, name: str, what: str) -> str:
    motion = result.motion
    head = f"{what} of {name}" if name else what
    count = len(result.keytimes.stances)
    return f"{head}  ({motion.frame_count} frames at {motion.fps:.4g} fps, {count} stance{'' if count == 1 else 's'})"


def _cycle_note(result: Analysis, loop: tuple[int, int] | None) -> str:
    fps = result.fps
    if loop is not None:
        return textwrap.fill(f"the output loop cycle ({(loop[1] - loop[0]) / fps:.3f} s), shown between copies "
                             f"of itself", 60)
    cycle = result.cycle
    if cycle is None:
        return textwrap.fill(f"no loop cycle: {result.cycle_error}", 60)
    return (f"loop cycle: frames {cycle.start}-{cycle.end} ({cycle.frames / fps:.3f} s), "
            f"from the {cycle.foot} foot's stance {cycle.stance_index}")


def gait_figure(result: Analysis, name: str, size, loop: tuple[int, int] | None = None):
    """Stance bars per foot over time, shaded foot strike / foot flat / push off, SS/MS/ES marks, loop cycle."""
    figure = new_figure(size, layout=None)
    axes = figure.add_subplot()
    width_px = figure.get_figwidth() * figure.dpi
    legend_columns = 4 if width_px >= 1000 else 2
    title = fit_title(_title(result, name, "Gait diagram"), width_px)
    pixel_margins(figure, left=110, bottom=70 + 20 * (8 // legend_columns), top=25 + 18 * title.count("\n") + 18)
    axes.set_gid("axes-gait")
    fps = result.fps
    rows = {"left": 1.0, "right": 0.0}
    height = 0.5
    # Markers shrink on long clips so that a stance's SS, MS and ES stay apart.
    marker_size = float(np.clip(0.85 * width_px / max(result.motion.duration, 1e-9) * 0.08, 3.0, 8.0))
    for stance in result.keytimes.stances:
        y = rows[stance.foot]
        parts = (("FS", stance.ss, stance.ff), ("FF", stance.ff, stance.ho), ("PO", stance.ho, stance.es))
        for phase, start, stop in parts:
            if stop > start:
                axes.broken_barh([(start / fps, (stop - start) / fps)], (y - height / 2, height),
                                 facecolors=PHASE_SHADES[phase], edgecolor="none", zorder=2)
        axes.plot([stance.ss / fps, stance.es / fps], [y + height / 2] * 2, color=FOOT_COLOURS[stance.foot],
                  linewidth=2.5, solid_capstyle="butt", zorder=3)
        for kind, frame in _stance_keys(stance).items():
            marker, colour = KEY_MARKS[kind]
            (mark,) = axes.plot([frame / fps], [y], linestyle="none", marker=marker, markersize=marker_size,
                                markerfacecolor=colour, markeredgecolor="black", markeredgewidth=0.6, zorder=4)
            mark.set_gid(key_gid(stance.foot, kind, frame))
    _mark_cycle(axes, result, "loop-cycle", loop)
    axes.set_xlim(0.0, result.motion.frame_count / fps)
    axes.set_ylim(-0.6, 1.6)
    axes.set_yticks([1.0, 0.0], ["left foot", "right foot"])
    for label, foot in zip(axes.get_yticklabels(), ("left", "right")):
        label.set_color(FOOT_COLOURS[foot])
    axes.set_ylabel("stance (foot on the ground)")
    seconds_axis(axes)
    axes.set_title(title)
    if not result.keytimes.stances:
        axes.text(0.5, 0.5, textwrap.fill(f"no stance found: {result.keytimes.reason}", 80),
                  transform=axes.transAxes, ha="center", va="center")
    handles = [Patch(facecolor=PHASE_SHADES[p], label=PHASE_NAMES[p]) for p in PHASE_SHADES]
    handles += [Line2D([], [], linestyle="none", marker=m, markerfacecolor=c, markeredgecolor="black", label=k)
                for k, (m, c) in KEY_MARKS.items()]
    handles.append(Patch(facecolor=CYCLE_COLOUR, alpha=0.15, label=_cycle_note(result, loop)))
    figure.legend(handles=handles, loc="lower center", ncol=legend_columns, fontsize="small", frameon=False)
    return figure


def curves_figure(result: Analysis, name: str, size, loop: tuple[int, int] | None = None):
    """Ankle and toe heights (leg lengths) and speeds (leg lengths per second) of both feet, with key times."""
    figure = new_figure(size, layout=None)
    heights, speeds = figure.subplots(2, 1, sharex=True)
    title = fit_title(_title(result, name, "Foot curves"), figure.get_figwidth() * figure.dpi - 275)
    pixel_margins(figure, left=75, right=200, top=17 + 18 * (title.count("\n") + 1), bottom=50, between=12)
    heights.set_gid("axes-heights")
    speeds.set_gid("axes-speeds")
    fps = result.fps
    signals = result.keytimes.signals
    time = np.arange(result.motion.frame_count) / fps
    for foot in SIDES:
        signal = signals.get(foot)
        if signal is None:
            continue
        colour = FOOT_COLOURS[foot]
        heights.plot(time, signal.ankle_height, color=colour, linewidth=1.3, label=f"{foot} ankle")
        heights.plot(time, signal.toe_height, color=colour, linewidth=1.0, linestyle="--", label=f"{foot} toe")
        speeds.plot(time, signal.ankle_speed, color=colour, linewidth=1.3, label=f"{foot} ankle")
        speeds.plot(time, signal.toe_speed, color=colour, linewidth=1.0, linestyle="--", label=f"{foot} toe")
    for foot in SIDES:
        times = [frame / fps for s in result.keytimes.of_foot(foot) for frame in _stance_keys(s).values()]
        for axes in (heights, speeds):   # one collection per foot: hundreds of axvlines are slow
            axes.vlines(times, 0, 1, transform=axes.get_xaxis_transform(), colors=FOOT_COLOURS[foot],
                        linewidth=0.6, alpha=0.35, zorder=1)
    for stance in result.keytimes.stances:
        signal = signals[stance.foot]
        for kind, frame in _stance_keys(stance).items():
            marker, colour = KEY_MARKS[kind]
            (mark,) = heights.plot([frame / fps], [signal.ankle_height[frame]], linestyle="none", marker=marker,
                                   markersize=7, markerfacecolor=colour, markeredgecolor="black",
                                   markeredgewidth=0.6, zorder=4)
            mark.set_gid(key_gid(stance.foot, kind, frame))
    for axes, gid in ((heights, "loop-cycle"), (speeds, None)):
        _mark_cycle(axes, result, gid, loop)
        axes.grid(True, color="#e8e8e8", linewidth=0.6)
        axes.set_xlim(0.0, result.motion.frame_count / fps)
    heights.set_ylabel("height above ground (leg lengths)")
    speeds.set_ylabel("speed (leg lengths / s)")
    seconds_axis(speeds)
    heights.set_title(title)
    handles = heights.get_legend_handles_labels()[0]
    handles += [Line2D([], [], linestyle="none", marker=m, markerfacecolor=c, markeredgecolor="black",
                       label=f"{k} (on the ankle curve)") for k, (m, c) in KEY_MARKS.items()]
    figure.legend(handles=handles, loc="upper right", fontsize="small", frameon=False)
    speeds.text(0.01, 0.97, _cycle_note(result, loop), transform=speeds.transAxes, va="top", fontsize="small",
                color=CYCLE_COLOUR, zorder=6, bbox={"facecolor": "white", "alpha": 0.85, "edgecolor": "none"})
    return figure
