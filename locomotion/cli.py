"""`locomotion` command line: info, convert, synth, analyze, cycle, table, transfer, synthesize, plot, serve, worker,
remote.

Exit codes: 0 success, 1 a clear error on stderr (bad input, impossible request), 2 bad usage.
A clip argument of `-` reads standard input and `-o -` writes standard output; an existing
output file is kept unless --force is given; --quiet silences progress and status lines.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import warnings
from importlib.metadata import PackageNotFoundError, entry_points, version
from pathlib import Path

from . import pipeline
from .bvh import LAYOUTS, BvhError, BvhLayoutWarning, read_bvh, write_bvh


class CliError(Exception):
    """A message for the user; the command exits with 1."""


class UsageError(CliError):
    """Options that do not go together or a value out of range: exits with 2, like argparse's own errors."""


STDIO = "-"


def _version() -> str:
    try:
        return version("locomotion")
    except PackageNotFoundError:  # a source tree that is not installed
        return "0.0.0"


def _quiet(args) -> bool:
    return bool(getattr(args, "quiet", False))


def _say(args, message: str) -> None:
    """A status line: on stdout, or on stderr when stdout carries the output; nothing with --quiet."""
    if _quiet(args):
        return
    to_stdout = STDIO not in (getattr(args, "output", None), getattr(args, "report", None))
    print(message, file=sys.stdout if to_stdout else sys.stderr)


def _progress(args, label: str):
    return (lambda fraction, message="": None) if _quiet(args) else ProgressBar(label)


def check_output(path: str | None, force: bool, what: str = "output") -> None:
    """Refuse, before any work, an output that cannot be written or would overwrite a file without --force."""
    if path is None or path == STDIO:
        return
    target = Path(path)
    if target.is_dir():
        raise CliError(f"the {what} {path} is a folder; give a file name")
    if not target.parent.is_dir():
        raise CliError(f"the folder {target.parent} of the {what} {path} does not exist")
    if target.is_file() and not force:
        raise CliError(f"the {what} {path} exists; pass --force to overwrite it")


def _write_text(path: str, text: str) -> None:
    if path == STDIO:
        sys.stdout.write(text)
        sys.stdout.flush()
    else:
        Path(path).write_text(text)


def _write_motion(motion, path: str, precision: int = 6, layout: str = "source") -> None:
    _write_text(path, write_bvh(motion, precision=precision, layout=layout))


class ProgressBar:
    """A progress bar on stderr: redrawn in place on a terminal, one line per step otherwise."""

    def __init__(self, label: str, stream=None, width: int = 30):
        self.label = label
        self.stream = stream or sys.stderr
        self.width = width
        self.last = -1

    def __call__(self, fraction: float, message: str = "") -> None:
        fraction = min(max(float(fraction), 0.0), 1.0)
        filled = int(round(fraction * self.width))
        percent = int(round(fraction * 100))
        if percent == self.last:
            return
        self.last = percent
        bar = "#" * filled + "-" * (self.width - filled)
        line = f"{self.label} [{bar}] {percent:3d}% {message[:40]}"
        if self.stream.isatty():
            # Redraw in place; the last update ends the line so later output starts clean.
            self.stream.write(f"\r{line:<80}" + ("\n" if fraction >= 1.0 else ""))
        else:
            self.stream.write(line + "\n")  # logs and pipes get one line per step
        self.stream.flush()


def _read(path: str):
    try:
        if path == STDIO:
            motion = read_bvh(sys.stdin.buffer.read())
            return dataclasses.replace(motion, name=motion.name or "stdin")
        return read_bvh(Path(path))
    except BvhError as error:
        raise CliError(f"standard input: {error}" if path == STDIO else str(error)) from None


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


def _print_json(data) -> None:
    print(json.dumps(data, indent=2))


def _table(rows: list[list], header: list[str]) -> str:
    cells = [header] + [["" if v is None else (f"{v:.3f}" if isinstance(v, float) else str(v)) for v in row]
                        for row in rows]
    widths = [max(len(r[k]) for r in cells) for k in range(len(header))]
    lines = ["  ".join(c.rjust(w) if k else c.ljust(w) for k, (c, w) in enumerate(zip(row, widths))) for row in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def cmd_info(args) -> None:
    motion = _read(args.clip)
    info = pipeline.clip_info(motion, _roles(args.roles))
    if args.json:
        _print_json(info)
        return
    for key in ("name", "frames", "fps", "duration", "joints", "channels", "up_axis", "leg_length", "units"):
        print(f"{key:<11} {info[key]}")
    print("rig")
    for role, name in info["rig"].items():
        print(f"  {role:<16} {', '.join(name) if isinstance(name, list) else name}")


def cmd_convert(args) -> None:
    from .ops import resample
    if args.fps is not None and not args.fps > 0:
        raise UsageError(f"--fps must be positive, got {args.fps}")
    check_output(args.output, args.force)
    motion = _read(args.clip)
    if args.fps is not None:
        motion = resample(motion, args.fps)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", BvhLayoutWarning)
        _write_motion(motion, args.output, precision=args.precision, layout=args.layout)
    for warning in caught:
        print(f"locomotion convert: warning: {warning.message}", file=sys.stderr)
    _say(args, f"wrote {args.output}: {motion.frame_count} frames at {motion.fps:.3f} fps")


def cmd_synth(args) -> None:
    from .synth import PROFILES, synth_walk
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
    _write_motion(walk.motion, args.output)
    if args.truth:
        truth = [{"foot": s.foot, "ss": s.ss, "ff": s.ff, "ms": s.ms, "ho": s.ho, "es": s.es} for s in walk.stances]
        Path(args.truth).write_text(json.dumps({"fps": walk.fps, "stances": truth}, indent=2))
    _say(args, f"wrote {args.output}: {walk.motion.frame_count} frames, {len(walk.stances)} stances")


def cmd_analyze(args) -> None:
    motion = _read(args.clip)
    result = pipeline.analyze_clip(motion, _roles(args.roles))
    if args.json:
        _print_json(result)
        return
    print(f"{result['name']}: {result['frames']} frames at {result['fps']:.3f} fps, leg length "
          f"{result['leg_length']:.3f} ({result['units']}), up {result['up_axis']}")
    if not result["stances"]:
        print(f"no stances: {result['stance_reason']}")
    else:
        rows = [[s["foot"], s["ss"], s["ff"], s["ms"], s["ho"], s["es"], s["strike"], p["fs"], p["ff"], p["po"]]
                for s, p in zip(result["stances"], result["phases"])]
        print(_table(rows, ["foot", "SS", "FF", "MS", "HO", "ES", "strike", "FS", "FF", "PO"]))
    cycle = result["cycle"]
    if cycle:
        print(f"cycle: {cycle['foot']} foot, frames {cycle['start']}-{cycle['end']} ({cycle['frames']} frames)")
    else:
        print(f"no cycle: {result['cycle_error']}")


MIRROR_HELP = ("where a clip holds only half a gait cycle, loop it with its left-right mirror "
               "(the gait then becomes symmetric; off by default)")


def cmd_cycle(args) -> None:
    check_output(args.output, args.force)
    motion = _read(args.clip)
    try:
        out, report = pipeline.run_cycle(motion, {"repeat": args.repeat, "start_stance": args.start_stance,
                                                  "roles": _roles(args.roles), "mirror_half": args.mirror_half})
    except pipeline.PipelineError as error:
        raise CliError(str(error)) from None
    _write_motion(out, args.output)
    cycle = report["cycle"]
    _say(args, f"wrote {args.output}: cycle of the {cycle['foot']} foot from frame {cycle['start']} to {cycle['end']}, "
          f"repeated {args.repeat} times ({out.frame_count} frames)")
    for warning in report["warnings"]:
        print(f"warning: {warning}", file=sys.stderr)


def cmd_table(args) -> None:
    rows, data = [], []
    for clip in args.clips:
        motion = _read(clip)
        analysis = pipeline.analyze_clip(motion)
        table = analysis["phase_table"]
        data.append({"clip": clip, "fps": analysis["fps"], "table": table, "reason": analysis["stance_reason"]})
        row = [Path(clip).stem]
        for foot in ("left", "right"):
            row += [table[foot][k] for k in ("fs", "ff", "po")]
        rows.append(row)
    if args.json:
        _print_json(data)
        return
    print(_table(rows, ["clip", "L FS", "L FF", "L PO", "R FS", "R FF", "R PO"]))
    print("(mean frames per stance at each clip's own fps)")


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


def _timing_sources(items: list[str]) -> list[tuple]:
    return [(_read(path), weight) for path, weight in timing_items(items)]


def _transfer_params(args) -> dict:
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
    return {"method": args.method, "shift": not args.no_shift, "scale": not args.no_scale, "cycles": args.cycles,
            "stretch": stretch, "fps": args.fps, "mirror_half": args.mirror_half, "succession": args.succession,
            "warp": args.warp, "leg_timing": not args.one_warp}


def cmd_transfer(args) -> None:
    params = _transfer_params(args)
    motion = _read(args.input)
    sources = _timing_sources(args.timing or [])
    try:
        out, report = pipeline.run_transfer(motion, sources, params, _progress(args, "transfer"))
    except pipeline.PipelineError as error:
        raise CliError(str(error)) from None
    _write_motion(out, args.output)
    if args.report:
        report["clips"] = {"input": _absolute(args.input),
                           "timing": [_absolute(_timing_path(item)[0]) for item in args.timing or []],
                           "output": _absolute(args.output)}
        _write_text(args.report, json.dumps(report, indent=2) + "\n")
    _say(args, f"wrote {args.output}: {out.frame_count} frames")
    for warning in report.get("warnings", []):
        print(f"warning: {warning}", file=sys.stderr)


def cmd_remote_transfer(args) -> None:
    from .remote import RemoteError, remote_transfer
    params = _transfer_params(args)
    try:
        data, report = remote_transfer(args.server, args.input, timing_items(args.timing or []), params,
                                       session_id=args.session, token=args.token, keep_session=args.keep_session,
                                       progress=_progress(args, "transfer"), say=lambda line: _say(args, line))
    except RemoteError as error:
        raise CliError(str(error)) from None
    _write_bytes(args.output, data)
    if args.report:
        _write_text(args.report, json.dumps(report, indent=2) + "\n")
    _say(args, f"wrote {args.output}: {len(data)} bytes from {args.server}")


def _write_bytes(path: str, data: bytes) -> None:
    if path == STDIO:
        sys.stdout.buffer.write(data)
        sys.stdout.flush()
    else:
        Path(path).write_bytes(data)


def _absolute(path: str) -> str:
    return str(Path(path).resolve())


def _beside(path: str, base: Path) -> str:
    """`path` as given when it is absolute or exists, else relative to the folder `base`."""
    candidate = Path(path)
    return str(candidate if candidate.is_absolute() or candidate.exists() else base / candidate)


def _json_file(path: str, what: str):
    try:
        return json.loads(Path(path).read_text())
    except OSError as error:
        raise CliError(f"cannot read the {what} file {path}: {error.strerror}") from None
    except json.JSONDecodeError as error:
        raise CliError(f"{what} file {path} is not valid JSON: line {error.lineno}: {error.msg}") from None


def cmd_synthesize(args) -> None:
    check_output(args.output, args.force)
    check_output(args.report, args.force, "--report file")
    motion = _read(args.input)
    path = _json_file(args.path, "path")
    schedule = _json_file(args.schedule, "schedule")
    base = Path(args.schedule).resolve().parent
    clips = {}
    files = {}
    for key in pipeline.schedule_clip_keys(schedule):
        files[key] = _beside(key, base)
        clips[key] = _read(files[key])
    params = {"foot_lock": not args.no_foot_lock, "end": args.end, "mirror_half": args.mirror_half}
    try:
        out, report = pipeline.run_synthesize(motion, path, schedule, clips, params, _progress(args, "synthesize"))
    except pipeline.PipelineError as error:
        raise CliError(str(error)) from None
    _write_motion(out, args.output)
    if args.report:
        report["clips"] = {"input": _absolute(args.input), "output": _absolute(args.output),
                           "timing": {key: _absolute(path) for key, path in files.items()}}
        _write_text(args.report, json.dumps(report, indent=2) + "\n")
    _say(args, f"wrote {args.output}: {out.frame_count} frames")
    for warning in report.get("warnings", []):
        print(f"warning: {warning}", file=sys.stderr)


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
            clips[role] = _read(_beside(path, base))
    return clips


def cmd_plot(args) -> None:
    from . import plots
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
            report = _json_file(args.report, "report")
            data = plots.render_report_plot(report, _report_clips(report, args), args.kind, fmt, size)
        else:
            motion = _read(args.clip)
            data = plots.render_clip_plot(motion, None, args.kind, fmt, motion.name, size)
    except plots.PlotError as error:
        raise CliError(str(error)) from None
    Path(args.output).write_bytes(data)
    _say(args, f"wrote {args.output}: {args.kind} plot, {size[0]}x{size[1]} px")


# Sub-commands other packages add: each entry point of this group is a hook(subparsers, parents) that adds its
# own (pyproject.toml: the service's `serve` and `worker`). One listed here that no hook added says which
# extra provides it.
PLUGIN_GROUP = "locomotion.commands"
PLUGIN_EXTRAS = {"serve": "service", "worker": "service,distributed"}


def _plugin_commands(subparsers, parents: list[argparse.ArgumentParser]) -> None:
    """Add the sub-commands of every hook registered under PLUGIN_GROUP (in name order); a command of
    PLUGIN_EXTRAS that none added still parses, then exits 2 naming the extra to install."""
    for entry in sorted(entry_points(group=PLUGIN_GROUP), key=lambda entry: entry.name):
        if entry.name in subparsers.choices:  # the same hook from a second installation of the project
            continue
        try:
            hook = entry.load()
        except Exception as error:  # a broken plugin must not take the library's own commands with it
            print(f"locomotion: the command {entry.name!r} ({entry.value}) cannot be loaded: {error}", file=sys.stderr)
            continue
        hook(subparsers, parents)
    for name, extra in PLUGIN_EXTRAS.items():
        if name not in subparsers.choices:
            install = f"pip install 'locomotion[{extra}]'"
            p = subparsers.add_parser(name, help=f"not installed: {install}", add_help=False, prefix_chars="\0")
            p.add_argument("arguments", nargs="*", help=argparse.SUPPRESS)  # whatever was given: the answer is the same
            p.set_defaults(func=lambda args, p=p, install=install: p.error(f"this command is not installed: {install}"))


CLIP_HELP = "BVH file (- reads standard input)"
OUTPUT_HELP = "output BVH file (- writes standard output)"
ROLES_HELP = "JSON object (or file) mapping roles to joint names; wins over detection"


def _common() -> argparse.ArgumentParser:
    """Options every command takes."""
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("-q", "--quiet", action="store_true", help="no progress bar and no status lines")
    return common


def _writes(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    parser.add_argument("-f", "--force", action="store_true", help="overwrite output files that exist")
    return parser


def _transfer_options(p: argparse.ArgumentParser, clip_help: str) -> None:
    """The options of `transfer`, shared with `remote transfer`."""
    p.add_argument("--input", required=True, help=clip_help + ": the clip to re-time")
    p.add_argument("--timing", action="append", help="timing source BVH, optionally PATH:WEIGHT; repeat to blend")
    p.add_argument("--method", default="rhythm", choices=["rhythm", "shares", "ratio", "arclength"],
                   help="global timing transfer: the blend of the source's phase shares and phase ratios whose "
                        "rhythm is most the source's (default), the source's phase shares, phase ratios (the "
                        "paper's Eq. 1), or the arc-length baseline")
    p.add_argument("--succession", default="natural", choices=["natural", "paper"],
                   help="upper-body step: phases relative to the gait cycle, bounded (natural, default) or the "
                        "paper's Eq. 3-4 read literally (paper)")
    p.add_argument("--warp", default="paced", choices=["paced", "smooth", "linear"],
                   help="time warp: monotone C1 with bounded phase changes, paced inside each phase by the source's "
                        "pelvis speed (paced, default) or not (smooth), or piecewise linear")
    p.add_argument("--one-warp", action="store_true",
                   help="one time warp for the whole body: no leg on a warp of its own carrying the source's contact "
                        "timing (methods rhythm and shares do that by default)")
    p.add_argument("--no-shift", action="store_true", help="no upper-body peak shift")
    p.add_argument("--no-scale", action="store_true", help="no upper-body amplitude scale")
    p.add_argument("--cycles", type=int, default=1, help="output cycles (default 1)")
    p.add_argument("--stretch", action="append", help="PHASE=FACTOR, e.g. MS-ES=1.5 (repeatable)")
    p.add_argument("--fps", type=float, help="output frame rate (default: the input's)")
    p.add_argument("--report", help="also write the JSON report here (- for standard output)")
    p.add_argument("--mirror-half", action="store_true", help=MIRROR_HELP)
    p.add_argument("-o", "--output", required=True, help=OUTPUT_HELP)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="locomotion", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}",
                        help="print the version and exit")
    sub = parser.add_subparsers(dest="command", required=True)
    common = [_common()]

    p = sub.add_parser("info", parents=common, help="frames, fps, units, up axis, leg length and rig roles of a clip")
    p.add_argument("clip", help=CLIP_HELP)
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.add_argument("--roles", help=ROLES_HELP)
    p.set_defaults(func=cmd_info)

    p = _writes(sub.add_parser("convert", parents=common, help="rewrite a clip, optionally resampled to another fps"))
    p.add_argument("clip", help=CLIP_HELP)
    p.add_argument("-o", "--output", required=True, help=OUTPUT_HELP)
    p.add_argument("--fps", type=float, help="resample to this frame rate (default: keep the clip's)")
    p.add_argument("--precision", type=int, default=6, help="significant digits (default 6)")
    p.add_argument("--layout", default="source", choices=LAYOUTS,
                   help="source: the clip's own channels; rotations: root 6 channels and OFFSET 0, other "
                        "joints rotations only (what three.js, Blender and bvhio all read alike)")
    p.set_defaults(func=cmd_convert)

    p = _writes(sub.add_parser("synth", parents=common, help="write a synthetic walk with known key times"))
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

    p = sub.add_parser("analyze", parents=common, help="key times, foot phases and loop cycle of a clip")
    p.add_argument("clip", help=CLIP_HELP)
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.add_argument("--roles", help=ROLES_HELP)
    p.set_defaults(func=cmd_analyze)

    p = _writes(sub.add_parser("cycle", parents=common, help="write the clip's seamless loop cycle"))
    p.add_argument("clip", help=CLIP_HELP)
    p.add_argument("-o", "--output", required=True, help=OUTPUT_HELP)
    p.add_argument("--repeat", type=int, default=1, help="copies of the cycle laid end to end (default 1)")
    p.add_argument("--start-stance", type=int, help="index of the stance to start from (see analyze)")
    p.add_argument("--roles", help=ROLES_HELP)
    p.add_argument("--mirror-half", action="store_true", help=MIRROR_HELP)
    p.set_defaults(func=cmd_cycle)

    p = sub.add_parser("table", parents=common, help="Table-2 style foot phases (FS/FF/PO) of many clips")
    p.add_argument("clips", nargs="+", help="BVH files")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.set_defaults(func=cmd_table)

    p = _writes(sub.add_parser("transfer", parents=common,
                               help="re-time a clip with the timing of one or more sources"))
    _transfer_options(p, CLIP_HELP)
    p.set_defaults(func=cmd_transfer)

    p = _writes(sub.add_parser("synthesize", parents=common,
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

    p = _writes(sub.add_parser("plot", parents=common, help="PNG or SVG plot of a clip, or of a transfer / synthesize report"))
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

    _plugin_commands(sub, common)  # serve, worker

    remote = sub.add_parser("remote", help="run a command on a locomotion server (see `remote transfer -h`)")
    remote_sub = remote.add_subparsers(dest="remote_command", required=True)
    p = _writes(remote_sub.add_parser("transfer", parents=common, help="`transfer` on a server: uploads the clips, "
                                      "runs the job, downloads the result"))
    p.add_argument("--server", required=True, help="the service's base URL, e.g. http://127.0.0.1:8000")
    p.add_argument("--session", help="id of the session to use (default: a new one, deleted at the end)")
    p.add_argument("--token", help="the session's bearer token (default: $LOCOMOTION_TOKEN)")
    p.add_argument("--keep-session", action="store_true",
                   help="keep a new session (its id and token are printed on stderr)")
    _transfer_options(p, "BVH file to upload (- reads standard input) or the id of a clip in the session")
    p.set_defaults(func=cmd_remote_transfer)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        args.func(args)
    except UsageError as error:
        command = " ".join(filter(None, [args.command, getattr(args, "remote_command", None)]))
        print(f"usage error: locomotion {command}: {error} (see locomotion {command} --help)", file=sys.stderr)
        return 2
    except (CliError, pipeline.PipelineError, BvhError) as error:
        print(f"locomotion {args.command}: {error}", file=sys.stderr)
        return 1
    except OSError as error:
        print(f"locomotion {args.command}: {error}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
