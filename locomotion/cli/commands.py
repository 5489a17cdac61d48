"""The library's own `locomotion` commands: info, convert, synth, analyze, cycle, table, transfer,
synthesize, plot. Each has an `add_<name>(subparsers, parents)` that registers its sub-parser (its
`func` is the `cmd_<name>(args)` beside it); `COMMANDS` lists them in the order of `locomotion --help`.
"""
from __future__ import annotations

import json
import sys
import warnings
from pathlib import Path

from locomotion import pipeline
from locomotion.cli.common import (CLIP_HELP, OUTPUT_HELP, ROLES_HELP, STDIO, CliError, UsageError, absolute,
                                   add_force, beside, check_output, print_json, progress_for, read_clip, read_json,
                                   say, text_table, warn, write_motion, write_report)
from locomotion.core.ops import resample
from locomotion.errors import LocomotionError, PlotError
from locomotion.io.bvh import LAYOUTS, BvhLayoutWarning
from locomotion.timing.options import FIELDS, METHODS, SUCCESSION_METHODS, WARPS, field_help


# `cycle` and `synthesize` (whose options have no options type yet); `transfer` takes TransferOptions' help.
MIRROR_HELP = ("where a clip holds only half a gait cycle, loop it with its left-right mirror "
               "(the gait then becomes symmetric; off by default)")


def _roles(text: str | None) -> dict | None:
    if not text:
        return None
    candidate = Path(text)
    try:
        raw = candidate.read_text() if candidate.is_file() else text
        roles = json.loads(raw)
    except (OSError, json.JSONDecodeError) as error:
        raise UsageError(f"--roles must be a JSON object or a JSON file: {error}") from None
    if not isinstance(roles, dict):
        raise UsageError("--roles must be a JSON object mapping role to joint name")
    return roles


# info ------------------------------------------------------------------------------------------------------------

def add_info(subparsers, parents) -> None:
    p = subparsers.add_parser("info", parents=parents,
                              help="frames, fps, units, up axis, leg length and rig roles of a clip")
    p.add_argument("clip", help=CLIP_HELP)
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.add_argument("--roles", help=ROLES_HELP)
    p.set_defaults(func=cmd_info)


def cmd_info(args) -> None:
    motion = read_clip(args.clip)
    info = pipeline.clip_info(motion, _roles(args.roles))
    if args.json:
        print_json(info)
        return
    for key in ("name", "frames", "fps", "duration", "joints", "channels", "up_axis", "leg_length", "units"):
        print(f"{key:<11} {info[key]}")
    print("rig")
    for role, name in info["rig"].items():
        print(f"  {role:<16} {', '.join(name) if isinstance(name, list) else name}")


# convert ---------------------------------------------------------------------------------------------------------

def add_convert(subparsers, parents) -> None:
    p = add_force(subparsers.add_parser("convert", parents=parents,
                                        help="rewrite a clip, optionally resampled to another fps"))
    p.add_argument("clip", help=CLIP_HELP)
    p.add_argument("-o", "--output", required=True, help=OUTPUT_HELP)
    p.add_argument("--fps", type=float, help="resample to this frame rate (default: keep the clip's)")
    p.add_argument("--precision", type=int, default=6, help="significant digits (default 6)")
    p.add_argument("--layout", default="source", choices=LAYOUTS,
                   help="source: the clip's own channels; rotations: root 6 channels and OFFSET 0, other "
                        "joints rotations only (what three.js, Blender and bvhio all read alike)")
    p.set_defaults(func=cmd_convert)


def cmd_convert(args) -> None:
    if args.fps is not None and not args.fps > 0:
        raise UsageError(f"--fps must be positive, got {args.fps}")
    check_output(args.output, args.force)
    motion = read_clip(args.clip)
    if args.fps is not None:
        motion = resample(motion, args.fps)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", BvhLayoutWarning)
        write_motion(motion, args.output, precision=args.precision, layout=args.layout)
    for warning in caught:
        print(f"locomotion convert: warning: {warning.message}", file=sys.stderr)
    say(args, f"wrote {args.output}: {motion.frame_count} frames at {motion.fps:.3f} fps")


# synth -----------------------------------------------------------------------------------------------------------

def add_synth(subparsers, parents) -> None:
    p = add_force(subparsers.add_parser("synth", parents=parents, help="write a synthetic walk with known key times"))
    p.add_argument("--style", default="basic", help="timing profile: basic, bouncy, confident, energetic, "
                                                   "female, jogging, sneaky or tired (default basic)")
    p.add_argument("--cycles", type=float, default=4, help="complete stances per foot (default 4)")
    p.add_argument("--fps", type=float, default=120, help="frame rate (default 120)")
    p.add_argument("--units", default="cm", choices=["cm", "m", "inches", "cmu"], help="length units (default cm)")
    p.add_argument("--up", default="y", choices=["y", "z"], help="up axis (default y)")
    p.add_argument("--naming", default="bandai", choices=["bandai", "cmu", "mixamo"],
                   help="joint naming scheme (default bandai)")
    p.add_argument("--noise", type=float, default=0.0, help="joint jitter, fraction of leg length")
    p.add_argument("--seed", type=int, default=0, help="seed of the jitter (default 0)")
    p.add_argument("--arm-swing", type=float, help="shoulder swing amplitude, degrees (default: the style's)")
    p.add_argument("--arm-lag", type=float, help="shoulder-to-hand lag, fraction of a cycle (default: the style's)")
    p.add_argument("--in-place", action="store_true", help="walk on the spot (no root travel)")
    p.add_argument("--truth", help="also write the ground-truth key times as JSON here")
    p.add_argument("-o", "--output", required=True, help=OUTPUT_HELP)
    p.set_defaults(func=cmd_synth)


def cmd_synth(args) -> None:
    from locomotion.samples.synth import PROFILES, synth_walk  # why: ~30 ms of walk profiles, paid by `synth` only
    if args.style not in PROFILES:
        raise UsageError(f"unknown style {args.style!r}; styles: {', '.join(sorted(PROFILES))}")
    if args.cycles <= 0 or args.fps <= 0:
        raise UsageError(f"--cycles and --fps must be positive, got {args.cycles} and {args.fps}")
    check_output(args.output, args.force)
    check_output(args.truth, args.force, "--truth file")
    try:
        walk = synth_walk(args.style, cycles=args.cycles, fps=args.fps, units=args.units, up=args.up,
                          naming=args.naming, noise=args.noise, seed=args.seed, arm_swing=args.arm_swing,
                          arm_lag=args.arm_lag, in_place=args.in_place)
    except ValueError as error:
        raise CliError(str(error)) from None
    write_motion(walk.motion, args.output)
    if args.truth:
        truth = [{"foot": s.foot, "ss": s.ss, "ff": s.ff, "ms": s.ms, "ho": s.ho, "es": s.es} for s in walk.stances]
        Path(args.truth).write_text(json.dumps({"fps": walk.fps, "stances": truth}, indent=2))
    say(args, f"wrote {args.output}: {walk.motion.frame_count} frames, {len(walk.stances)} stances")


# analyze ---------------------------------------------------------------------------------------------------------

def add_analyze(subparsers, parents) -> None:
    p = subparsers.add_parser("analyze", parents=parents, help="key times, foot phases and loop cycle of a clip")
    p.add_argument("clip", help=CLIP_HELP)
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.add_argument("--roles", help=ROLES_HELP)
    p.set_defaults(func=cmd_analyze)


def cmd_analyze(args) -> None:
    motion = read_clip(args.clip)
    result = pipeline.analyze_clip(motion, _roles(args.roles))
    if args.json:
        print_json(result)
        return
    print(f"{result['name']}: {result['frames']} frames at {result['fps']:.3f} fps, leg length "
          f"{result['leg_length']:.3f} ({result['units']}), up {result['up_axis']}")
    if not result["stances"]:
        print(f"no stances: {result['stance_reason']}")
    else:
        rows = [[s["foot"], s["ss"], s["ff"], s["ms"], s["ho"], s["es"], s["strike"], p["fs"], p["ff"], p["po"]]
                for s, p in zip(result["stances"], result["phases"])]
        print(text_table(rows, ["foot", "SS", "FF", "MS", "HO", "ES", "strike", "FS", "FF", "PO"]))
    cycle = result["cycle"]
    if cycle:
        print(f"cycle: {cycle['foot']} foot, frames {cycle['start']}-{cycle['end']} ({cycle['frames']} frames)")
    else:
        print(f"no cycle: {result['cycle_error']}")


# cycle -----------------------------------------------------------------------------------------------------------

def add_cycle(subparsers, parents) -> None:
    p = add_force(subparsers.add_parser("cycle", parents=parents, help="write the clip's seamless loop cycle"))
    p.add_argument("clip", help=CLIP_HELP)
    p.add_argument("-o", "--output", required=True, help=OUTPUT_HELP)
    p.add_argument("--repeat", type=int, default=1, help="copies of the cycle laid end to end (default 1)")
    p.add_argument("--start-stance", type=int, help="index of the stance to start from (see analyze)")
    p.add_argument("--roles", help=ROLES_HELP)
    p.add_argument("--mirror-half", action="store_true", help=MIRROR_HELP)
    p.set_defaults(func=cmd_cycle)


def cmd_cycle(args) -> None:
    check_output(args.output, args.force)
    motion = read_clip(args.clip)
    try:
        out, report = pipeline.run_cycle(motion, {"repeat": args.repeat, "start_stance": args.start_stance,
                                                  "roles": _roles(args.roles), "mirror_half": args.mirror_half})
    except LocomotionError as error:
        raise CliError(str(error)) from None
    write_motion(out, args.output)
    cycle = report["cycle"]
    say(args, f"wrote {args.output}: cycle of the {cycle['foot']} foot from frame {cycle['start']} to {cycle['end']}, "
        f"repeated {args.repeat} times ({out.frame_count} frames)")
    warn(report["warnings"])


# table -----------------------------------------------------------------------------------------------------------

def add_table(subparsers, parents) -> None:
    p = subparsers.add_parser("table", parents=parents, help="Table-2 style foot phases (FS/FF/PO) of many clips")
    p.add_argument("clips", nargs="+", help="BVH files")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=cmd_table)


def cmd_table(args) -> None:
    rows, data = [], []
    for clip in args.clips:
        motion = read_clip(clip)
        analysis = pipeline.analyze_clip(motion)
        table = analysis["phase_table"]
        data.append({"clip": clip, "fps": analysis["fps"], "table": table, "reason": analysis["stance_reason"]})
        row = [Path(clip).stem]
        for foot in ("left", "right"):
            row += [table[foot][k] for k in ("fs", "ff", "po")]
        rows.append(row)
    if args.json:
        print_json(data)
        return
    print(text_table(rows, ["clip", "L FS", "L FF", "L PO", "R FS", "R FF", "R PO"]))
    print("(mean frames per stance at each clip's own fps)")


# transfer (its options and checks are shared with `remote transfer`) ----------------------------------------------

def _library_help(name: str, cli: str = "") -> str:
    """A TransferOptions field's help as the library and the service's schema give it, then what the CLI
    adds (its syntax, its default); escaped for argparse, which %-formats help strings."""
    return (field_help(name) + cli).replace("%", "%%")


def _switch_help(name: str) -> str:
    """The help of a flag that turns the boolean field `name` from its default to the other value."""
    on = FIELDS[name].default
    return f"turn {'off' if on else 'on'} {name} ({'on' if on else 'off'} by default): " + _library_help(name)


def _switch(p, flag: str, name: str) -> None:
    """A flag that turns the boolean field `name` from its default to the other value (dest `name`)."""
    on = FIELDS[name].default
    p.add_argument(flag, dest=name, action="store_false" if on else "store_true", default=on,
                   help=_switch_help(name))


def add_transfer_options(p, clip_help: str) -> None:
    """The options of `transfer`, shared with `remote transfer`: choices, defaults and help of the
    TransferOptions fields (the flags keep their names: --one-warp is leg_timing false, --input-pelvis pelvis
    false)."""
    p.add_argument("--input", required=True, help=clip_help + ": the clip to re-time")
    p.add_argument("--timing", action="append", help="timing source BVH, optionally PATH:WEIGHT; repeat to blend")
    for name, choices in (("method", METHODS), ("succession", SUCCESSION_METHODS), ("warp", WARPS)):
        default = FIELDS[name].default
        p.add_argument(f"--{name}", default=default, choices=choices, help=_library_help(name, f"; default {default}"))
    _switch(p, "--one-warp", "leg_timing")
    _switch(p, "--input-pelvis", "pelvis")
    _switch(p, "--no-shift", "shift")
    _switch(p, "--no-scale", "scale")
    cycles = FIELDS["cycles"]
    p.add_argument("--cycles", type=int, default=cycles.default, help=_library_help(
        "cycles", f" ({cycles.metadata['minimum']} to {cycles.metadata['maximum']}, default {cycles.default})"))
    p.add_argument("--stretch", action="append", metavar="PHASE=FACTOR",
                   help=_library_help("stretch", "; here e.g. --stretch MS-ES=1.5 (repeatable)"))
    p.add_argument("--fps", type=float, default=FIELDS["fps"].default, help=_library_help("fps"))
    p.add_argument("--report", help="also write the JSON report here (- for standard output)")
    _switch(p, "--mirror-half", "mirror_half")
    p.add_argument("-o", "--output", required=True, help=OUTPUT_HELP)


def _stretch(items: list[str] | None) -> dict | None:
    if not items:
        return None
    out = {}
    for item in items:
        phase, sep, factor = item.partition("=")
        try:
            out[phase.strip()] = float(factor)
        except ValueError:
            raise UsageError(f"--stretch takes PHASE=FACTOR (e.g. MS-ES=1.5), got {item!r}") from None
        if not sep or out[phase.strip()] <= 0:
            raise UsageError(f"--stretch takes PHASE=FACTOR with a positive factor, got {item!r}")
    return out


def _timing_path(item: str) -> tuple[str, float]:
    """The file and weight of a --timing PATH[:WEIGHT] argument."""
    path, weight = item, 1.0
    head, sep, tail = item.rpartition(":")
    if sep and head and not Path(item).exists():
        try:
            path, weight = head, float(tail)
        except ValueError:
            path, weight = item, 1.0
    return path, weight


def timing_items(items: list[str]) -> list[tuple[str, float]]:
    """--timing values as (path or clip id, weight): PATH:WEIGHT, or PATH alone (weight 1)."""
    sources = []
    for item in items:
        path, weight = _timing_path(item)
        if weight <= 0:
            raise UsageError(f"--timing weight must be positive, got {item!r}")
        sources.append((path, weight))
    return sources


def transfer_params(args) -> dict:
    """The transfer options shared by `transfer` and `remote transfer` (usage errors exit 2)."""
    stretch = _stretch(args.stretch)
    if not args.timing and not stretch:
        raise UsageError("give a timing source (--timing, repeatable) or a --stretch to edit the input's own "
                         "timing")
    if args.cycles < 1:
        raise UsageError(f"--cycles must be at least 1, got {args.cycles}")
    if args.fps is not None and not args.fps > 0:
        raise UsageError(f"--fps must be positive, got {args.fps}")
    inputs = [args.input] + [path for path, _ in timing_items(args.timing or [])]
    if inputs.count(STDIO) > 1:
        raise UsageError("standard input can be read once: give `-` to one clip only")
    if STDIO == args.output and STDIO == args.report:
        raise UsageError("-o - and --report - cannot both write standard output")
    check_output(args.output, args.force)
    check_output(args.report, args.force, "--report file")
    return {"method": args.method, "shift": args.shift, "scale": args.scale, "cycles": args.cycles,
            "stretch": stretch, "fps": args.fps, "mirror_half": args.mirror_half, "succession": args.succession,
            "warp": args.warp, "leg_timing": args.leg_timing, "pelvis": args.pelvis}


def add_transfer(subparsers, parents) -> None:
    p = add_force(subparsers.add_parser("transfer", parents=parents,
                                        help="re-time a clip with the timing of one or more sources"))
    add_transfer_options(p, CLIP_HELP)
    p.set_defaults(func=cmd_transfer)


def cmd_transfer(args) -> None:
    params = transfer_params(args)
    motion = read_clip(args.input)
    sources = [(read_clip(path), weight) for path, weight in timing_items(args.timing or [])]
    try:
        out, report = pipeline.run_transfer(motion, sources, params, progress_for(args, "transfer"))
    except LocomotionError as error:
        raise CliError(str(error)) from None
    write_motion(out, args.output)
    if args.report:
        report["clips"] = {"input": absolute(args.input),
                           "timing": [absolute(_timing_path(item)[0]) for item in args.timing or []],
                           "output": absolute(args.output)}
        write_report(args.report, report)
    say(args, f"wrote {args.output}: {out.frame_count} frames")
    warn(report.get("warnings", []))


# synthesize ------------------------------------------------------------------------------------------------------

def add_synthesize(subparsers, parents) -> None:
    p = add_force(subparsers.add_parser("synthesize", parents=parents,
                                        help="walk along a path with a schedule of timing sources"))
    p.add_argument("--input", required=True, help=CLIP_HELP + ": the walk to place on the path")
    p.add_argument("--path", required=True, help="JSON file of the path (points on the ground plane)")
    p.add_argument("--schedule", required=True, help="JSON file: which timing source drives which part of the path")
    p.add_argument("--no-foot-lock", action="store_true", help="do not lock planted feet with leg IK")
    p.add_argument("--end", default="finish", choices=["finish", "trim"],
                   help="finish the last cycle (default) or trim at the path's end")
    p.add_argument("--report", help="also write the JSON report here (- for standard output)")
    p.add_argument("--mirror-half", action="store_true", help=MIRROR_HELP)
    p.add_argument("-o", "--output", required=True, help=OUTPUT_HELP)
    p.set_defaults(func=cmd_synthesize)


def cmd_synthesize(args) -> None:
    check_output(args.output, args.force)
    check_output(args.report, args.force, "--report file")
    motion = read_clip(args.input)
    path = read_json(args.path, "path")
    schedule = read_json(args.schedule, "schedule")
    base = Path(args.schedule).resolve().parent
    clips = {}
    files = {}
    for key in pipeline.schedule_clip_keys(schedule):
        files[key] = beside(key, base)
        clips[key] = read_clip(files[key])
    params = {"foot_lock": not args.no_foot_lock, "end": args.end, "mirror_half": args.mirror_half}
    try:
        out, report = pipeline.run_synthesize(motion, path, schedule, clips, params, progress_for(args, "synthesize"))
    except LocomotionError as error:
        raise CliError(str(error)) from None
    write_motion(out, args.output)
    if args.report:
        report["clips"] = {"input": absolute(args.input), "output": absolute(args.output),
                           "timing": {key: absolute(path) for key, path in files.items()}}
        write_report(args.report, report)
    say(args, f"wrote {args.output}: {out.frame_count} frames")
    warn(report.get("warnings", []))


# plot ------------------------------------------------------------------------------------------------------------

def add_plot(subparsers, parents) -> None:
    p = add_force(subparsers.add_parser("plot", parents=parents,
                                        help="PNG or SVG plot of a clip, or of a transfer / synthesize report"))
    p.add_argument("clip", nargs="?", help="the clip to plot (kinds gait, curves, path)")
    p.add_argument("--report", help="a transfer or synthesize --report JSON (kinds: all)")
    p.add_argument("--kind", required=True, choices=["gait", "curves", "phases", "upper-body", "warp", "path",
                                                     "quality"],
                   help="what to draw (clips: gait, curves, path; reports: all)")
    p.add_argument("--input", help="the report's input clip (default: the path the report names)")
    p.add_argument("--timing", action="append", help="the report's timing source clips, in order (repeat)")
    p.add_argument("--clip-output", help="the report's output clip (default: the path the report names)")
    p.add_argument("--size", default="1200x700", help="WIDTHxHEIGHT in pixels (default 1200x700)")
    p.add_argument("-o", "--output", required=True, help="the plot file, .png or .svg")
    p.set_defaults(func=cmd_plot)


def _plot_size(text: str) -> tuple[int, int]:
    width, sep, height = text.lower().partition("x")
    try:
        return int(width), int(height)
    except ValueError:
        raise UsageError(f"--size must be WIDTHxHEIGHT in pixels, e.g. 1200x700, got {text!r}") from None


def _report_clips(report: dict, args) -> dict:
    """The report's clips by role: the paths it names (relative ones from the report's folder), or the
    --input / --timing / --clip-output paths given instead."""
    named = report.get("clips") if isinstance(report.get("clips"), dict) else {}
    base = Path(args.report).resolve().parent
    timing = named.get("timing") or []
    paths = {"input": args.input or named.get("input"), "output": args.clip_output or named.get("output")}
    sources = args.timing or (timing if isinstance(timing, list) else [])
    paths.update({f"source{k}": path for k, path in enumerate(sources)})
    clips = {}
    for role, path in paths.items():
        if path:
            clips[role] = read_clip(beside(path, base))
    return clips


def cmd_plot(args) -> None:
    from locomotion import plots  # why: matplotlib (~1 s) loads for `plot` only
    fmt = Path(args.output).suffix.lstrip(".").lower()
    if fmt not in plots.FORMATS:
        raise UsageError(f"-o must end in .png or .svg, got {args.output!r}")
    if args.report and args.clip:
        raise UsageError("give a clip or --report, not both")
    if not args.report and not args.clip:
        raise UsageError("give a clip to plot, or --report with a transfer or synthesize report")
    size = _plot_size(args.size)
    check_output(args.output, args.force)
    try:
        if args.report:
            report = read_json(args.report, "report")
            data = plots.render_report_plot(report, _report_clips(report, args), args.kind, fmt, size)
        else:
            motion = read_clip(args.clip)
            data = plots.render_clip_plot(motion, None, args.kind, fmt, motion.name, size)
    except PlotError as error:
        raise CliError(str(error)) from None
    Path(args.output).write_bytes(data)
    say(args, f"wrote {args.output}: {args.kind} plot, {size[0]}x{size[1]} px")


COMMANDS = (add_info, add_convert, add_synth, add_analyze, add_cycle, add_table, add_transfer, add_synthesize,
            add_plot)
