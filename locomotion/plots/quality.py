"""The report's naturalness measures (its "quality" block): input, sources and output side by side,
the phase factors of the transfer, and the warnings in words."""
from __future__ import annotations

import textwrap

import numpy as np

from locomotion.errors import PlotError
from locomotion.plots.style import ROLE_COLOURS, new_figure

# (key, sub-key or None, title, y label)
MEASURES = (
    ("max_frame_change_ratio", None, "largest frame change", "× the median frame change"),
    ("arm_leg_correlation", "left", "left arm swing vs right leg", "correlation"),
    ("arm_leg_correlation", "right", "right arm swing vs left leg", "correlation"),
    ("head_orientation_range_deg", None, "head orientation range", "degrees"),
    ("hinge_violations", "count", "elbows / knees bent backwards", "frames"),
    ("joint_range_violations", "count", "joint axes out of range", "joint axes"),
    ("pelvis_speed", "peak", "pelvis peak ground speed", "leg lengths / s"),
    ("pelvis_speed", "variation", "pelvis speed variation", "std / mean"),
    ("largest_angular_acceleration", "knee", "largest knee acceleration", "degrees / s²"),
    ("largest_angular_acceleration", "elbow", "largest elbow acceleration", "degrees / s²"),
    ("straightest_knee_deg", "left", "left knee at its straightest", "degrees bent"),
    ("straightest_knee_deg", "right", "right knee at its straightest", "degrees bent"),
    ("limp", None, "limp (stance shares apart)", "share of the cycle"),
)


def _value(measures: dict, key: str, sub: str | None):
    value = measures.get(key)
    if sub is not None:
        value = value.get(sub) if isinstance(value, dict) else None
    return None if value is None else float(value)


def _bars(axes, rows: list[tuple[str, str, dict]], key: str, sub: str | None, title: str, unit: str) -> None:
    for x, (role, name, measures) in enumerate(rows):
        value = _value(measures, key, sub)
        colour = ROLE_COLOURS[role]
        if value is None:
            axes.text(x, 0, "n/a", ha="center", va="bottom", fontsize="small")
            continue
        (bar,) = axes.bar(x, value, color=colour, width=0.7)
        bar.set_gid(f"measure-{key}{'-' + sub if sub else ''}-{x}")
        note = f"{value:.3g}"
        if sub == "count":
            worst = measures.get(key, {}).get("worst_deg")
            if worst:
                note += f"\n(worst {float(worst):.1f}°)"
        axes.annotate(note, (x, value), xytext=(0, 2), textcoords="offset points", ha="center", va="bottom",
                      fontsize="x-small")
    axes.set_xticks(range(len(rows)), [r for r, _n, _m in rows], fontsize="small")
    for label, (role, *_rest) in zip(axes.get_xticklabels(), rows):
        label.set_color(ROLE_COLOURS[role])
    axes.set_title(title, fontsize="medium")
    axes.set_ylabel(unit, fontsize="small")
    axes.margins(y=0.25)
    low, high = axes.get_ylim()
    values = [v for v in (_value(m, key, sub) for _r, _n, m in rows) if v is not None]
    if sub == "count" and max(values, default=0.0) == 0:
        axes.set_ylim(0.0, 1.0)
        axes.set_yticks([0, 1])
    else:
        axes.set_ylim(min(low, 0.0) if min(values, default=0.0) < 0 else 0.0, high)
    axes.tick_params(axis="y", labelsize="small")


def _phase_factors(axes, block: dict) -> None:
    factors = block.get("phase_factors") or {}
    axes.set_title("phase length, output / input", fontsize="medium")
    if not factors:
        axes.text(0.5, 0.5, "no phase factors", transform=axes.transAxes, ha="center")
        return
    names = list(factors)
    values = np.array([float(factors[n]) for n in names])
    low = (block.get("most_compressed") or {}).get("phase")
    high = (block.get("most_stretched") or {}).get("phase")
    colours = ["#d62728" if n == low else "#9467bd" if n == high else "#7f7f7f" for n in names]
    bars = axes.bar(range(len(names)), values, color=colours, width=0.7)
    for k, (bar, name) in enumerate(zip(bars, names)):
        bar.set_gid(f"phase-factor-{k}")
        axes.annotate(f"×{values[k]:.2f}", (k, values[k]), xytext=(0, 2), textcoords="offset points",
                      ha="center", va="bottom", fontsize="x-small")
    axes.axhline(1.0, color="black", linewidth=0.8, linestyle=":")
    axes.set_xticks(range(len(names)), [f"from {n}" for n in names], rotation=20, ha="right", fontsize="x-small")
    axes.set_ylabel("factor (1 = unchanged)", fontsize="small")
    axes.margins(y=0.25)
    axes.tick_params(axis="y", labelsize="small")
    axes.text(0.02, 0.97, "red: most compressed, purple: most stretched", transform=axes.transAxes, va="top",
              fontsize="x-small")


def _bare(name: str | None, role: str) -> str:
    """The clip name without the role word the quality block puts before it ("input walk_normal_001")."""
    name = name or ""
    return name[len(role) + 1:] if name.startswith(role + " ") else name


def quality_figure(report: dict, names: dict[str, str], size):
    """Bars of every measure for input, sources and output; phase factors; the warnings below."""
    block = report.get("quality")
    if not isinstance(block, dict) or not isinstance(block.get("output"), dict):
        raise PlotError("this report has no quality block (naturalness measures) to draw")
    rows = [("input", _bare(block.get("input", {}).get("name"), "input") or names.get("input", ""),
             block.get("input") or {})]
    rows += [("source", _bare(m.get("name"), "source") or names.get(f"source{k}", ""), m)
             for k, m in enumerate(block.get("sources") or [])]
    rows.append(("output", _bare(block["output"].get("name"), "output") or names.get("output", ""), block["output"]))
    figure = new_figure(size)
    panels = figure.subplots(3, 5).ravel()
    for axes, (key, sub, title, unit) in zip(panels, MEASURES):
        axes.set_gid(f"axes-{key}{'-' + sub if sub else ''}")
        _bars(axes, rows, key, sub, title, unit)
    panels[len(MEASURES)].set_gid("axes-phase-factors")
    _phase_factors(panels[len(MEASURES)], block)
    notes = panels[len(MEASURES) + 1]
    notes.set_gid("axes-warnings")
    notes.axis("off")
    warnings = block.get("warnings") or []
    text = "\n".join(textwrap.fill(f"• {w}", 38) for w in warnings) if warnings else "no warnings"
    notes.text(0.0, 1.0, "Warnings\n" + text, va="top", ha="left", fontsize="x-small",
               color="#b00000" if warnings else "#2ca02c", transform=notes.transAxes)
    listed = "   ".join(f"{role}: {name}" for role, name, _m in rows if name)
    figure.suptitle(f"Naturalness of the output against its input and timing sources\n{listed}", fontsize="medium")
    return figure
