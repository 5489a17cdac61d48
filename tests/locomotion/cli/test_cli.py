"""The `locomotion` command: help, exit codes, clear errors without tracebacks."""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
from importlib.metadata import EntryPoint

import pytest

from locomotion.cli.commands import transfer_params
from locomotion.cli.main import build_parser, main
from locomotion.timing.options import FIELDS, METHODS, SUCCESSION_METHODS, WARPS, TransferOptions, field_help

SUBCOMMANDS = ["info", "convert", "synth", "analyze", "cycle", "table", "transfer", "synthesize", "serve"]


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "locomotion.cli.main", *args], capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize("command", SUBCOMMANDS)
def test_every_subcommand_has_help(command, capsys):
    with pytest.raises(SystemExit) as exit_info:
        build_parser().parse_args([command, "--help"])
    assert exit_info.value.code == 0
    assert command in capsys.readouterr().out


def test_bad_usage_exits_2():
    result = run("info")
    assert result.returncode == 2
    assert "required" in result.stderr


def test_missing_file_is_a_clear_error(tmp_path):
    result = run("info", str(tmp_path / "nope.bvh"))
    assert result.returncode == 1
    assert "no such file" in result.stderr
    assert "Traceback" not in result.stderr


def test_malformed_file_names_the_line(tmp_path):
    bad = tmp_path / "bad.bvh"
    bad.write_text("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n  CHANNELS 3 Xposition Yposition Wrotation\n}\nMOTION\n")
    result = run("analyze", str(bad))
    assert result.returncode == 1
    assert "line 5" in result.stderr and "unknown channel 'Wrotation'" in result.stderr
    assert "Traceback" not in result.stderr


def test_info_and_analyze_json_on_a_real_clip(shared_data, capsys):
    clip = str(shared_data / "bandai" / "walk_normal_001.bvh")
    assert main(["info", clip, "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["up_axis"] == "y" and info["units"] == "cm" and info["rig"]["left_ankle"] == "Foot_L"
    assert main(["analyze", clip, "--json"]) == 0
    analysis = json.loads(capsys.readouterr().out)
    assert {"frames", "fps", "leg_length", "up_axis", "stances", "phases", "cycle"} <= set(analysis)
    assert [s["ss"] for s in analysis["stances"]] == sorted(s["ss"] for s in analysis["stances"])
    assert {s["foot"] for s in analysis["stances"]} == {"left", "right"}
    assert analysis["cycle"]["end"] > analysis["cycle"]["start"]


def test_cycle_command_writes_a_loop(shared_data, tmp_path, capsys):
    from locomotion import read_bvh
    out = tmp_path / "cycle.bvh"
    clip = str(shared_data / "bandai" / "walk_tired_001.bvh")
    assert main(["cycle", clip, "-o", str(out), "--repeat", "2"]) == 0
    looped = read_bvh(out)
    assert "repeated 2 times" in capsys.readouterr().out
    assert main(["analyze", clip, "--json"]) == 0
    cycle = json.loads(capsys.readouterr().out)["cycle"]
    assert looped.frame_count == 2 * (cycle["end"] - cycle["start"])


def test_cycle_of_a_bow_fails_with_the_reason(shared_data, capsys):
    result = run("cycle", str(shared_data / "bandai" / "bow_normal_001.bvh"), "-o", "/dev/null")
    assert result.returncode == 1
    assert "not locomotion" in result.stderr


def test_table_lists_every_clip(shared_data, capsys):
    clips = [str(shared_data / "bandai" / f"walk_{s}_001.bvh") for s in ("normal", "tired")]
    assert main(["table", *clips, "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["clip"] for r in rows] == clips
    assert all(r["table"]["left"]["stances"] > 0 for r in rows)


def test_zero_fps_and_empty_clips_are_clear_errors(shared_data, tmp_path):
    clip = shared_data / "bandai" / "walk_normal_001.bvh"
    result = run("convert", str(clip), "--fps", "0", "-o", str(tmp_path / "out.bvh"))
    assert result.returncode == 2 and "--fps must be positive" in result.stderr
    text = clip.read_text()
    header, motion = text.split("MOTION", 1)
    empty = tmp_path / "empty.bvh"
    empty.write_text(header + "MOTION\nFrames: 0\nFrame Time: 0.0333333\n")
    result = run("info", str(empty))
    assert result.returncode == 1 and "the clip has no frames" in result.stderr
    assert "Traceback" not in result.stderr


def _subparser(parser, *names):
    for name in names:
        parser = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction)).choices[name]
    return parser


@pytest.mark.parametrize("command", [["transfer"], ["remote", "transfer"]])
def test_the_transfer_options_are_the_library_s(command, tmp_path):
    """Choices, defaults and help of --method ... --mirror-half come from TransferOptions' fields."""
    parser = build_parser()
    actions = {a.dest: a for a in _subparser(parser, *command)._actions}
    for name, choices in (("method", METHODS), ("succession", SUCCESSION_METHODS), ("warp", WARPS)):
        assert tuple(actions[name].choices) == choices and actions[name].default == FIELDS[name].default
    flags = {"leg_timing": "--one-warp", "shift": "--no-shift", "scale": "--no-scale", "mirror_half": "--mirror-half"}
    for name in ("method", "succession", "warp", "leg_timing", "shift", "scale", "cycles", "stretch", "fps",
                 "mirror_half"):
        assert field_help(name) in actions[name].help and actions[name].default == FIELDS[name].default, name
        if name in flags:
            assert actions[name].option_strings == [flags[name]]
    extra = ["--server", "http://127.0.0.1:1"] if command[0] == "remote" else []
    base = [*command, *extra, "--input", "in.bvh", "--timing", "src.bvh", "-o", str(tmp_path / "out.bvh")]
    assert TransferOptions.from_mapping(transfer_params(parser.parse_args(base))) == TransferOptions()
    changed = transfer_params(parser.parse_args(base + ["--one-warp", "--no-shift", "--no-scale", "--mirror-half"]))
    assert TransferOptions.from_mapping(changed) == TransferOptions(leg_timing=False, shift=False, scale=False,
                                                                    mirror_half=True)


def test_a_library_only_install_says_which_extra_serves(monkeypatch, capsys):
    import locomotion.cli.main as cli
    monkeypatch.setattr(cli, "entry_points", lambda group: [])
    for argv in (["serve"], ["serve", "--port", "1"], ["serve", "--help"], ["worker", "--ping"]):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err == f"locomotion {argv[0]} needs the service: pip install 'locomotion[service]'\n", argv
    with pytest.raises(SystemExit):
        build_parser().parse_args(["--help"])
    assert "serve               (not installed: pip install 'locomotion[service]')" in capsys.readouterr().out


def test_a_hook_that_does_not_load_says_why_and_the_other_commands_run(monkeypatch, capsys, tmp_path):
    import locomotion.cli.main as cli
    broken = EntryPoint(name="serve", value="no_such_package.cli:add_serve", group="locomotion.commands")
    monkeypatch.setattr(cli, "entry_points", lambda group: [broken])
    assert main(["serve", "--port", "1"]) == 1
    err = capsys.readouterr().err
    assert err.startswith("locomotion serve: cannot load no_such_package.cli:add_serve") and "No module" in err
    assert main(["worker"]) == 2  # not provided by the broken hook: the placeholder
    capsys.readouterr()
    assert main(["synth", "--cycles", "2", "--fps", "30", "-q", "-o", str(tmp_path / "walk.bvh")]) == 0


def test_importing_the_cli_pulls_neither_the_service_nor_httpx_nor_matplotlib():
    code = ("import sys, locomotion.cli.main; "
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'service', 'httpx', 'matplotlib'}))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0 and result.stdout.strip() == "[]", result.stderr
