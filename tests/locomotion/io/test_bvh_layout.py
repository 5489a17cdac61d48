"""The "rotations" output layout: roots with 6 channels and OFFSET 0, other joints rotations only.

three.js's BVHLoader (vendored, run under node) must put every joint where the project's own forward
kinematics puts it; with the clip's source layout it does not (it adds position channels to OFFSET).
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import warnings
from pathlib import Path

import numpy as np
import pytest

from locomotion import read_bvh, write_bvh
from locomotion.io.bvh import LAYOUTS, BvhLayoutWarning, rotations_layout
from locomotion.cli.main import main
from locomotion.core.kinematics import global_pose
from locomotion.pipeline import rig_of

ROOT = Path(__file__).resolve().parents[3]
VENDOR = ROOT / "locomotion_service" / "static" / "vendor"
THREE_READER = Path(__file__).parent / "js" / "three_bvh_world.mjs"

# Every joint carries 6 channels (as in the Bandai clips); Spine's are constant, Tail's move.
SIX_EVERYWHERE = """HIERARCHY
ROOT Hips
{
  OFFSET 0 90 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Spine
  {
    OFFSET 0 10 0
    CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 20 0
    }
  }
  JOINT Tail
  {
    OFFSET 0 -5 0
    CHANNELS 6 Xposition Yposition Zposition Yrotation Xrotation Zrotation
  }
}
MOTION
Frames: 3
Frame Time: 0.0333333
0 90 0 0 0 10   0 10 0 5 6 7   0 -5 0 0 0 0
1 91 0 0 20 10  0 10 0 5 6 9   0 -5 1 30 0 0
2 90 0 30 0 10  0 10 0 5 8 7   0 -6 2 0 0 45
"""

POSITIONS_ONLY_ROOT = """HIERARCHY
ROOT Hips
{
  OFFSET 0 90 0
  CHANNELS 3 Xposition Yposition Zposition
  JOINT Spine
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
  }
}
MOTION
Frames: 2
Frame Time: 0.01
0 90 0 0 0 10
4 91 0 0 20 10
"""


def _layout(text: str):
    motion = read_bvh(text.encode())
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        written = write_bvh(motion, layout="rotations")
    return motion, read_bvh(written.encode()), [w for w in caught if issubclass(w.category, BvhLayoutWarning)]


def test_constant_position_channels_move_into_the_offset_and_moving_ones_stay_with_a_warning():
    motion, out, caught = _layout(SIX_EVERYWHERE)
    sk = out.skeleton
    assert sk.channels[0] == ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")
    np.testing.assert_array_equal(sk.offsets[0], [0, 0, 0])
    assert sk.channels[1] == ("Zrotation", "Xrotation", "Yrotation")
    np.testing.assert_array_equal(sk.offsets[1], [0, 10, 0])
    assert sk.channels[2] == ("Xposition", "Yposition", "Zposition", "Yrotation", "Xrotation", "Zrotation")
    np.testing.assert_array_equal(sk.offsets[2], [0, 0, 0])
    assert len(caught) == 1 and "'Tail'" in str(caught[0].message)
    np.testing.assert_allclose(global_pose(out).positions, global_pose(motion).positions, atol=1e-9)
    np.testing.assert_allclose(out.rotations, motion.rotations, atol=1e-12)
    assert [j for j, _ in out.skeleton.end_sites] == [1]


def test_a_root_without_rotation_channels_still_gets_six():
    motion, out, caught = _layout(POSITIONS_ONLY_ROOT)
    assert len(out.skeleton.channels[0]) == 6 and not caught
    np.testing.assert_allclose(global_pose(out).positions, global_pose(motion).positions, atol=1e-9)


def test_rotations_layout_returns_its_warnings_and_unknown_layouts_are_refused():
    motion = read_bvh(SIX_EVERYWHERE.encode())
    converted, notes = rotations_layout(motion)
    assert converted.frame_count == motion.frame_count and len(notes) == 1 and "Tail" in notes[0]
    assert LAYOUTS == ("source", "rotations")
    with pytest.raises(ValueError, match="unknown BVH layout 'flat'"):
        write_bvh(motion, layout="flat")


def test_convert_layout_rotations_on_the_command_line(tmp_path, capsys):
    source = tmp_path / "six.bvh"
    source.write_text(SIX_EVERYWHERE)
    target = tmp_path / "out.bvh"
    assert main(["convert", str(source), "-o", str(target), "--layout", "rotations"]) == 0
    captured = capsys.readouterr()
    assert "'Tail'" in captured.err and "wrote" in captured.out
    out = read_bvh(target)
    assert out.skeleton.channels[1] == ("Zrotation", "Xrotation", "Yrotation")


def _node() -> str:
    node = shutil.which("node")
    if node is None:
        if os.environ.get("LOCOMOTION_REQUIRE_NODE", "").lower() not in ("", "0", "false", "no"):
            pytest.fail("node is not on PATH (LOCOMOTION_REQUIRE_NODE is set)")
        pytest.skip("node is not on PATH")
    return node


def _three_world(path: Path, stride: int) -> tuple[list[str], list[int], np.ndarray]:
    done = subprocess.run([_node(), str(THREE_READER), str(VENDOR), str(path), str(stride)],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)
    return result["names"], result["frames"], np.array(result["positions"])


def _three_error(motion, path: Path, stride: int = 3) -> float:
    """Largest distance, in leg lengths, between three.js's joints and the project's forward kinematics."""
    names, frames, three = _three_world(path, stride)
    assert names == list(motion.skeleton.names)
    ours = global_pose(motion).positions[frames]
    return float(np.linalg.norm(three - ours, axis=-1).max() / rig_of(motion)[1].leg_length)


@pytest.mark.realdata
@pytest.mark.parametrize("clip", ["bandai/walk_normal_001.bvh", "xia/depressed_18_000.bvh"])
def test_three_bvh_loader_reads_the_rotations_layout_where_our_kinematics_puts_the_joints(shared_data, tmp_path, clip):
    motion = read_bvh(shared_data / clip)
    target = tmp_path / "rotations.bvh"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", BvhLayoutWarning)  # Bandai's Hips really move: kept, as documented
        write_bvh(motion, target, layout="rotations")
    assert _three_error(motion, target) < 1e-3


@pytest.mark.realdata
def test_three_bvh_loader_misplaces_a_bandai_clip_in_its_source_layout(shared_data, tmp_path):
    # The interop problem the layout exists for: three.js adds 6-channel joints' positions to OFFSET.
    motion = read_bvh(shared_data / "bandai" / "walk_normal_001.bvh")
    target = tmp_path / "source.bvh"
    write_bvh(motion, target)
    assert _three_error(motion, target) > 0.5
