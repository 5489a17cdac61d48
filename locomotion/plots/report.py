"""Plots of a transfer report: phase shares (paper Fig. 4) and the time warp with its key-time knots;
and the dispatch of every report plot that needs more than the output clip."""
from __future__ import annotations

import numpy as np

from locomotion.errors import PlotError
from locomotion.plots.clips import Clips, clip_analysis, clip_motion
from locomotion.plots.quality import quality_figure
from locomotion.plots.top_view import report_path_figure
from locomotion.plots.upper_body import upper_body_figure
from locomotion.plots.style import FOOT_COLOURS, ROLE_COLOURS, new_figure, role_label, seconds_axis

PHASE_PALETTE = ("#8dd3c7", "#bebada", "#fb8072", "#80b1d3", "#fdb462", "#b3de69", "#fccde5", "#d9d9d9")


def report_figure(report: dict, clips: Clips, kind: str, names: dict[str, str], size):
    """The figure of one report plot other than gait and curves."""
    if kind == "phases":
        return phases_figure(report, names, size)
    if kind == "warp":
        return warp_figure(report, clips, names, size)
    if kind == "upper-body":
        return upper_body_figure(report, clips, names, size)
    if kind == "quality":
        return quality_figure(report, names, size)
    return report_path_figure(report, clip_analysis(clips, "output", kind), names, size)


def phase_names(labels: list[str]) -> list[str]:
    """Phase i runs from key time i to key time i + 1 (the last back to the first)."""
    return [f"{a}→{labels[(k + 1) % len(labels)]}" for k, a in enumerate(labels)]


def _source_name(names: dict[str, str], report: dict) -> str:
    count = len(report.get("weights") or [1])
    listed = [names.get(f"source{k}", "") for k in range(count)]
    return " + ".join(n for n in listed if n) if count > 1 else listed[0]


def _numbers(report: dict, key: str, count: int):
    values = report.get(key)
    if not isinstance(values, list) or len(values) != count or any(v is None for v in values):
        return None
    return np.asarray(values, dtype=float)


def phases_figure(report: dict, names: dict[str, str], size):
    """Share of the cycle each phase takes in the input, the timing source(s) and the output."""
    labels = list(report["labels"])
    count = len(labels)
    rows = [("input", names.get("input", ""), _numbers(report, "input_phases", count), report.get("input_fps"))]
    sources = _numbers(report, "source_phases", count)
    if sources is not None:
        fps = (report.get("source_fps") or [None])[0] if len(report.get("weights") or []) == 1 else report.get("output_fps")
        rows.append(("source", _source_name(names, report), sources, fps))
    output = _numbers(report, "output_phases", count)
    measured = output is not None
    if output is None:
        output = _numbers(report, "target_phases", count)
    rows.append(("output", names.get("output", ""), output, report.get("output_fps")))
    rows = [r for r in rows if r[2] is not None and r[2].sum() > 0]
    if not rows:
        raise PlotError("the report has no phase lengths to draw")

    figure = new_figure(size)
    axes = figure.add_subplot()
    axes.set_gid("axes-phases")
    phases = phase_names(labels)
    ticks = []
    for y, (role, name, lengths, fps) in enumerate(reversed(rows)):
        shares = lengths / lengths.sum()
        left = np.concatenate([[0.0], np.cumsum(shares)[:-1]])
        for k, (share, start) in enumerate(zip(shares, left)):
            (bar,) = axes.barh(y, share, left=start, height=0.6, color=PHASE_PALETTE[k % len(PHASE_PALETTE)],
                               edgecolor="white", linewidth=1.0, label=phases[k] if y == 0 else None)
            bar.set_gid(f"phase-{role}-{k}")
            if share > 0.04:
                axes.text(start + share / 2, y, f"{100 * share:.1f}%", ha="center", va="center", fontsize="small")
        seconds = f", {lengths.sum() / fps:.3f} s" if fps else ""
        suffix = " (measured)" if role == "output" and measured else (" (planned)" if role == "output" else "")
        ticks.append(f"{role_label(role, name)}{suffix}\n{int(round(lengths.sum()))} frames{seconds}")
    axes.set_yticks(range(len(rows)), ticks)
    for label, (role, *_rest) in zip(axes.get_yticklabels(), reversed(rows)):
        label.set_color(ROLE_COLOURS[role])
    axes.set_xlim(0.0, 1.0)
    axes.set_xlabel("share of the loop cycle")
    axes.xaxis.set_major_formatter(lambda v, _pos: f"{100 * v:.0f}%")
    how = f"{report.get('method', 'ratio')} transfer" if sources is not None else "phase edit of the input's own timing"
    axes.set_title(f"Phase shares of the loop cycle ({how})")
    axes.legend(title="phase (from key time to key time)", loc="upper center", bbox_to_anchor=(0.5, -0.12),
                ncol=min(count, 6), fontsize="small", frameon=False)
    return figure


def _input_key_frames(report: dict, labels: list[str]) -> list[float]:
    keys = {f"{k['kind']}_{k['foot'][0].upper()}": float(k["frame"])
            for k in (report.get("input_cycle") or {}).get("keytimes", [])}
    missing = [x for x in labels if x not in keys]
    if missing:
        raise PlotError(f"the report's input cycle has no key time {', '.join(missing)}")
    return [keys[x] for x in labels]


def warp_figure(report: dict, clips: Clips, names: dict[str, str], size):
    """Output time against input time over one loop cycle, with the key-time knots of the warp."""
    labels = list(report["labels"])
    input_fps = report.get("input_fps") or (clip_motion(clips, "input", "warp").fps if clips.get("input") is not None else None)
    output_fps = report.get("output_fps")
    cycle = report.get("input_cycle") or {}
    if not input_fps or not output_fps or "frames" not in cycle:
        raise PlotError("the report lacks the input fps, output fps or input cycle the warp plot needs")
    n_in, n_out = float(cycle["frames"]), float(report["output_frames"])
    knots_in = np.array(_input_key_frames(report, labels) + [n_in])
    knots_out = np.array(list(report["target_keytimes"]) + [n_out], dtype=float)
    warp = report.get("time_warp")
    if warp:
        warp = np.asarray(warp, dtype=float)
        out_frames = np.arange(warp.size, dtype=float)
    else:  # older reports: the ratio warp is piecewise linear between the knots
        warp, out_frames = knots_in, knots_out

    figure = new_figure(size)
    axes = figure.add_subplot()
    axes.set_gid("axes-warp")
    for k, (a, b) in enumerate(zip(knots_in[:-1], knots_in[1:])):
        axes.axvspan(a / input_fps, b / input_fps, color=PHASE_PALETTE[k % len(PHASE_PALETTE)], alpha=0.25,
                     zorder=0, linewidth=0)
    axes.plot([0, n_in / input_fps], [0, n_out / output_fps], color="#999999", linestyle=":", linewidth=1.2,
              label="uniform re-timing (every phase scaled alike)")
    (curve,) = axes.plot(warp / input_fps, out_frames / output_fps, color=ROLE_COLOURS["output"], linewidth=2,
                         label=f"time warp of {names.get('output') or 'the output'}")
    curve.set_gid("warp-curve")
    for side in ("left", "right"):
        leg = (report.get("leg_warps") or {}).get(side)
        if leg:
            # Played modulo the cycle: a break where it wraps.
            played = np.mod(np.asarray(leg, dtype=float), n_in)
            times = np.arange(played.size, dtype=float)
            wraps = np.flatnonzero(np.diff(played) < 0) + 1
            x, y = np.insert(played, wraps, np.nan), np.insert(times, wraps, np.nan)
            (line,) = axes.plot(x / input_fps, y / output_fps, color=FOOT_COLOURS[side], linewidth=1.2, linestyle="--",
                                label=f"{side} leg's own warp (its contact at the source's share)")
            line.set_gid(f"leg-warp-{side}")
    for label, x, y in zip(labels, knots_in, knots_out):
        (knot,) = axes.plot([x / input_fps], [y / output_fps], linestyle="none", marker="o", markersize=8,
                            markerfacecolor="white", markeredgecolor="black", zorder=5, clip_on=False)
        knot.set_gid(f"knot-{label}")
        axes.annotate(label, (x / input_fps, y / output_fps), xytext=(-6, 8), textcoords="offset points",
                      ha="right", fontsize="small")
    measured = report.get("output_keytimes") or []
    for label, x, y in zip(labels, knots_in, measured):
        if y is not None:
            (mark,) = axes.plot([x / input_fps], [y / output_fps], linestyle="none", marker="x", markersize=7,
                                color="#d62728", zorder=6)
            mark.set_gid(f"measured-{label}")
    axes.plot([], [], linestyle="none", marker="o", markerfacecolor="white", markeredgecolor="black",
              label={"ratio": "key-time knot (Eq. 1 target)", "arclength": "key-time knot (where the arc-length "
                     "warp puts it)"}.get(report.get("method", "ratio"), "key-time knot (its target on the warp that "
                                                                          "places it)"))
    if any(v is not None for v in measured):
        axes.plot([], [], linestyle="none", marker="x", color="#d62728", label="key time measured on the output")
    axes.set_xlim(0, n_in / input_fps)
    axes.set_ylim(0, n_out / output_fps)
    seconds_axis(axes, f"input time in the loop cycle (s) — {names.get('input') or 'input'}")
    axes.set_ylabel("output time (s)")
    axes.grid(True, color="#e8e8e8", linewidth=0.6)
    sources = _source_name(names, report)
    axes.set_title(f"Time warp: {names.get('input') or 'input'} re-timed"
                   + (f" like {sources}" if sources else "") + f" ({report.get('method', 'ratio')})")
    axes.legend(loc="upper left", fontsize="small")
    return figure
