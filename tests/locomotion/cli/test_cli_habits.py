"""The `locomotion` command keeps Unix habits: --version, help for every option, `-` for standard
input and output, --quiet, --force, clear errors for outputs, and exit 2 for every usage error."""
from __future__ import annotations

import argparse
import io
import json
import subprocess
import sys
from pathlib import Path

import pytest

from locomotion.io.bvh import read_bvh, write_bvh
from locomotion.cli.main import build_parser, main
from locomotion.samples.synth import synth_walk


def run(*args: str, stdin: bytes | None = None, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "locomotion.cli.main", *args], input=stdin, capture_output=True,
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


def _main(monkeypatch, capsysbinary, *args: str, stdin: bytes = b"") -> tuple[int, bytes, bytes]:
    """`locomotion ARGS` in this process (the subprocess tests above cover the real command)."""
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(stdin)))
    try:
        code = main(list(args))
    except SystemExit as exit_:  # argparse's own usage errors
        code = exit_.code
    captured = capsysbinary.readouterr()
    return code, captured.out, captured.err


def test_stdin_and_stdout_pipe(clips, tmp_path):
    data = clips["basic"].read_bytes()
    info = run("info", "-", "--json", stdin=data)
    assert info.returncode == 0, info.stderr
    assert json.loads(info.stdout)["frames"] == read_bvh(clips["basic"]).frame_count
    converted = run("convert", "-", "-o", "-", "--fps", "15", stdin=data)
    assert converted.returncode == 0, converted.stderr
    assert read_bvh(converted.stdout).fps == pytest.approx(15)
    assert b"wrote -" in converted.stderr  # the status line goes to stderr, the BVH to stdout
    transferred = run("transfer", "--input", "-", "--timing", str(clips["tired"]), "-o", "-", stdin=data)
    assert transferred.returncode == 0, transferred.stderr
    assert b"transfer [" in transferred.stderr and transferred.stdout.startswith(b"HIERARCHY")
    out = tmp_path / "out.bvh"
    assert main(["transfer", "--input", str(clips["basic"]), "--timing", str(clips["tired"]), "-o", str(out),
                 "-q"]) == 0
    assert transferred.stdout == out.read_bytes()  # the same BVH as the file


def test_stdin_and_stdout_in_process(clips, monkeypatch, capsysbinary):
    code, out, err = _main(monkeypatch, capsysbinary, "cycle", "-", "-o", "-", stdin=clips["basic"].read_bytes())
    assert code == 0 and read_bvh(out).frame_count > 0 and b"wrote -" in err
    code, _, err = _main(monkeypatch, capsysbinary, "transfer", "--input", str(clips["basic"]), "--timing",
                         str(clips["tired"]), "-o", "-", "--report", "-")
    assert code == 2 and b"cannot both write standard output" in err
    code, _, err = _main(monkeypatch, capsysbinary, "transfer", "--input", "-", "--timing", "-", "-o", "-")
    assert code == 2 and b"standard input can be read once" in err
    broken = (b"HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n  CHANNELS 3 Xposition Yposition Wrotation\n}\n"
              b"MOTION\nFrames: 1\nFrame Time: 0.0333\n0 0 0\n")
    code, _, err = _main(monkeypatch, capsysbinary, "info", "-", stdin=broken)
    assert code == 1 and b"standard input: line 5: unknown channel 'Wrotation'" in err


def test_force_and_quiet(clips, tmp_path):
    out = tmp_path / "out.bvh"
    out.write_bytes(b"keep me")
    refused = run("transfer", "--input", str(clips["basic"]), "--timing", str(clips["tired"]), "-o", str(out))
    assert refused.returncode == 1 and b"the output " + str(out).encode() + b" exists; pass --force" in refused.stderr
    assert out.read_bytes() == b"keep me" and b"transfer [" not in refused.stderr  # refused before any work
    forced = run("convert", str(clips["basic"]), "-o", str(out), "--force", "--quiet")
    assert forced.returncode == 0 and forced.stdout == b"" and forced.stderr == b""
    assert read_bvh(out).frame_count == read_bvh(clips["basic"]).frame_count


def test_every_writing_command_keeps_existing_outputs(clips, tmp_path, monkeypatch, capsysbinary):
    out = tmp_path / "out.bvh"
    out.write_bytes(b"keep me")
    for command in (["convert", str(clips["basic"])], ["cycle", str(clips["basic"])], ["synth"]):
        code, _, err = _main(monkeypatch, capsysbinary, *command, "-o", str(out))
        assert code == 1 and b"--force" in err and out.read_bytes() == b"keep me", command
        code, stdout, err = _main(monkeypatch, capsysbinary, *command, "-o", str(out), "-f", "-q")
        assert code == 0 and stdout == err == b"" and out.read_bytes().startswith(b"HIERARCHY"), command
        out.write_bytes(b"keep me")
    report = tmp_path / "report.json"
    report.write_text("{}")
    code, _, err = _main(monkeypatch, capsysbinary, "transfer", "--input", str(clips["basic"]), "--timing",
                         str(clips["tired"]), "-o", str(tmp_path / "new.bvh"), "--report", str(report))
    assert code == 1 and b"--report file" in err and not (tmp_path / "new.bvh").exists()
    code, _, err = _main(monkeypatch, capsysbinary, "convert", str(clips["basic"]), "-o",
                         str(tmp_path / "no" / "such" / "out.bvh"))
    assert code == 1 and b"the folder " in err and b"does not exist" in err and b"Errno" not in err
    code, _, err = _main(monkeypatch, capsysbinary, "convert", str(clips["basic"]), "-o", str(tmp_path))
    assert code == 1 and b"is a folder" in err
    code, _, _ = _main(monkeypatch, capsysbinary, "cycle", str(clips["basic"]), "-o", "/dev/null")
    assert code == 0  # a device is not a file to keep


def test_a_usage_error_exits_2(tmp_path):
    result = run("transfer", "--input", "in.bvh", "-o", "out.bvh", cwd=tmp_path)  # the case: no --timing
    assert result.returncode == 2 and b"usage error" in result.stderr and b"--timing" in result.stderr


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
def test_every_usage_error_exits_2(args, clips, tmp_path, monkeypatch, capsysbinary):
    monkeypatch.chdir(tmp_path)
    args = [str(clips["basic"]) if a == "IN" else a.replace("IN", str(clips["basic"])) for a in args]
    code, _, err = _main(monkeypatch, capsysbinary, *args)
    assert code == 2, (args, err)
    assert b"usage" in err and b"Traceback" not in err
    assert not (tmp_path / "out.bvh").exists()
