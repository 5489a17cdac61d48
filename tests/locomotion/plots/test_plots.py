"""Plots: structure, not pixels. SVGs hold the expected axes, labels and one mark per key time (by gid);
PNGs are valid, non-blank images of the requested size; missing data gives a clear PlotError."""
from __future__ import annotations

import io
import json
import re
import struct
import xml.etree.ElementTree as ET

import pytest
from matplotlib.image import imread

from locomotion import pipeline, read_bvh
from locomotion.gait.analysis import analyse
from locomotion.cli.main import build_parser, main
from locomotion.plots import CLIP_KINDS, REPORT_KINDS, render_clip_plot, render_report_plot, report_kinds
from locomotion.errors import PlotError
from locomotion.samples.synth import synth_walk

SVG = "{http://www.w3.org/2000/svg}"


def svg_ids(data: bytes) -> set[str]:
    root = ET.fromstring(data)
    return {element.get("id") for element in root.iter() if element.get("id")}


def svg_text(data: bytes) -> str:
    root = ET.fromstring(data)
    return " ".join("".join(element.itertext()) for element in root.iter(f"{SVG}text"))


def png_size(data: bytes) -> tuple[int, int]:
    assert data[:8] == b"\x89PNG\r\n\x1a\n", "not a PNG"
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def assert_png(data: bytes, size: tuple[int, int]) -> None:
    assert png_size(data) == size
    pixels = imread(io.BytesIO(data))
    assert pixels.shape[:2] == (size[1], size[0])
    assert pixels[..., :3].std() > 0.05, "the image is blank"


def keytime_marks(ids: set[str]) -> set[tuple[str, str, int]]:
    found = set()
    for gid in ids:
        match = re.fullmatch(r"keytime-(left|right)-(SS|MS|ES)-(\d+)", gid)
        if match:
            found.add((match.group(1), match.group(2), int(match.group(3))))
    return found


@pytest.fixture(scope="module")
def walk():
    walk = synth_walk("basic", cycles=3, fps=60)
    return walk, analyse(walk.motion)


def expected_marks(result) -> set[tuple[str, str, int]]:
    return {(s.foot, kind, frame) for s in result.keytimes.stances
            for kind, frame in (("SS", s.ss), ("MS", s.ms), ("ES", s.es))}


@pytest.mark.parametrize("kind", ["gait", "curves"])
def test_clip_svg_has_one_mark_per_key_time_and_labelled_axes(walk, kind):
    synth, result = walk
    data = render_clip_plot(synth.motion, result, kind, "svg", "synthetic walk", size=(900, 500))
    ids = svg_ids(data)
    marks = keytime_marks(ids)
    # The synthetic walk has 3 complete stances per foot; each gets SS, MS and ES marks.
    assert len(result.keytimes.stances) == len(synth.stances) == 6
    assert marks == expected_marks(result) and len(marks) == 18
    assert "loop-cycle" in ids
    text = svg_text(data)
    assert "time (s)" in text and "synthetic walk" in text
    if kind == "gait":
        assert "axes-gait" in ids and "left foot" in text and "push off (HO to ES)" in text
    else:
        assert {"axes-heights", "axes-speeds"} <= ids
        assert "height above ground (leg lengths)" in text and "speed (leg lengths / s)" in text


@pytest.mark.parametrize("kind", CLIP_KINDS)
def test_clip_png_is_a_non_blank_image_of_the_requested_size(walk, kind):
    synth, result = walk
    assert_png(render_clip_plot(synth.motion, result, kind, "png", "walk", size=(640, 400)), (640, 400))


def test_clip_path_has_a_footprint_per_stance(walk):
    synth, result = walk
    data = render_clip_plot(synth.motion, None, "path", "svg", "walk")   # analysis computed when not given
    footprints = [i for i in svg_ids(data) if i.startswith("footprint-")]
    assert len(footprints) == len(result.keytimes.stances)
    assert "(leg lengths)" in svg_text(data)


def test_bad_requests_are_plot_errors(walk):
    synth, result = walk
    with pytest.raises(PlotError, match="unknown clip plot 'phases'"):
        render_clip_plot(synth.motion, result, "phases", "png")
    with pytest.raises(PlotError, match="unknown plot format 'jpg'"):
        render_clip_plot(synth.motion, result, "gait", "jpg")
    with pytest.raises(PlotError, match="outside"):
        render_clip_plot(synth.motion, result, "gait", "png", size=(10, 10))
    with pytest.raises(PlotError, match="unknown report plot"):
        render_report_plot({}, {}, "nope", "svg")


@pytest.fixture(scope="module")
def transfer(shared_data):
    clips = {"input": read_bvh(shared_data / "bandai" / "walk_normal_001.bvh"),
             "source0": read_bvh(shared_data / "bandai" / "walk_old_001.bvh")}
    output, report = pipeline.run_transfer(clips["input"], [(clips["source0"], 1.0)])
    clips["output"] = output
    return json.loads(json.dumps(report)), clips   # as stored: plain JSON


@pytest.mark.realdata
def test_transfer_report_draws_every_kind_as_png(transfer):
    report, clips = transfer
    assert report_kinds(report) == ("gait", "curves", "phases", "upper-body", "warp", "path", "quality")
    for kind in report_kinds(report):
        assert_png(render_report_plot(report, clips, kind, "png", size=(800, 500)), (800, 500))


@pytest.mark.realdata
def test_warp_svg_has_a_knot_per_key_time(transfer):
    report, clips = transfer
    data = render_report_plot(report, clips, "warp", "svg")
    ids = svg_ids(data)
    assert {f"knot-{label}" for label in report["labels"]} <= ids and "warp-curve" in ids
    assert len([i for i in ids if i.startswith("knot-")]) == len(report["labels"])
    text = svg_text(data)
    assert "output time (s)" in text and "input time in the loop cycle (s)" in text
    assert "walk_normal_001" in text and "walk_old_001" in text


@pytest.mark.realdata
def test_phases_svg_has_every_phase_of_input_source_and_output(transfer):
    report, clips = transfer
    ids = svg_ids(render_report_plot(report, clips, "phases", "svg"))
    count = len(report["labels"])
    for role in ("input", "source", "output"):
        assert {f"phase-{role}-{k}" for k in range(count)} <= ids


@pytest.mark.realdata
def test_upper_body_svg_has_a_panel_and_phases_per_moving_joint(transfer):
    report, clips = transfer   # the natural step (the default): one row per joint
    data = render_report_plot(report, clips, "upper-body", "svg", size=(1400, 900))
    ids = svg_ids(data)
    moving = [row for row in report["upper_body"] if "phase_input" in row and row["limited_by"] != "still"]
    assert moving
    for row in moving[:12]:
        assert f"axes-joint-{row['joint']}" in ids and f"phase-input-{row['joint']}" in ids
        assert (f"phase-source-{row['joint']}" in ids) == (row["phase_source"] is not None)
    assert "shift" in svg_text(data) and "(degrees)" in svg_text(data)


@pytest.mark.realdata
def test_upper_body_svg_of_the_papers_step_has_a_panel_and_peaks_per_pair(shared_data):
    clips = {"input": read_bvh(shared_data / "bandai" / "walk_normal_001.bvh"),
             "source0": read_bvh(shared_data / "bandai" / "walk_old_001.bvh")}
    clips["output"], report = pipeline.run_transfer(clips["input"], [(clips["source0"], 1.0)], {"succession": "paper"})
    report = json.loads(json.dumps(report))
    data = render_report_plot(report, clips, "upper-body", "svg", size=(1400, 900))
    ids = svg_ids(data)
    for row in report["upper_body"]:
        assert f"axes-pair-{row['child']}" in ids
        assert {f"peak-{role}-{row['child']}" for role in ("input", "source0", "output")} <= ids
    assert "shift" in svg_text(data) and "(degrees)" in svg_text(data)


@pytest.mark.realdata
def test_report_gait_loops_the_one_cycle_output_so_its_stances_are_found(transfer):
    report, clips = transfer
    marks = keytime_marks(svg_ids(render_report_plot(report, clips, "gait", "svg")))
    # Three copies of the cycle: both feet land at least twice.
    assert {foot for foot, kind, _ in marks if kind == "MS"} == {"left", "right"}
    assert len([m for m in marks if m[1] == "MS"]) >= 4


QUALITY_M = {"name": "x", "max_frame_change_ratio": 1.8, "arm_leg_correlation": {"left": 0.9, "right": 0.4},
             "head_orientation_range_deg": 12.0, "joint_range_violations": {"count": 2, "worst_deg": 7.5},
             "hinge_violations": {"count": 0, "worst_deg": 0.0}}


@pytest.mark.realdata
def test_quality_draws_the_quality_block_or_says_it_is_missing(transfer):
    report, clips = transfer
    real = svg_ids(render_report_plot(report, clips, "quality", "svg"))  # the block the transfer measured
    assert {f"measure-max_frame_change_ratio-{k}" for k in range(2 + len(report["quality"]["sources"]))} <= real
    without = {key: value for key, value in report.items() if key != "quality"}
    with pytest.raises(PlotError, match="no quality block"):
        render_report_plot(without, clips, "quality", "svg")
    block = {"input": dict(QUALITY_M, name="walk_normal_001"), "sources": [dict(QUALITY_M, name="walk_old_001")],
             "output": dict(QUALITY_M, name="out", max_frame_change_ratio=3.1),
             "phase_factors": {"SS_L": 0.7, "MS_L": 1.2}, "most_compressed": {"phase": "SS_L", "factor": 0.7},
             "most_stretched": {"phase": "MS_L", "factor": 1.2}, "warnings": ["pop: out's largest frame change"]}
    with_quality = dict(report, quality=block)
    assert "quality" in report_kinds(with_quality)
    data = render_report_plot(with_quality, clips, "quality", "svg")
    ids = svg_ids(data)
    assert {f"measure-max_frame_change_ratio-{k}" for k in range(3)} <= ids
    assert {"phase-factor-0", "phase-factor-1", "axes-warnings"} <= ids
    assert "pop: out" in svg_text(data)


@pytest.fixture(scope="module")
def synthesized(shared_data):
    bandai = shared_data / "bandai"
    clips = {"old": read_bvh(bandai / "walk_old_001.bvh")}
    motion = read_bvh(bandai / "walk_normal_001.bvh")
    path = {"points": [[0, 0], [0, 6], [4, 10]], "units": "leg", "smooth": True}
    output, report = pipeline.run_synthesize(motion, path, [{"timing": "old", "until": 0.5}, {"timing": "old"}],
                                             clips)
    return json.loads(json.dumps(report)), {"input": motion, "output": output}


@pytest.mark.realdata
def test_synthesize_report_path_has_the_wanted_path_footprints_and_segments(synthesized):
    report, clips = synthesized
    assert report_kinds(report) == ("gait", "curves", "path", "quality")
    data = render_report_plot(report, clips, "path", "svg")
    ids = svg_ids(data)
    stances = analyse(clips["output"]).keytimes.stances
    assert len([i for i in ids if i.startswith("footprint-output-")]) == len(stances) > 4
    assert "wanted-path" in ids
    assert {f"segment-{k}" for k, s in enumerate(report["segments"]) if s["used"]} <= ids
    with pytest.raises(PlotError, match="not a transfer report"):
        render_report_plot(report, clips, "warp", "svg")


def test_cli_kinds_are_the_library_kinds():
    parser = build_parser()
    plot = parser._subparsers._group_actions[0].choices["plot"]
    kind = next(a for a in plot._actions if a.dest == "kind")
    assert tuple(kind.choices) == REPORT_KINDS and set(CLIP_KINDS) <= set(REPORT_KINDS)


def test_cli_plots_a_clip(tmp_path, capsys):
    clip = tmp_path / "walk.bvh"
    assert main(["synth", "--cycles", "3", "--fps", "60", "-o", str(clip)]) == 0
    target = tmp_path / "gait.png"
    assert main(["plot", str(clip), "--kind", "gait", "--size", "700x420", "-o", str(target)]) == 0
    assert_png(target.read_bytes(), (700, 420))
    assert main(["plot", str(clip), "--kind", "warp", "-o", str(tmp_path / "w.png")]) == 1
    assert "unknown clip plot 'warp'" in capsys.readouterr().err
    assert main(["plot", str(clip), "--kind", "gait", "-o", str(tmp_path / "g.jpg")]) == 2  # usage errors exit 2
    assert main(["plot", "--kind", "gait", "-o", str(tmp_path / "g.png")]) == 2


@pytest.mark.realdata
def test_cli_plots_a_transfer_report_from_the_paths_it_names(shared_data, tmp_path, capsys):
    bandai = shared_data / "bandai"
    report = tmp_path / "r.json"
    out = tmp_path / "out.bvh"
    assert main(["transfer", "--input", str(bandai / "walk_normal_001.bvh"), "--timing",
                 str(bandai / "walk_old_001.bvh"), "-o", str(out), "--report", str(report)]) == 0
    named = json.loads(report.read_text())["clips"]
    assert named["output"] == str(out.resolve()) and len(named["timing"]) == 1
    target = tmp_path / "warp.svg"
    assert main(["plot", "--report", str(report), "--kind", "upper-body", "-o", str(target)]) == 0
    assert "axes-joint-Spine" in svg_ids(target.read_bytes())
    # --input overrides the path the report names: a clip without the cycle's frames is refused clearly.
    short = tmp_path / "short.bvh"
    assert main(["synth", "--cycles", "1", "--fps", "30", "-o", str(short)]) == 0
    capsys.readouterr()
    assert main(["plot", "--report", str(report), "--kind", "upper-body", "--input", str(short),
                 "--force", "-o", str(target)]) == 1
    assert "is it the clip the report was made from?" in capsys.readouterr().err
