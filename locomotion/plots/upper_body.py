"""Upper-body succession (paper Fig. 5-6): each pair's child rotation curve in the input, the timing
source(s) and the output over one loop cycle, with the parent's peak, the shift and the scale."""
from __future__ import annotations

import numpy as np

from locomotion.core.quat import continuous
from locomotion.core.skeleton import Motion
from locomotion.errors import PlotError
from locomotion.gait.analysis import analyse
from locomotion.gait.curves import joint_curve
from locomotion.plots.clips import Clip, Clips, clip_motion, given, motion_of
from locomotion.plots.style import ROLE_COLOURS, SOURCE_STYLES, fit_title, new_figure, role_label

MAX_PANELS = 12


def _cycle_rotations(clip: Clip, row: dict) -> np.ndarray:
    """Local rotations (N, J, 4) of the loop cycle the report names: the cycle the transfer built (it
    blends the seam), built again from the clip's analysis (a given Analysis is not detected again);
    the raw frames if that finds another cycle."""
    motion = motion_of(clip)
    start, end = int(row["start"]), int(row["end"])
    if not 0 <= start < end <= motion.frame_count:
        raise PlotError(f"clip {motion.name!r} has {motion.frame_count} frames, not the cycle {start}-{end} "
                        f"the report names: is it the clip the report was made from?")
    rotations = motion.rotations[start:end]
    try:
        cycle = analyse(clip, start_stance=row.get("stance_index"), foot=row.get("foot")).cycle
    except (KeyError, ValueError):
        cycle = None
    if cycle is not None and (cycle.start, cycle.end) == (start, end):
        rotations = cycle.motion.rotations
    return continuous(np.array(rotations), axis=0)


def _curves(rotations: np.ndarray, parent: int, child: int, axes: dict | None):
    """(parent curve, child curve) in degrees; `axes` fixes the projections (else each joint's own)."""
    out = []
    for joint in (parent, child):
        curve = joint_curve(rotations[:, joint], None if axes is None else axes.get(joint))
        out.append(curve)
    return out


def _oriented(quaternions: np.ndarray, reference: np.ndarray | None):
    """The joint's own curve, its sign turned to agree with `reference` (the input's axis) when given."""
    curve = joint_curve(quaternions)
    if reference is not None and np.dot(curve.axis, reference) < 0:
        curve = joint_curve(quaternions, -curve.axis)
    return curve


def _index(motion: Motion, name: str, what: str) -> int:
    try:
        return motion.skeleton.index(name)
    except KeyError:
        raise PlotError(f"the {what} clip has no joint {name!r} the report names") from None


def upper_body_figure(report: dict, clips: Clips, names: dict[str, str], size):
    """One panel per upper-body pair (at most MAX_PANELS): child rotation against cycle fraction."""
    rows = [r for r in report.get("upper_body") or [] if r.get("child")]
    if not rows:
        joints = [r for r in report.get("upper_body") or [] if "phase_input" in r]
        if joints:
            return joint_phase_figure(report, clips, names, size, joints)
        raise PlotError("the report has no upper-body pairs to draw")
    rows = rows[:MAX_PANELS]
    source_count = len(report.get("weights") or [])
    input_motion, output = clip_motion(clips, "input", "upper-body"), clip_motion(clips, "output", "upper-body")
    input_rot = _cycle_rotations(given(clips, "input"), report["input_cycle"])
    output_rot = continuous(np.array(output.rotations[:int(report["output_frames"])]), axis=0)
    sources = []
    for k in range(source_count):
        clip = given(clips, f"source{k}")
        if clip is not None:
            sources.append((k, motion_of(clip), _cycle_rotations(clip, report["source_cycles"][k])))

    columns = 3 if len(rows) > 4 else 2 if len(rows) > 1 else 1
    lines = -(-len(rows) // columns)
    figure = new_figure(size)
    panels = np.atleast_1d(figure.subplots(lines, columns, squeeze=False).ravel())
    for axes, row in zip(panels, rows):
        parent = _index(input_motion, row["parent"], "input")
        child = _index(input_motion, row["child"], "input")
        axes.set_gid(f"axes-pair-{row['child']}")
        parent_in, child_in = _curves(input_rot, parent, child, None)
        fixed = {parent: parent_in.axis, child: child_in.axis}
        series = [("input", "-", input_rot.shape[0], parent_in, child_in)]
        for k, motion, rotations in sources:
            joints = (row.get("source_joints") or [None] * (k + 1))[k]
            if not joints:
                continue
            sp, sc = _index(motion, joints[0], f"source {k}"), _index(motion, joints[1], f"source {k}")
            same = motion.skeleton.same_layout(input_motion.skeleton)
            pc = [_oriented(rotations[:, j], fixed[mine] if same else None) for j, mine in ((sp, parent), (sc, child))]
            series.append((f"source{k}", SOURCE_STYLES[k % len(SOURCE_STYLES)], rotations.shape[0], *pc))
        series.append(("output", "-", output_rot.shape[0], *_curves(output_rot, parent, child, fixed)))
        for role, style, frames, parent_curve, child_curve in series:
            colour = ROLE_COLOURS["source" if role.startswith("source") else role]
            phase = np.arange(frames) / frames
            axes.plot(phase, np.degrees(child_curve.curve), color=colour, linestyle=style, linewidth=1.5,
                      label=role_label("source" if role.startswith("source") else role, names.get(role, "")))
            peak = (child_curve.peak % frames) / frames
            (mark,) = axes.plot([peak], [np.degrees(np.interp(child_curve.peak % frames, np.arange(frames),
                                                              child_curve.curve))],
                                marker="o", color=colour, markeredgecolor="black", linestyle="none", zorder=5)
            mark.set_gid(f"peak-{role}-{row['child']}")
            parent_peak = (parent_curve.peak % frames) / frames
            # The succession offset (child peak after the parent's, a wrapped share of the cycle) as an
            # arrow from the parent's peak to the child's, at the height of the child's peak.
            offset = (peak - parent_peak + 0.5) % 1.0 - 0.5
            level = mark.get_ydata()[0]
            arrow = axes.annotate("", xy=(parent_peak + offset, level), xytext=(parent_peak, level),
                                  arrowprops={"arrowstyle": "->", "color": colour, "linewidth": 1.0,
                                              "shrinkA": 0, "shrinkB": 4})
            arrow.set_gid(f"offset-{role}-{row['child']}")
            (tick,) = axes.plot([parent_peak], [0.0], marker="|", markersize=14, markeredgewidth=2, color=colour,
                                transform=axes.get_xaxis_transform(), clip_on=False, linestyle="none")
            tick.set_gid(f"parent-peak-{role}-{row['child']}")
        shift = int(row.get("shift_frames") or 0)
        scale = float(row.get("scale") or 1.0)
        axes.set_title(f"{row['child']} (parent {row['parent']})\nshift {shift:+d} frames "
                       f"({shift / max(output_rot.shape[0], 1):+.2f} cycle), scale ×{scale:.2f}", fontsize="medium")
    return _finished(figure, panels, len(rows), lines, columns, "loop cycle (fraction)",
                     "Upper-body succession: child joint curves (dot: the child's peak; tick at the bottom: the "
                     "parent's peak; arrow: parent's peak to child's)")


def _finished(figure, panels, used: int, lines: int, columns: int, xlabel: str, title: str):
    """Common panel styling, the shared axis labels, one legend below and the title."""
    for axes in panels[:used]:
        axes.set_xlim(0, 1)
        axes.grid(True, color="#e8e8e8", linewidth=0.6)
        axes.tick_params(labelsize="small")
    for axes in panels[used:]:
        axes.set_visible(False)
    figure.supylabel("rotation about the joint's main swing axis, from its mean (degrees)", fontsize="medium")
    for axes in panels[(lines - 1) * columns:]:
        axes.set_xlabel(xlabel)
    handles, labels = panels[0].get_legend_handles_labels()
    figure.legend(handles, labels, loc="outside lower center", ncol=len(labels), fontsize="small")
    figure.suptitle(fit_title(title, figure.get_figwidth() * figure.dpi))
    return figure


def _source_cycles(report: dict, clips: Clips) -> list[tuple[int, Motion, np.ndarray]]:
    """(index, clip, loop-cycle rotations) of each timing source the caller gave."""
    out = []
    for k in range(len(report.get("weights") or [])):
        clip = given(clips, f"source{k}")
        if clip is not None:
            out.append((k, motion_of(clip), _cycle_rotations(clip, report["source_cycles"][k])))
    return out


def joint_phase_figure(report: dict, clips: Clips, names: dict[str, str], size, rows: list[dict]):
    """The natural upper-body step (coordination.py): one panel per joint, its curve in input, source(s) and
    output over the loop cycle, the dominant-harmonic phase of input and source as vertical lines, and the
    shift and scale applied (or why the joint was left alone). Moving joints first."""
    rows = sorted(rows, key=lambda r: r.get("limited_by") == "still")[:MAX_PANELS]
    input_motion, output = clip_motion(clips, "input", "upper-body"), clip_motion(clips, "output", "upper-body")
    input_rot = _cycle_rotations(given(clips, "input"), report["input_cycle"])
    output_rot = continuous(np.array(output.rotations[:int(report["output_frames"])]), axis=0)
    sources = _source_cycles(report, clips)
    columns = 3 if len(rows) > 4 else 2 if len(rows) > 1 else 1
    lines = -(-len(rows) // columns)
    figure = new_figure(size)
    panels = np.atleast_1d(figure.subplots(lines, columns, squeeze=False).ravel())
    for axes, row in zip(panels, rows):
        name = row["joint"]
        joint = _index(input_motion, name, "input")
        axes.set_gid(f"axes-joint-{name}")
        reference = joint_curve(input_rot[:, joint])
        series = [("input", "-", reference)]
        for k, motion, rotations in sources:
            if name in motion.skeleton.names:
                same = motion.skeleton.same_layout(input_motion.skeleton)
                series.append((f"source{k}", SOURCE_STYLES[k % len(SOURCE_STYLES)],
                               _oriented(rotations[:, motion.skeleton.index(name)], reference.axis if same else None)))
        series.append(("output", "-", joint_curve(output_rot[:, joint], reference.axis)))
        for role, style, curve in series:
            colour = ROLE_COLOURS["source" if role.startswith("source") else role]
            phase = np.arange(curve.curve.size) / curve.curve.size
            axes.plot(phase, np.degrees(curve.curve), color=colour, linestyle=style, linewidth=1.5,
                      label=role_label("source" if role.startswith("source") else role, names.get(role, "")))
        for role, key in (("input", "phase_input"), ("source", "phase_source")):
            if row.get(key) is not None:
                line = axes.axvline(float(row[key]) % 1.0, color=ROLE_COLOURS[role], linestyle=":", linewidth=1.2)
                line.set_gid(f"phase-{role}-{name}")
        shift, scale = float(row.get("shift_frames") or 0.0), float(row.get("scale") or 1.0)
        why = f"; {row['limited_by']}" if row.get("limited_by") else ""
        axes.set_title(f"{name}: shift {shift:+.1f} frames, scale ×{scale:.2f}{why}", fontsize="medium")
    return _finished(figure, panels, len(rows), lines, columns, "loop cycle (fraction, from the cycle foot's SS)",
                     "Upper-body timing: each joint's curve (dotted lines: the swing phase of input and source; "
                     "the output takes the source's)")
