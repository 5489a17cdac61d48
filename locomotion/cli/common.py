"""What every `locomotion` command shares: its errors, the progress bar, reading clips (`-` is standard
input), writing outputs (`-` is standard output; an existing file is kept unless --force), status lines.

These sit below `main.py` (the root parser and `main()`), `commands.py` and `remote.py`, which all
import them, so that the command modules never import `main` and `main` can import them.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

from locomotion.errors import BvhError
from locomotion.io.bvh import read_bvh, write_bvh

STDIO = "-"
CLIP_HELP = "BVH file (- reads standard input)"
OUTPUT_HELP = "output BVH file (- writes standard output)"
ROLES_HELP = "JSON object (or file) mapping roles to joint names; wins over detection"


class CliError(Exception):
    """A message for the user; the command exits with 1."""


class UsageError(CliError):
    """Options that do not go together or a value out of range: exits with 2, like argparse's own errors."""


def add_force(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The --force option of a command that writes files."""
    parser.add_argument("-f", "--force", action="store_true", help="overwrite output files that exist")
    return parser


def quiet(args) -> bool:
    return bool(getattr(args, "quiet", False))


def say(args, message: str) -> None:
    """A status line: on stdout, or on stderr when stdout carries the output; nothing with --quiet."""
    if quiet(args):
        return
    to_stdout = STDIO not in (getattr(args, "output", None), getattr(args, "report", None))
    print(message, file=sys.stdout if to_stdout else sys.stderr)


def warn(warnings: list[str]) -> None:
    """A report's warnings, one line each on stderr."""
    for warning in warnings:
        print(f"warning: {warning}", file=sys.stderr)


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


def progress_for(args, label: str):
    """The progress callback of a command: a ProgressBar, or nothing with --quiet."""
    return (lambda fraction, message="": None) if quiet(args) else ProgressBar(label)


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


def write_text(path: str, text: str) -> None:
    if path == STDIO:
        sys.stdout.write(text)
        sys.stdout.flush()
    else:
        Path(path).write_text(text)


def write_bytes(path: str, data: bytes) -> None:
    if path == STDIO:
        sys.stdout.buffer.write(data)
        sys.stdout.flush()
    else:
        Path(path).write_bytes(data)


def write_motion(motion, path: str, precision: int = 6, layout: str = "source") -> None:
    write_text(path, write_bvh(motion, precision=precision, layout=layout))


def write_report(path: str, report: dict) -> None:
    write_text(path, json.dumps(report, indent=2) + "\n")


def read_clip(path: str):
    """The Motion of a clip argument (`-` reads standard input); a BVH error becomes a CliError."""
    try:
        if path == STDIO:
            motion = read_bvh(sys.stdin.buffer.read())
            return dataclasses.replace(motion, name=motion.name or "stdin")
        return read_bvh(Path(path))
    except BvhError as error:
        raise CliError(f"standard input: {error}" if path == STDIO else str(error)) from None


def read_json(path: str, what: str):
    try:
        return json.loads(Path(path).read_text())
    except OSError as error:
        raise CliError(f"cannot read the {what} file {path}: {error.strerror}") from None
    except json.JSONDecodeError as error:
        raise CliError(f"{what} file {path} is not valid JSON: line {error.lineno}: {error.msg}") from None


def absolute(path: str) -> str:
    return str(Path(path).resolve())


def beside(path: str, base: Path) -> str:
    """`path` as given when it is absolute or exists, else relative to the folder `base`."""
    candidate = Path(path)
    return str(candidate if candidate.is_absolute() or candidate.exists() else base / candidate)


def print_json(data) -> None:
    print(json.dumps(data, indent=2))


def text_table(rows: list[list], header: list[str]) -> str:
    cells = [header] + [["" if v is None else (f"{v:.3f}" if isinstance(v, float) else str(v)) for v in row]
                        for row in rows]
    widths = [max(len(r[k]) for r in cells) for k in range(len(header))]
    lines = ["  ".join(c.rjust(w) if k else c.ljust(w) for k, (c, w) in enumerate(zip(row, widths))) for row in cells]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)
