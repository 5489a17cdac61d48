"""What the project writes imports in Blender's own BVH importer with the same bones, frame count and fps.

Each file goes through ../shared/tools/blender_check.py in `blender -b`. The tests skip when
`blender` is not on PATH, and fail instead when LOCOMOTION_REQUIRE_BLENDER=1 (`.ci/run` sets it
once Blender is installed), so CI cannot pass them by skipping.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

from locomotion import read_bvh, write_bvh
from locomotion.core.ops import resample

BLENDER_CHECK = Path(__file__).resolve().parents[3].parent / "shared" / "tools" / "blender_check.py"
BLENDER_OK = re.compile(r"^BLENDER_OK bones=(\d+) start=(-?\d+) end=(-?\d+) fps=([0-9.]+)$", re.M)


def _require_blender() -> bool:
    return os.environ.get("LOCOMOTION_REQUIRE_BLENDER", "").lower() not in ("", "0", "false", "no")


@pytest.fixture(scope="module")
def blender() -> str:
    """The blender executable; skips without it, fails instead under LOCOMOTION_REQUIRE_BLENDER=1."""
    executable = shutil.which("blender")
    message = None
    if executable is None:
        message = "blender is not on PATH"
    elif not BLENDER_CHECK.is_file():
        message = f"the Blender import script {BLENDER_CHECK} is missing"
    if message:
        if _require_blender():
            pytest.fail(message + " (LOCOMOTION_REQUIRE_BLENDER is set)")
        pytest.skip(message)
    return executable


@dataclass(frozen=True)
class BlenderImport:
    """What Blender made of a BVH file: armature bones, action frame range, scene fps."""

    bones: int
    start: int
    end: int
    fps: float

    @property
    def frames(self) -> int:
        return self.end - self.start + 1


def blender_import(blender: str, path: Path) -> BlenderImport:
    """Import `path` with Blender's BVH importer (background, factory settings)."""
    result = subprocess.run([blender, "-b", "--factory-startup", "--python", str(BLENDER_CHECK), "--", str(path)],
                            capture_output=True, text=True, timeout=300)
    found = BLENDER_OK.search(result.stdout)
    assert found, (f"Blender could not import {path.name} (exit {result.returncode}):\n"
                   f"{result.stdout[-2000:]}\n{result.stderr[-2000:]}")
    bones, start, end, fps = found.groups()
    return BlenderImport(int(bones), int(start), int(end), float(fps))


def locomotion_cli(*args: str) -> subprocess.CompletedProcess:
    """The `locomotion` console script of this environment (the module when the script is not installed)."""
    script = Path(sys.executable).with_name("locomotion")
    command = [str(script)] if script.is_file() else [sys.executable, "-m", "locomotion.cli.main"]
    result = subprocess.run([*command, *args], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, f"locomotion {' '.join(args)} failed:\n{result.stderr[-2000:]}"
    return result


def assert_imports_as(blender: str, path: Path, bones: int, frames: int, fps: float) -> None:
    imported = blender_import(blender, path)
    assert (imported.bones, imported.start, imported.frames) == (bones, 1, frames), \
        f"{path.name}: Blender saw {imported}, expected {bones} bones and frames 1-{frames}"
    assert imported.fps == pytest.approx(fps, abs=2e-3), f"{path.name}: Blender set {imported.fps} fps, expected {fps}"


@pytest.fixture(scope="module")
def walk(shared_data: Path) -> Path:
    return shared_data / "bandai" / "walk_normal_001.bvh"


def test_shared_clip_written_back_and_resampled(blender, walk, tmp_path):
    motion = read_bvh(walk)
    bones = motion.skeleton.joint_count
    # The original first: Blender and our reader must agree on the input before outputs mean anything.
    assert_imports_as(blender, walk, bones, motion.frame_count, motion.fps)
    written = tmp_path / "written.bvh"
    write_bvh(motion, written)
    assert_imports_as(blender, written, bones, motion.frame_count, motion.fps)
    resampled = tmp_path / "resampled_60.bvh"
    write_bvh(resample(motion, 60), resampled)   # rotations rebuilt from quaternions, new frame time
    assert_imports_as(blender, resampled, bones, 2 * motion.frame_count - 1, 60.0)


def test_loop_cycle_from_the_cli(blender, walk, tmp_path):
    analysis = json.loads(locomotion_cli("analyze", str(walk), "--json").stdout)
    cycle_frames = analysis["cycle"]["frames"]
    output = tmp_path / "cycle.bvh"
    locomotion_cli("cycle", str(walk), "-o", str(output), "--repeat", "3")
    motion = read_bvh(walk)
    assert_imports_as(blender, output, motion.skeleton.joint_count, 3 * cycle_frames, motion.fps)


def test_transfer_output_from_the_cli(blender, walk, shared_data, tmp_path):
    output, report_path = tmp_path / "transfer.bvh", tmp_path / "report.json"
    locomotion_cli("transfer", "--input", str(walk), "--timing", str(shared_data / "bandai" / "walk_tired_001.bvh"),
                   "--cycles", "2", "--fps", "60", "--report", str(report_path), "-o", str(output))
    report = json.loads(report_path.read_text())
    assert report["output_fps"] == pytest.approx(60.0)
    bones = read_bvh(walk).skeleton.joint_count
    assert_imports_as(blender, output, bones, report["output_frames"] * report["cycles"], 60.0)
