"""`locomotion` command line: info, convert, synth, analyze, cycle, table, transfer, synthesize, serve.

Exit codes: 0 success, 1 a clear error on stderr (bad input, impossible request), 2 bad usage.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from . import pipeline
from .bvh import BvhError, read_bvh, write_bvh


class CliError(Exception):
    """A message for the user; the command exits with 1."""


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
        return read_bvh(Path(path))
    except BvhError as error:
        raise CliError(str(error)) from None


def _roles(text: str | None) -> dict | None:
    if not text:
        return None
    candidate = Path(text)
    try:
        raw = candidate.read_text() if candidate.is_file() else text
        roles = json.loads(raw)
    except (OSError, json.JSONDecodeError) as error:
        raise CliError(f"--roles must be a JSON object or a JSON file: {error}") from None
    if not isinstance(roles, dict):
        raise CliError("--roles must be a JSON object mapping role to joint name")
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
    motion = _read(args.clip)
    if args.fps is not None:
        if not args.fps > 0:
            raise CliError(f"--fps must be positive, got {args.fps}")
        motion = resample(motion, args.fps)
    write_bvh(motion, args.output, precision=args.precision)
    print(f"wrote {args.output}: {motion.frame_count} frames at {motion.fps:.3f} fps")


def cmd_synth(args) -> None:
    from .synth import PROFILES, synth_walk
    if args.style not in PROFILES:
        raise CliError(f"unknown style {args.style!r}; styles: {', '.join(sorted(PROFILES))}")
    if args.cycles <= 0 or args.fps <= 0:
        raise CliError(f"--cycles and --fps must be positive, got {args.cycles} and {args.fps}")
    try:
        walk = synth_walk(args.style, cycles=args.cycles, fps=args.fps, units=args.units, up=args.up,
                          naming=args.naming, noise=args.noise, seed=args.seed, arm_swing=args.arm_swing,
                          arm_lag=args.arm_lag, in_place=args.in_place)
    except ValueError as error:
        raise CliError(str(error)) from None
    write_bvh(walk.motion, args.output)
    if args.truth:
        truth = [{"foot": s.foot, "ss": s.ss, "ff": s.ff, "ms": s.ms, "ho": s.ho, "es": s.es} for s in walk.stances]
        Path(args.truth).write_text(json.dumps({"fps": walk.fps, "stances": truth}, indent=2))
    print(f"wrote {args.output}: {walk.motion.frame_count} frames, {len(walk.stances)} stances")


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


def cmd_cycle(args) -> None:
    motion = _read(args.clip)
    try:
        out, report = pipeline.run_cycle(motion, {"repeat": args.repeat, "start_stance": args.start_stance,
                                                  "roles": _roles(args.roles)})
    except pipeline.PipelineError as error:
        raise CliError(str(error)) from None
    write_bvh(out, args.output)
    cycle = report["cycle"]
    print(f"wrote {args.output}: cycle of the {cycle['foot']} foot from frame {cycle['start']} to {cycle['end']}, "
          f"repeated {args.repeat} times ({out.frame_count} frames)")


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
            raise CliError(f"--stretch takes PHASE=FACTOR (e.g. MS-ES=1.5), got {item!r}") from None
        if not sep or out[phase.strip()] <= 0:
            raise CliError(f"--stretch takes PHASE=FACTOR with a positive factor, got {item!r}")
    return out


def _timing_sources(items: list[str]) -> list[tuple]:
    sources = []
    for item in items:
        path, weight = item, 1.0
        head, sep, tail = item.rpartition(":")
        if sep and head and not Path(item).exists():
            try:
                path, weight = head, float(tail)
            except ValueError:
                path, weight = item, 1.0
        if weight <= 0:
            raise CliError(f"--timing weight must be positive, got {item!r}")
        sources.append((_read(path), weight))
    return sources


def cmd_transfer(args) -> None:
    motion = _read(args.input)
    sources = _timing_sources(args.timing or [])
    params = {"method": args.method, "shift": not args.no_shift, "scale": not args.no_scale, "cycles": args.cycles,
              "stretch": _stretch(args.stretch), "fps": args.fps, "succession": args.succession, "warp": args.warp}
    try:
        out, report = pipeline.run_transfer(motion, sources, params, ProgressBar("transfer"))
    except pipeline.PipelineError as error:
        raise CliError(str(error)) from None
    write_bvh(out, args.output)
    if args.report:
        Path(args.report).write_text(json.dumps(report, indent=2))
    print(f"wrote {args.output}: {out.frame_count} frames")


def _json_file(path: str, what: str):
    try:
        return json.loads(Path(path).read_text())
    except OSError as error:
        raise CliError(f"cannot read the {what} file {path}: {error.strerror}") from None
    except json.JSONDecodeError as error:
        raise CliError(f"{what} file {path} is not valid JSON: line {error.lineno}: {error.msg}") from None


def cmd_synthesize(args) -> None:
    motion = _read(args.input)
    path = _json_file(args.path, "path")
    schedule = _json_file(args.schedule, "schedule")
    base = Path(args.schedule).resolve().parent
    clips = {}
    for key in pipeline.schedule_clip_keys(schedule):
        candidate = Path(key)
        clips[key] = _read(str(candidate if candidate.is_absolute() or candidate.exists() else base / candidate))
    params = {"foot_lock": not args.no_foot_lock, "end": args.end}
    try:
        out, report = pipeline.run_synthesize(motion, path, schedule, clips, params, ProgressBar("synthesize"))
    except pipeline.PipelineError as error:
        raise CliError(str(error)) from None
    write_bvh(out, args.output)
    if args.report:
        Path(args.report).write_text(json.dumps(report, indent=2))
    print(f"wrote {args.output}: {out.frame_count} frames")


def cmd_serve(args) -> None:
    from service.server import serve
    serve(args.host, args.port, args.data_dir)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="locomotion", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("info", help="frames, fps, units, up axis, leg length and rig roles of a clip")
    p.add_argument("clip")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.add_argument("--roles", help="JSON object (or file) mapping roles to joint names; wins over detection")
    p.set_defaults(func=cmd_info)

    p = sub.add_parser("convert", help="rewrite a clip, optionally resampled to another fps")
    p.add_argument("clip")
    p.add_argument("-o", "--output", required=True)
    p.add_argument("--fps", type=float)
    p.add_argument("--precision", type=int, default=6, help="significant digits (default 6)")
    p.set_defaults(func=cmd_convert)

    p = sub.add_parser("synth", help="write a synthetic walk with known key times")
    p.add_argument("--style", default="basic")
    p.add_argument("--cycles", type=float, default=4)
    p.add_argument("--fps", type=float, default=120)
    p.add_argument("--units", default="cm", choices=["cm", "m", "inches", "cmu"])
    p.add_argument("--up", default="y", choices=["y", "z"])
    p.add_argument("--naming", default="bandai", choices=["bandai", "cmu", "mixamo"])
    p.add_argument("--noise", type=float, default=0.0, help="joint jitter, fraction of leg length")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--arm-swing", type=float, help="shoulder swing amplitude, degrees (default: the style's)")
    p.add_argument("--arm-lag", type=float, help="shoulder-to-hand lag, fraction of a cycle (default: the style's)")
    p.add_argument("--in-place", action="store_true", help="walk on the spot (no root travel)")
    p.add_argument("--truth", help="also write the ground-truth key times as JSON here")
    p.add_argument("-o", "--output", required=True)
    p.set_defaults(func=cmd_synth)

    p = sub.add_parser("analyze", help="key times, foot phases and loop cycle of a clip")
    p.add_argument("clip")
    p.add_argument("--json", action="store_true")
    p.add_argument("--roles")
    p.set_defaults(func=cmd_analyze)

    p = sub.add_parser("cycle", help="write the clip's seamless loop cycle")
    p.add_argument("clip")
    p.add_argument("-o", "--output", required=True)
    p.add_argument("--repeat", type=int, default=1)
    p.add_argument("--start-stance", type=int, help="index of the stance to start from (see analyze)")
    p.add_argument("--roles")
    p.set_defaults(func=cmd_cycle)

    p = sub.add_parser("table", help="Table-2 style foot phases (FS/FF/PO) of many clips")
    p.add_argument("clips", nargs="+")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_table)

    p = sub.add_parser("transfer", help="re-time a clip with the timing of one or more sources")
    p.add_argument("--input", required=True)
    p.add_argument("--timing", action="append", help="timing source BVH, optionally PATH:WEIGHT; repeat to blend")
    p.add_argument("--method", default="ratio", choices=["ratio", "shares", "arclength"])
    p.add_argument("--succession", default="natural", choices=["natural", "paper"],
                   help="upper-body step: phases relative to the gait cycle, bounded (natural) or the paper's "
                        "Eq. 3-4 read literally (paper)")
    p.add_argument("--warp", default="smooth", choices=["smooth", "linear"],
                   help="time warp: monotone C1 with bounded phase changes (smooth) or piecewise linear (linear)")
    p.add_argument("--no-shift", action="store_true", help="no upper-body peak shift")
    p.add_argument("--no-scale", action="store_true", help="no upper-body amplitude scale")
    p.add_argument("--cycles", type=int, default=1)
    p.add_argument("--stretch", action="append", help="PHASE=FACTOR, e.g. MS-ES=1.5 (repeatable)")
    p.add_argument("--fps", type=float)
    p.add_argument("--report")
    p.add_argument("-o", "--output", required=True)
    p.set_defaults(func=cmd_transfer)

    p = sub.add_parser("synthesize", help="walk along a path with a schedule of timing sources")
    p.add_argument("--input", required=True)
    p.add_argument("--path", required=True)
    p.add_argument("--schedule", required=True)
    p.add_argument("--no-foot-lock", action="store_true")
    p.add_argument("--end", default="finish", choices=["finish", "trim"])
    p.add_argument("--report")
    p.add_argument("-o", "--output", required=True)
    p.set_defaults(func=cmd_synthesize)

    p = sub.add_parser("serve", help="start the REST service")
    p.add_argument("--host", default="127.0.0.1")
    p.add_argument("--port", type=int, default=8000)
    p.add_argument("--data-dir", default=None, help="default: $LOCOMOTION_DATA_DIR or ./var")
    p.set_defaults(func=cmd_serve)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        args.func(args)
    except (CliError, pipeline.PipelineError, BvhError) as error:
        print(f"locomotion {args.command}: {error}", file=sys.stderr)
        return 1
    except OSError as error:
        print(f"locomotion {args.command}: {error}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
