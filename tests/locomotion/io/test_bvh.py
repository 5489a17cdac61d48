"""BVH reading and writing: real clips, every dialect, a malformed corpus, limits, property tests."""
from __future__ import annotations

import re
import string
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from locomotion import BvhError, BvhLimits, Motion, Skeleton, read_bvh, write_bvh
from locomotion.core.skeleton import ALL_CHANNELS

MALFORMED = Path(__file__).parent / "malformed"

SIMPLE = """HIERARCHY
ROOT Hips
{
  OFFSET 0 90 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Spine
  {
    OFFSET 0 10 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 0 20 0
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.0333333
0 90 0 0 0 0 1 2 3
0 90 1 0 0 0 1 2 3
0 90 2 0 0 0 1 2 3
"""
SIMPLE_FRAMES = np.array([[0, 90, k, 0, 0, 0, 1, 2, 3] for k in range(3)], dtype=float)


def motion_values(text: str) -> list[str]:
    """The number tokens after the Frame Time line."""
    body = text.split("Frame Time", 1)[1].split("\n", 1)[1]
    return body.split()


def assert_same_motion(a: Motion, b: Motion, rtol: float = 0.0) -> None:
    assert a.skeleton.names == b.skeleton.names
    assert a.skeleton.channels == b.skeleton.channels
    np.testing.assert_array_equal(a.skeleton.parents, b.skeleton.parents)
    np.testing.assert_allclose(a.skeleton.offsets, b.skeleton.offsets, rtol=rtol)
    assert [j for j, _ in a.skeleton.end_sites] == [j for j, _ in b.skeleton.end_sites]
    for (_, x), (_, y) in zip(a.skeleton.end_sites, b.skeleton.end_sites):
        np.testing.assert_allclose(x, y, rtol=rtol)
    np.testing.assert_allclose(a.channels, b.channels, rtol=rtol)
    assert a.frame_time == pytest.approx(b.frame_time, rel=max(rtol, 1e-9))


# ---------------------------------------------------------------- real clips

def test_every_shared_clip_round_trips_value_for_value(bandai_clips):
    assert bandai_clips
    for path in bandai_clips:
        original = path.read_text()
        motion = read_bvh(path)
        assert motion.name == path.stem
        assert motion.skeleton.joint_count == 22 and motion.channels.shape[1] == 132
        assert motion.frame_count == int(re.search(r"Frames:\s*(\d+)", original).group(1))
        written = write_bvh(motion)
        # Value for value at 6 significant digits ("-0" and "0" are the same value).
        expected = [f"{float(v):.6g}".replace("-0", "0") if float(v) == 0 else f"{float(v):.6g}"
                    for v in motion_values(original)]
        assert motion_values(written) == expected, path.name
        again = read_bvh(written)
        assert_same_motion(motion, again)
        assert write_bvh(again) == written, path.name


def test_shared_clip_hierarchy_is_kept(bandai_clips):
    motion = read_bvh(bandai_clips[0])
    sk = motion.skeleton
    assert sk.names[:3] == ("joint_Root", "Hips", "Spine")
    assert all(c == ("Xposition", "Yposition", "Zposition", "Zrotation", "Xrotation", "Yrotation")
               for c in sk.channels)
    assert motion.frame_time == pytest.approx(0.0333333)
    assert {sk.names[j] for j, _ in sk.end_sites} >= {"Head", "Toes_L", "Toes_R", "Hand_L", "Hand_R"}
    # Position channels replace the OFFSET: Hips' translation is its channels, not its OFFSET.
    hips = sk.index("Hips")
    start = int(sk.channel_starts[hips])
    np.testing.assert_array_equal(motion.translations[:, hips], motion.channels[:, start:start + 3])


def test_path_str_bytes_and_text_inputs(bandai_clips, tmp_path):
    path = bandai_clips[0]
    by_path = read_bvh(path)
    for source in (str(path), path.read_bytes(), path.read_text()):
        np.testing.assert_array_equal(read_bvh(source).channels, by_path.channels)
    out = tmp_path / "out.bvh"
    text = write_bvh(by_path, out)
    assert out.read_text() == text


# ---------------------------------------------------------------- dialects

def test_simple_file():
    motion = read_bvh(SIMPLE)
    assert motion.skeleton.names == ("Hips", "Spine")
    np.testing.assert_array_equal(motion.channels, SIMPLE_FRAMES)
    assert motion.skeleton.end_sites[0][0] == 1
    np.testing.assert_array_equal(motion.skeleton.end_sites[0][1], [0, 20, 0])
    assert motion.fps == pytest.approx(30.0, rel=1e-5)


@pytest.mark.parametrize("transform", [
    pytest.param(lambda t: t.replace("\n", "\r\n"), id="crlf"),
    pytest.param(lambda t: t.replace("\n", "\r"), id="cr-only"),
    pytest.param(lambda t: t.replace("  ", "\t"), id="tabs"),
    pytest.param(lambda t: t.replace("\n", "\n\n  \n"), id="blank-lines"),
    pytest.param(lambda t: t.replace(" ", "   "), id="many-spaces"),
    pytest.param(lambda t: "\ufeff" + t, id="bom"),
    pytest.param(lambda t: re.sub(r"\n\s*\{", " {", t), id="brace-on-keyword-line"),
    pytest.param(lambda t: re.sub(r"\s*\n\s*", " ", t.split("MOTION")[0]) + "\nMOTION" + t.split("MOTION")[1],
                 id="hierarchy-on-one-line"),
    pytest.param(lambda t: t.replace("Frames: 3", "Frames:\t3").replace("Frame Time: 0.0333333",
                                                                        "Frame Time:\t.0333333"),
                 id="tab-after-colon"),
    pytest.param(lambda t: t.replace(" 90 ", " 9.0e1 ").replace("OFFSET 0 10 0", "OFFSET 0 1E+1 0"),
                 id="scientific"),
    pytest.param(lambda t: t.replace("\n0 90", "\n  0 90").replace("1 2 3\n", "1 2 3   \n"),
                 id="padded-frame-lines"),
    pytest.param(lambda t: t.rstrip("\n"), id="no-final-newline"),
    pytest.param(lambda t: t + "\n\n\n", id="trailing-blank-lines"),
    pytest.param(lambda t: t.replace("Zrotation", "zrotation").replace("End Site", "end site"),
                 id="keyword-case"),
])
def test_dialects_parse_the_same(transform):
    text = transform(SIMPLE)
    for source in (text, text.encode("utf-8")):
        motion = read_bvh(source)
        assert motion.skeleton.names == ("Hips", "Spine")
        assert motion.skeleton.channels[1] == ("Zrotation", "Xrotation", "Yrotation")
        np.testing.assert_allclose(motion.channels, SIMPLE_FRAMES)
        np.testing.assert_allclose(motion.skeleton.offsets, [[0, 90, 0], [0, 10, 0]])
        np.testing.assert_allclose(motion.skeleton.end_sites[0][1], [0, 20, 0])


def test_bom_on_a_file(tmp_path):
    path = tmp_path / "bom.bvh"
    path.write_bytes(b"\xef\xbb\xbf" + SIMPLE.replace("\n", "\r\n").encode())
    np.testing.assert_array_equal(read_bvh(path).channels, SIMPLE_FRAMES)


def test_frame_time_without_leading_zero():
    motion = read_bvh(SIMPLE.replace("0.0333333", ".0083333"))
    assert motion.frame_time == pytest.approx(0.0083333)
    assert motion.fps == pytest.approx(120.0, rel=1e-4)


def test_names_with_colons_and_dots():
    text = SIMPLE.replace("ROOT Hips", "ROOT mixamorig:Hips").replace("JOINT Spine", "JOINT spine.001")
    motion = read_bvh(text)
    assert motion.skeleton.names == ("mixamorig:Hips", "spine.001")
    assert read_bvh(write_bvh(motion)).skeleton.names == motion.skeleton.names


CMU_LIKE = """HIERARCHY
ROOT Hips
{
\tOFFSET 0.00000 0.00000 0.00000
\tCHANNELS 6 Xposition Yposition Zposition Zrotation Yrotation Xrotation
\tJOINT LeftUpLeg
\t{
\t\tOFFSET 3.91 -1.2e-1 0
\t\tCHANNELS 3 Xrotation Yrotation Zrotation
\t\tJOINT LeftLeg
\t\t{
\t\t\tOFFSET 0 -17.5 0
\t\t\tCHANNELS 1 Xrotation
\t\t\tEnd Site
\t\t\t{
\t\t\t\tOFFSET 0 -17 0
\t\t\t}
\t\t}
\t}
\tJOINT Marker
\t{
\t\tOFFSET 1 2 3
\t\tCHANNELS 0
\t}
\tJOINT Slider
\t{
\t\tOFFSET 5 6 7
\t\tCHANNELS 2 Zposition Yrotation
\t}
}
MOTION
Frames: 2
Frame Time: 0.008333333
1 2 3 10 20 30 40 50 60 70 80 90
-1 -2 -3 -10 -20 -30 -40 -50 -60 -70 -80 -90
"""


def test_channel_counts_orders_and_positions_on_any_joint():
    motion = read_bvh(CMU_LIKE)
    sk = motion.skeleton
    assert sk.names == ("Hips", "LeftUpLeg", "LeftLeg", "Marker", "Slider")
    assert [len(c) for c in sk.channels] == [6, 3, 1, 0, 2]
    assert [sk.rotation_order(j) for j in range(5)] == ["ZYX", "XYZ", "X", "", "Y"]
    np.testing.assert_array_equal(sk.parents, [-1, 0, 1, 0, 0])
    np.testing.assert_allclose(sk.offsets[1], [3.91, -0.12, 0])
    # Rotations follow each joint's own order; positions replace the OFFSET axis by axis.
    expected = Rotation.from_euler("ZYX", [10, 20, 30], degrees=True)
    got = Rotation.from_quat(motion.rotations[0, 0])
    assert (expected.inv() * got).magnitude() < 1e-12
    expected = Rotation.from_euler("XYZ", [40, 50, 60], degrees=True)
    assert (expected.inv() * Rotation.from_quat(motion.rotations[0, 1])).magnitude() < 1e-12
    assert (Rotation.from_euler("X", [70], degrees=True).inv()
            * Rotation.from_quat(motion.rotations[0, 2])).magnitude() < 1e-12
    np.testing.assert_array_equal(motion.rotations[:, 3], [[0, 0, 0, 1]] * 2)
    np.testing.assert_allclose(motion.translations[0, 3], [1, 2, 3])
    np.testing.assert_allclose(motion.translations[:, 4], [[5, 6, 80], [5, 6, -80]])
    np.testing.assert_allclose(motion.translations[1, 0], [-1, -2, -3])
    assert_same_motion(read_bvh(write_bvh(motion)), motion)


def test_zero_channel_skeleton():
    text = "HIERARCHY\nROOT A\n{\n OFFSET 0 0 0\n CHANNELS 0\n}\nMOTION\nFrames: 2\nFrame Time: 0.1\n\n\n"
    motion = read_bvh(text)
    assert motion.channels.shape == (2, 0) and motion.frame_count == 2
    assert read_bvh(write_bvh(motion)).frame_count == 2


def test_several_roots_and_zero_frames():
    text = SIMPLE.split("MOTION")[0].replace("ROOT Hips", "ROOT A") + SIMPLE.split("MOTION")[0].replace(
        "HIERARCHY\n", "").replace("Hips", "B").replace("Spine", "C") + "MOTION\nFrames: 0\nFrame Time: 0.5\n"
    motion = read_bvh(text)
    assert motion.skeleton.names == ("A", "Spine", "B", "C")
    np.testing.assert_array_equal(motion.skeleton.parents, [-1, 0, -1, 2])
    assert motion.channels.shape == (0, 18)
    assert_same_motion(read_bvh(write_bvh(motion)), motion)


def test_precision_is_configurable():
    motion = read_bvh(SIMPLE).with_channels(SIMPLE_FRAMES + np.pi)
    assert motion_values(write_bvh(motion))[0] == "3.14159"
    assert motion_values(write_bvh(motion, precision=10))[0] == "3.141592654"
    np.testing.assert_allclose(read_bvh(write_bvh(motion, precision=12)).channels, motion.channels, rtol=1e-11)


def test_writer_never_prints_negative_zero():
    motion = read_bvh(SIMPLE).with_channels(-SIMPLE_FRAMES * 0.0)
    assert "-0" not in write_bvh(motion).split("MOTION")[1]


# ---------------------------------------------------------------- malformed corpus

CORPUS = {
    "missing_hierarchy": (1, "missing HIERARCHY at the start of the file"),
    "missing_motion": (15, "missing MOTION section after the hierarchy"),
    "no_root": (2, "JOINT outside any ROOT (unbalanced braces?)"),
    "unbalanced_open": (16, "unbalanced braces: 1 block(s) not closed before MOTION; the block of joint 'Hips' "
                            "(line 2) has no closing '}'"),
    "unbalanced_close": (16, "unbalanced braces: '}' with no open block"),
    "unknown_channel": (9, "unknown channel 'Wrotation' on joint 'Spine'"),
    "channel_listed_twice": (9, "channel Zrotation listed twice on joint 'Spine'"),
    "too_many_channels": (9, "channel count must be 0 to 6, got 7"),
    "duplicate_joint": (6, "duplicate joint name 'Hips'"),
    "joint_in_end_site": (12, "JOINT inside an End Site"),
    "offset_not_finite": (8, "OFFSET is not a finite number (nan)"),
    "offset_too_short": (8, "expected a number for OFFSET, got 'CHANNELS'"),
    "hierarchy_not_utf8": (6, "hierarchy is not valid UTF-8 text (invalid continuation byte)"),
    "frames_line_missing": (18, "expected 'Frames:' line, got 'Frame Time: 0.0333333'"),
    "frames_not_whole": (17, "'Frames:' must be a whole number, got '2.5'"),
    "frame_time_zero": (18, "'Frame Time' must be positive, got 0"),
    "frame_time_negative": (18, "'Frame Time' must be positive, got -0.01"),
    "frame_time_not_a_number": (18, "expected a number for Frame Time, got 'fast'"),
    "wrong_value_count": (20, "frame 2 has 8 values, expected 9 (one per channel)"),
    "frames_more_than_data": (21, "'Frames: 5' but the file has 3 frame lines"),
    "frames_fewer_than_data": (21, "'Frames: 2' but the file has 3 frame lines"),
    "nan_value": (20, "frame 2, channel 4: value nan is not finite"),
    "infinite_value": (21, "frame 3, channel 8: value inf is not finite"),
    "not_a_number": (20, "frame 2: 'zero' is not a number"),
}


def test_corpus_is_complete():
    assert {p.stem for p in MALFORMED.glob("*.bvh")} == set(CORPUS)


@pytest.mark.parametrize("name", sorted(CORPUS))
def test_malformed_file_raises_its_own_message(name):
    line, message = CORPUS[name]
    path = MALFORMED / f"{name}.bvh"
    with pytest.raises(BvhError) as error:
        read_bvh(path)
    assert isinstance(error.value, ValueError)
    assert error.value.line == line
    assert error.value.reason == message
    assert str(error.value) == f"{path}: line {line}: {message}"
    # The same problem, the same message, from text given directly.
    with pytest.raises(BvhError) as from_bytes:
        read_bvh(path.read_bytes())
    assert (from_bytes.value.line, from_bytes.value.reason) == (line, message)


def test_missing_file():
    with pytest.raises(BvhError, match="no such file"):
        read_bvh("/nonexistent/clip.bvh")


def chain_text(depth: int, frames: int = 1) -> str:
    """A single chain `depth` joints deep, one Zrotation channel each."""
    lines = ["HIERARCHY"]
    for k in range(depth):
        lines += [("ROOT" if k == 0 else "JOINT") + f" J{k}", "{", "OFFSET 0 1 0", "CHANNELS 1 Zrotation"]
    lines += ["End Site", "{", "OFFSET 0 1 0", "}"] + ["}"] * depth
    lines += ["MOTION", f"Frames: {frames}", "Frame Time: 0.01"] + [" ".join(["1"] * depth)] * frames
    return "\n".join(lines) + "\n"


def test_deep_hierarchy_is_parsed_without_recursion():
    text = chain_text(300)
    motion = read_bvh(text, BvhLimits(max_depth=400))
    assert motion.skeleton.joint_count == 300
    np.testing.assert_array_equal(motion.skeleton.parents, np.arange(300) - 1)
    assert read_bvh(write_bvh(motion), BvhLimits(max_depth=400)).skeleton.names == motion.skeleton.names
    from locomotion.core.kinematics import global_pose
    positions = global_pose(motion).positions
    assert positions.shape == (1, 300, 3) and np.isfinite(positions).all()


def test_limit_on_nesting_depth():
    with pytest.raises(BvhError) as error:
        read_bvh(chain_text(300))
    assert error.value.reason == "hierarchy nested deeper than 256 (limit)"
    assert error.value.line == 1 + 256 * 4 + 2  # the '{' of joint 257


def test_limit_on_joints():
    with pytest.raises(BvhError) as error:
        read_bvh(chain_text(12), BvhLimits(max_joints=10))
    assert error.value.reason == "more than 10 joints (limit)"
    assert error.value.line == 1 + 10 * 4 + 1  # JOINT J10


def test_limit_on_frames():
    with pytest.raises(BvhError) as error:
        read_bvh(chain_text(2, frames=5), BvhLimits(max_frames=4))
    assert error.value.reason == "5 frames, over the limit of 4"
    assert error.value.line == chain_text(2).split("\n").index("Frames: 1") + 1
    assert read_bvh(chain_text(2, frames=4), BvhLimits(max_frames=4)).frame_count == 4


def test_limit_on_file_size(tmp_path):
    path = tmp_path / "big.bvh"
    path.write_text(SIMPLE)
    size = path.stat().st_size
    for source in (path, SIMPLE, SIMPLE.encode()):
        with pytest.raises(BvhError, match=f"file is {size} bytes, over the limit of 100"):
            read_bvh(source, BvhLimits(max_bytes=100))
    assert read_bvh(path, BvhLimits(max_bytes=size)).frame_count == 3


def test_bad_token_in_a_later_chunk_is_located(monkeypatch):
    import locomotion.io.bvh as bvh
    monkeypatch.setattr(bvh, "_CHUNK_BYTES", 64)  # many small chunks
    lines = SIMPLE.split("\n")
    rows = ["0 90 %d 0 0 0 1 2 3" % k for k in range(40)]
    rows[33] = "0 90 33 0 0 0 1 x2 3"
    text = "\n".join(lines[:16] + ["Frames: 40", lines[17]] + rows) + "\n"
    with pytest.raises(BvhError) as error:
        read_bvh(text)
    assert (error.value.line, error.value.reason) == (19 + 33, "frame 34: 'x2' is not a number")
    rows[33] = "0 90 33 0 0 0 1 2"
    with pytest.raises(BvhError) as error:
        read_bvh("\n".join(lines[:16] + ["Frames: 40", lines[17]] + rows) + "\n")
    assert (error.value.line, error.value.reason) == (52, "frame 34 has 8 values, expected 9 (one per channel)")
    rows[33] = "0 90 33 0 0 0 1 2 3"
    motion = read_bvh("\n".join(lines[:16] + ["Frames: 40", lines[17]] + rows) + "\n")
    np.testing.assert_array_equal(motion.channels[:, 2], np.arange(40))


# ---------------------------------------------------------------- property tests

NAME_CHARS = string.ascii_letters + string.digits + "_:.-"


@st.composite
def skeletons(draw) -> Skeleton:
    count = draw(st.integers(1, 7))
    names = draw(st.lists(st.text(NAME_CHARS, min_size=1, max_size=10).filter(lambda n: n != "MOTION"),
                          min_size=count, max_size=count, unique=True))
    parents = [-1]
    path = [0]  # the open chain from a root to the last joint: depth-first order
    for j in range(1, count):
        depth = draw(st.integers(0, len(path)))
        path = path[:depth]
        parents.append(path[-1] if path else -1)
        path.append(j)
    finite = st.floats(-1e4, 1e4, allow_nan=False, allow_infinity=False)
    offsets = draw(st.lists(st.tuples(finite, finite, finite), min_size=count, max_size=count))
    channels = tuple(tuple(draw(st.permutations(ALL_CHANNELS))[:draw(st.integers(0, 6))]) for _ in range(count))
    leaves = [j for j in range(count) if j not in parents]
    end_sites = tuple((j, np.array(draw(st.tuples(finite, finite, finite)))) for j in leaves
                      if draw(st.booleans()))
    return Skeleton(tuple(names), np.array(parents), np.array(offsets, dtype=float), channels, end_sites)


def rounded(values: np.ndarray, precision: int) -> np.ndarray:
    return np.vectorize(lambda v: float(f"{v:.{precision}g}"))(values) if np.size(values) else values


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(skeleton=skeletons(), frames=st.integers(0, 5), precision=st.integers(3, 12), data=st.data())
def test_write_then_read_is_identity(skeleton, frames, precision, data):
    values = np.array(data.draw(st.lists(
        st.floats(-1e5, 1e5, allow_nan=False, allow_infinity=False),
        min_size=frames * skeleton.channel_count, max_size=frames * skeleton.channel_count)),
        dtype=float).reshape(frames, skeleton.channel_count)
    frame_time = data.draw(st.floats(1e-4, 1.0))
    motion = Motion(skeleton, frame_time, values)
    back = read_bvh(write_bvh(motion, precision=precision))
    assert back.skeleton.names == skeleton.names and back.skeleton.channels == skeleton.channels
    np.testing.assert_array_equal(back.skeleton.parents, skeleton.parents)
    np.testing.assert_array_equal(back.channels, rounded(values, precision))
    np.testing.assert_array_equal(back.skeleton.offsets, rounded(skeleton.offsets, precision))
    assert [j for j, _ in back.skeleton.end_sites] == [j for j, _ in skeleton.end_sites]
    for (_, a), (_, b) in zip(back.skeleton.end_sites, skeleton.end_sites):
        np.testing.assert_array_equal(a, rounded(b, precision))
    assert back.frame_time == pytest.approx(frame_time, rel=1e-6)


ORDERS = ["".join(p) for p in __import__("itertools").permutations("XYZ")]


@settings(max_examples=40, deadline=None)
@given(orders=st.lists(st.sampled_from(ORDERS), min_size=1, max_size=4), seed=st.integers(0, 2**32 - 1),
       frames=st.integers(2, 60))
def test_motion_from_quaternions_is_continuous_and_exact(orders, seed, frames):
    rng = np.random.default_rng(seed)
    joints = len(orders)
    channels = tuple(tuple(f"{a}rotation" for a in order) + (("Xposition",) if j == 0 else ())
                     for j, order in enumerate(orders))
    skeleton = Skeleton(tuple(f"j{j}" for j in range(joints)), np.arange(joints) - 1, np.ones((joints, 3)),
                        channels)
    # Smooth Euler curves: first and last angles wander across +-180, the middle one stays
    # clear of gimbal lock; at most 3 degrees per frame on each angle.
    start = rng.uniform([-180, -60, -180], [180, 60, 180], (joints, 3))
    steps = rng.uniform(-3, 3, (frames, joints, 3))
    steps[0] = 0
    euler = start + np.cumsum(steps, axis=0)
    euler[..., 1] = np.clip(euler[..., 1], -70, 70)
    quats = np.stack([Rotation.from_euler(o, euler[:, j], degrees=True).as_quat()
                      for j, o in enumerate(orders)], axis=1)
    quats *= rng.choice([-1.0, 1.0], (frames, joints, 1))  # either hemisphere, frame by frame
    translations = np.zeros((frames, joints, 3))
    translations[:, 0, 0] = np.linspace(0, 10, frames)
    motion = Motion.from_pose(skeleton, 1 / 30, quats, translations)
    back = read_bvh(write_bvh(motion))
    for j, order in enumerate(orders):
        start_column = int(skeleton.channel_starts[j])
        angles = back.channels[:, start_column:start_column + 3]
        # No 360-degree flips: every step is as small as the input's steps.
        assert np.abs(np.diff(angles, axis=0)).max(initial=0) <= np.abs(np.diff(euler[:, j], axis=0)).max() + 1e-3
        got = Rotation.from_euler(order, angles, degrees=True)
        error = (got.inv() * Rotation.from_quat(quats[:, j])).magnitude()
        # 6 significant digits of each of three angles, which unwrapping may carry past 360.
        assert error.max() < np.deg2rad(3 * 5e-6 * max(100.0, np.abs(angles).max()))
    np.testing.assert_allclose(back.translations[:, 0, 0], translations[:, 0, 0], atol=1e-5)


def test_from_pose_unwraps_a_spinning_joint():
    skeleton = Skeleton(("spinner",), np.array([-1]), np.zeros((1, 3)), (("Yrotation", "Xrotation", "Zrotation"),))
    angles = np.linspace(0, 1080, 200)  # three full turns
    quats = Rotation.from_euler("Y", angles[:, None], degrees=True).as_quat()[:, None]
    motion = Motion.from_pose(skeleton, 1 / 60, quats, np.zeros((200, 1, 3)))
    np.testing.assert_allclose(motion.channels[:, 0], angles, atol=1e-9)
    np.testing.assert_allclose(motion.channels[:, 1:], 0, atol=1e-9)


def test_modified_real_clip_written_back(bandai_walks):
    motion = read_bvh(bandai_walks[0])
    rotations = motion.rotations * np.where(np.arange(motion.frame_count) % 2, -1.0, 1.0)[:, None, None]
    modified = Motion.from_pose(motion.skeleton, motion.frame_time, rotations, motion.translations)
    back = read_bvh(write_bvh(modified))
    error = (Rotation.from_quat(back.rotations.reshape(-1, 4)).inv()
             * Rotation.from_quat(motion.rotations.reshape(-1, 4))).magnitude()
    assert error.max() < 1e-5
    steps = np.abs(np.diff(back.channels, axis=0))
    assert steps.max() < np.abs(np.diff(motion.channels, axis=0)).max() + 1e-3
    np.testing.assert_allclose(back.translations, motion.translations, atol=1e-3)


@pytest.mark.parametrize("row, line, message", [
    ("0 90 1 0 0 0 1 2\x003", 20, "frame 2: '2\\x003' is not a number"),
    ("0 90 1 0 0 0 1 2 3\xa0", 20, "frame 2: '3\\xa0' is not a number"),
    ("0 90 1 0 0 0 1 2 0x3", 20, "frame 2: '0x3' is not a number"),
    ("0 90 1 0 0 0 1 2 3.0.0", 20, "frame 2: '3.0.0' is not a number"),
])
def test_odd_bytes_in_frame_lines(row, line, message):
    text = SIMPLE.replace("0 90 1 0 0 0 1 2 3", row)
    with pytest.raises(BvhError) as error:
        read_bvh(text)
    assert (error.value.line, error.value.reason) == (line, message)  # repr shows odd bytes escaped


def test_extra_frames_are_reported_at_the_first_extra_line():
    with pytest.raises(BvhError) as error:
        read_bvh(SIMPLE.replace("Frames: 3", "Frames: 1"))
    assert (error.value.line, error.value.reason) == (20, "'Frames: 1' but the file has 3 frame lines")


def test_writer_refuses_joints_out_of_depth_first_order():
    skeleton = Skeleton(("a", "b", "c", "d"), np.array([-1, 0, 0, 1]), np.zeros((4, 3)), ((),) * 4)
    with pytest.raises(ValueError, match="'d' comes after its parent 'b'"):
        write_bvh(Motion(skeleton, 0.1, np.zeros((1, 0))))
