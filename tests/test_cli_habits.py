"""The `locomotion` command keeps Unix habits: --version, help for every option, `-` for standard
input and output, --quiet, --force, clear errors for outputs, and exit 2 for every usage error."""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from locomotion.bvh import read_bvh, write_bvh
from locomotion.cli import build_parser
from locomotion.synth import synth_walk


def run(*args: str, stdin: bytes | None = None, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "locomotion.cli", *args], input=stdin, capture_output=True,
                          timeout=300, cwd=cwd)


@pytest.fixture(scope="module")
def clips(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("clips")
    out = {}
    for style in ("basic", "tired"):
        out[style] = folder / f"{style}.bvh"
        out[style].write_text(write_bvh(synth_walk(style, cycles=3, fps=30).motion))
    return out


def _parsers(parser: argparse.ArgumentParser, name: str = "locomotion"):
    yield name, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub_name, sub in action.choices.items():
                yield from _parsers(sub, f"{name} {sub_name}")


def test_version_and_a_help_text_for_every_option():
    result = run("--version")
    assert result.returncode == 0 and result.stdout.decode().startswith("locomotion ")
    assert result.stdout.decode().split()[1][0].isdigit()
    seen = 0
    for name, parser in _parsers(build_parser()):
        for action in parser._actions:
            if isinstance(action, argparse._SubParsersAction):
                continue
            seen += 1
            assert action.help and action.help != argparse.SUPPRESS, \
                f"{name} {'/'.join(action.option_strings) or action.dest} has no help text"
    assert seen > 60
    names = [name for name, _ in _parsers(build_parser())]
    assert "locomotion remote transfer" in names


def test_stdin_and_stdout(clips):
    data = clips["basic"].read_bytes()
    info = run("info", "-", "--json", stdin=data)
    assert info.returncode == 0, info.stderr
    assert json.loads(info.stdout)["frames"] == read_bvh(clips["basic"]).frame_count
    converted = run("convert", "-", "-o", "-", "--fps", "15", stdin=data)
    assert converted.returncode == 0, converted.stderr
    motion = read_bvh(converted.stdout)
    assert motion.fps == pytest.approx(15) and b"wrote -" in converted.stderr  # status on stderr, BVH on stdout
    transferred = run("transfer", "--input", "-", "--timing", str(clips["tired"]), "-o", "-", stdin=data)
    assert transferred.returncode == 0, transferred.stderr
    assert read_bvh(transferred.stdout).frame_count > 0
    report = run("transfer", "--input", str(clips["basic"]), "--timing", str(clips["tired"]), "-o", "-",
                 "--report", "-")
    assert report.returncode == 2 and b"cannot both write standard output" in report.stderr
    twice = run("transfer", "--input", "-", "--timing", "-", "-o", "-", stdin=data)
    assert twice.returncode == 2 and b"standard input can be read once" in twice.stderr
    broken = run("info", "-", stdin=b"HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n  CHANNELS 3 Xposition Yposition "
                                    b"Wrotation\n}\nMOTION\nFrames: 1\nFrame Time: 0.0333\n0 0 0\n")
    assert broken.returncode == 1 and b"Traceback" not in broken.stderr
    assert b"standard input: line 5: unknown channel 'Wrotation'" in broken.stderr


def test_quiet_force_and_output_errors(clips, tmp_path):
    out = tmp_path / "out.bvh"
    first = run("transfer", "--input", str(clips["basic"]), "--timing", str(clips["tired"]), "-o", str(out))
    assert first.returncode == 0 and b"wrote" in first.stdout and b"transfer [" in first.stderr
    written = out.read_bytes()
    out.write_bytes(b"keep me")
    again = run("transfer", "--input", str(clips["basic"]), "--timing", str(clips["tired"]), "-o", str(out))
    assert again.returncode == 1 and b"exists; pass --force to overwrite it" in again.stderr
    assert out.read_bytes() == b"keep me"
    forced = run("transfer", "--input", str(clips["basic"]), "--timing", str(clips["tired"]), "-o", str(out),
                 "--force", "--quiet")
    assert forced.returncode == 0 and forced.stdout == b"" and forced.stderr == b""
    assert out.read_bytes() == written
    for command in (["convert", str(clips["basic"])], ["cycle", str(clips["basic"])], ["synth"]):
        refused = run(*command, "-o", str(out))
        assert refused.returncode == 1 and b"--force" in refused.stderr, command
        assert run(*command, "-o", str(out), "-f", "-q").returncode == 0, command
    report = tmp_path / "report.json"
    report.write_text("{}")
    kept = run("transfer", "--input", str(clips["basic"]), "--timing", str(clips["tired"]), "-o",
               str(tmp_path / "new.bvh"), "--report", str(report))
    assert kept.returncode == 1 and b"--report file" in kept.stderr and not (tmp_path / "new.bvh").exists()
    missing = run("convert", str(clips["basic"]), "-o", str(tmp_path / "no" / "such" / "out.bvh"))
    assert missing.returncode == 1 and b"does not exist" in missing.stderr and b"Errno" not in missing.stderr
    folder = run("convert", str(clips["basic"]), "-o", str(tmp_path))
    assert folder.returncode == 1 and b"is a folder" in folder.stderr
    assert run("cycle", str(clips["basic"]), "-o", "/dev/null").returncode == 0  # devices are not files


@pytest.mark.parametrize("args", [
    ["transfer", "--input", "IN", "-o", "out.bvh"],                          # no --timing and no --stretch
    ["transfer", "--input", "IN", "--timing", "IN:0", "-o", "out.bvh"],       # a weight that is not positive
    ["transfer", "--input", "IN", "--stretch", "MS-ES", "-o", "out.bvh"],     # no factor
    ["transfer", "--input", "IN", "--timing", "IN", "--cycles", "0", "-o", "out.bvh"],
    ["convert", "IN", "--fps", "-3", "-o", "out.bvh"],
    ["synth", "--style", "nope", "-o", "out.bvh"],
    ["synth", "--cycles", "0", "-o", "out.bvh"],
    ["info", "IN", "--roles", "{not json"],
    ["info"],                                                                  # argparse's own errors
    ["transfer", "--input", "IN"],
    ["remote", "transfer", "--input", "IN", "--timing", "IN", "-o", "out.bvh"],  # no --server
    ["nonsense"],
])
def test_every_usage_error_exits_2(args, clips, tmp_path):
    args = [str(clips["basic"]) if a == "IN" else a.replace("IN", str(clips["basic"])) for a in args]
    result = run(*args, cwd=tmp_path)
    assert result.returncode == 2, (args, result.stderr)
    assert b"usage" in result.stderr and b"Traceback" not in result.stderr
    assert not (tmp_path / "out.bvh").exists()


def test_stdout_output_is_the_same_bvh_as_a_file(clips, tmp_path):
    out = tmp_path / "cycle.bvh"
    assert run("cycle", str(clips["basic"]), "-o", str(out)).returncode == 0
    piped = run("cycle", str(clips["basic"]), "-o", "-")
    assert piped.returncode == 0 and piped.stdout == out.read_bytes()
    np.testing.assert_array_equal(read_bvh(piped.stdout).channels, read_bvh(out).channels)
