"""Parser limits against hostile clips: the frame time a clip may claim, and hierarchies whose
parsing would cost far more memory than their size (issue 10)."""
from __future__ import annotations

import re
import tracemalloc

import pytest

from locomotion import BvhError, BvhLimits, read_bvh

from test_bvh import SIMPLE


def _with_frame_time(text: str, value: str) -> str:
    return re.sub(r"Frame Time: \S+", f"Frame Time: {value}", text)


@pytest.mark.parametrize("value", ["0.000001", "0.00000001", "1e-12", "1e300", "11", "0.00009"])
def test_frame_time_outside_the_range_is_an_error_naming_its_line(value):
    with pytest.raises(BvhError) as caught:
        read_bvh(_with_frame_time(SIMPLE, value))
    assert caught.value.line == 18
    assert "Frame Time" in str(caught.value) and value in str(caught.value)
    assert "0.0001 to 10 s" in str(caught.value)


@pytest.mark.parametrize("value", ["0.0001", "10", "0.008333333"])
def test_frame_times_at_and_inside_the_bounds_are_read(value):
    assert read_bvh(_with_frame_time(SIMPLE, value)).frame_time == float(value)


def test_frame_time_bounds_are_configurable():
    limits = BvhLimits(min_frame_time=0.01, max_frame_time=0.02)
    with pytest.raises(BvhError, match="outside 0.01 to 0.02 s"):
        read_bvh(SIMPLE, limits)
    assert read_bvh(_with_frame_time(SIMPLE, "0.015"), limits).fps == pytest.approx(1 / 0.015)


def test_frame_time_on_a_real_clip_at_one_millionth_of_a_second(bandai_walks):
    data = bandai_walks[0].read_bytes()
    hostile = re.sub(rb"Frame Time:[^\n]*", b"Frame Time: 0.000001", data)
    line = data[:data.index(b"Frame Time")].count(b"\n") + 1
    with pytest.raises(BvhError) as caught:
        read_bvh(hostile)
    assert caught.value.line == line


@pytest.mark.parametrize("head", [b"HIERARCHY\n", b"HIERARCHY\nROOT Hips\n", b"HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n"])
def test_a_hierarchy_of_millions_of_braces_costs_a_small_multiple_of_its_size(head):
    braces = 4 << 20
    data = head + b"{" * braces + b"\nMOTION\nFrames: 0\nFrame Time: 0.1\n"
    tracemalloc.start()
    try:
        with pytest.raises(BvhError) as caught:
            read_bvh(data)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert caught.value.line == head.count(b"\n") + 1
    assert peak < 4 * len(data), f"peak {peak} bytes for a {len(data)}-byte file"


def test_end_sites_are_limited_like_joints():
    site = " End Site\n {\n  OFFSET 0 1 0\n }\n"
    text = ("HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 0\n" + site * 11
            + "}\nMOTION\nFrames: 1\nFrame Time: 0.1\n\n")
    with pytest.raises(BvhError, match="more than 10 End Sites"):
        read_bvh(text, BvhLimits(max_joints=10))
    assert len(read_bvh(text, BvhLimits(max_joints=11)).skeleton.end_sites) == 11
