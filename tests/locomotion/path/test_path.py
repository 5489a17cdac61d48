"""Path synthesis: path geometry, schedule validation, and walking real clips along an S-curve."""
from __future__ import annotations

from dataclasses import fields

import numpy as np
import pytest

from locomotion.io.bvh import read_bvh
from locomotion.core.kinematics import global_pose
from locomotion.errors import PathError, ScheduleError
from locomotion.path.geometry import make_path
from locomotion.path.options import SynthesisOptions
from locomotion.path.schedule import parse_schedule
from locomotion.path.sources import plain_cycles, retimed_cycles
from locomotion.path.synthesize import synthesize
from locomotion.gait.rig import BodyMeasures, find_rig, measure_body

SOURCES = ("walk_normal_001", "walk_happy_001", "walk_tired_001")


def _body(leg: float = 1.0) -> BodyMeasures:
    return BodyMeasures(1, 1.0, 0.0, leg, np.array([0.0, 0.0, 1.0]), "m", 1.0)


def _curvature(path) -> np.ndarray:
    xy = path.samples[:, [0, 2]]
    d1 = np.gradient(xy, path.arc, axis=0)
    d2 = np.gradient(d1, path.arc, axis=0)
    return np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0])


def s_curve(length_legs: float = 24.0, amplitude: float = 3.0, wavelength: float = 20.0) -> dict:
    """One sine period x = A sin(2 pi z / W), ground (x, z), in leg lengths, scaled to `length_legs`."""
    z = np.linspace(0.0, wavelength, 2001)
    x = amplitude * np.sin(2 * np.pi * z / wavelength)
    arc = np.sum(np.hypot(np.diff(x), np.diff(z)))
    scale = length_legs / arc
    keep = np.linspace(0, 2000, 41).astype(int)
    return {"points": [[float(a), float(b)] for a, b in zip(x[keep] * scale, z[keep] * scale)],
            "units": "leg", "smooth": True}


# ------------------------------------------------------------------------------------------ geometry

def test_straight_polyline_has_exact_arc_length_and_tangent():
    path = make_path({"points": [[0, 0], [0, 3], [0, 7]], "units": "clip"}, _body())
    assert path.length == pytest.approx(7.0)
    np.testing.assert_allclose(path.position(np.array([2.5])), [[0, 0, 2.5]], atol=1e-9)
    np.testing.assert_allclose(path.tangent(np.array([1.0, 6.0])), [[0, 0, 1], [0, 0, 1]], atol=1e-9)
    # Past the end the walk goes on straight.
    np.testing.assert_allclose(path.position(np.array([8.0])), [[0, 0, 8.0]], atol=1e-9)


def test_polyline_corner_is_rounded_at_a_followable_radius():
    leg = 0.9
    path = make_path({"points": [[0, 0], [0, 10], [10, 10]], "units": "leg"}, _body(leg))
    curvature = _curvature(path)
    # A 2 L radius quarter circle: curvature 1 / (2 L) on the arc, never tighter.
    assert curvature.max() <= 1.05 / (2.0 * leg)
    assert curvature.max() >= 0.9 / (2.0 * leg)
    expected = (20 - 2 * 2.0 + np.pi / 2 * 2.0) * leg
    assert path.length == pytest.approx(expected, rel=1e-3)
    # Short segments shrink the arc so that it fits.
    short = make_path({"points": [[0, 0], [0, 1], [1, 1]], "units": "leg"}, _body(leg))
    np.testing.assert_allclose(short.position(np.array([short.length]))[0, [0, 2]], [leg, leg], atol=1e-9)


def test_smooth_path_passes_through_its_points():
    points = [[0, 0], [2, 3], [0, 6], [3, 9]]
    path = make_path({"points": points, "smooth": True}, _body())
    for p in points:
        assert np.min(np.hypot(path.samples[:, 0] - p[0], path.samples[:, 2] - p[1])) < 1e-9


def test_s_curve_fixture_meets_the_brief():
    path = make_path(s_curve(), _body())
    assert path.length == pytest.approx(24.0, rel=0.01)
    assert 1.0 / _curvature(path)[5:-5].max() >= 3.0


@pytest.mark.parametrize("spec, words", [
    ({"points": [[0, 0]]}, "at least two"),
    ({"points": [[0, 0], [1, "a"]]}, "path point 1"),
    ({"points": [[0, 0], [0, 0]]}, "zero length"),
    ({"points": [[0, 0], [1, 1]], "units": "km"}, "'units'"),
    ({"points": [[0, 0], [1, 1]], "smooth": "yes"}, "'smooth'"),
])
def test_bad_paths_are_named(spec, words):
    with pytest.raises(PathError, match=words):
        make_path(spec, _body())


@pytest.mark.parametrize("spec, words", [
    ([], "non-empty"),
    ([{"cycles": 2}], "segment 0: missing 'timing'"),
    ([{"timing": "a", "cycles": 2}, {"timing": "b", "cycles": -1}], "segment 1: 'cycles'"),
    ([{"timing": "a", "until": 0.6}, {"timing": "b", "until": 0.4}], "segment 1: 'until'"),
    ([{"timing": "a", "until": 1.5}], "segment 0: 'until'"),
    ([{"timing": "a"}, {"timing": "b", "cycles": 1}], "segment 0: needs 'cycles' or 'until'"),
    ([{"timing": [{"clip": "a", "weight": -1}], "cycles": 1}], "segment 0: 'timing' blend entry 0"),
    ([{"timing": "zzz", "cycles": 1}], "segment 0: 'timing' clip 'zzz' is not loaded"),
    ([{"timing": "a", "cycles": 1, "until": 0.5}], "not both"),
    ([{"timing": "a", "cycles": 1, "speed": 2}], "unknown field"),
])
def test_bad_schedules_name_segment_and_field(spec, words):
    with pytest.raises(ScheduleError, match=words):
        parse_schedule(spec, ["a", "b"])


def test_schedule_blend_weights_are_normalised():
    (segment,) = parse_schedule([{"timing": [{"clip": "a", "weight": 3}, {"clip": "b", "weight": 1}],
                                  "until": 1.0}], ["a", "b"])
    assert segment.timing == (("a", 0.75), ("b", 0.25))
    assert segment.until == 1.0


@pytest.mark.parametrize("values, words", [
    ({"end": "stop"}, "end must be 'finish' or 'trim', got 'stop'"),
    ({"handover": -1}, "handover must be a non-negative number of seconds"),
    ({"handover": float("inf")}, "handover must be a non-negative number of seconds"),
    ({"foot_lock": "yes"}, "foot_lock must be true or false"),
    ({"speed": 2}, r"unknown synthesis parameter\(s\) \['speed'\]; known: \['end', 'foot_lock', 'handover', "
                   r"'mirror_half'\]"),
])
def test_synthesis_options_are_checked_once(values, words):
    with pytest.raises(PathError, match=words):
        SynthesisOptions.from_mapping(values)


def test_synthesis_options_defaults_and_changes():
    options = SynthesisOptions.from_mapping({"handover": 1, "end": None})
    assert options.to_dict() == {"foot_lock": True, "end": "finish", "handover": 1.0, "mirror_half": False}
    assert isinstance(options.handover, float)
    assert options.with_(end="trim").end == "trim"
    with pytest.raises(PathError, match="end must be"):
        options.with_(end="never")
    assert all(f.metadata["help"] for f in fields(SynthesisOptions))


# --------------------------------------------------------------------------------------- real clips

@pytest.fixture(scope="module")
def clips(shared_data):
    return {name: read_bvh(shared_data / "bandai" / f"{name}.bvh") for name in SOURCES}


SCHEDULE = [{"timing": SOURCES[0], "until": 0.33}, {"timing": SOURCES[1], "until": 0.66}, {"timing": SOURCES[2]}]


SOURCE_KINDS = ["plain", "retimed"]


@pytest.fixture(scope="module", params=SOURCE_KINDS)
def walked(request, clips):
    kind = request.param
    input_motion = clips[SOURCES[0]]
    source = plain_cycles(clips) if kind == "plain" else retimed_cycles(input_motion, clips)
    motion, report = synthesize(input_motion, s_curve(), SCHEDULE, clips, cycle_source=source)
    return kind, input_motion, motion, report


def test_s_curve_root_track_follows_the_path(walked):
    _, _, _, report = walked
    assert report["path_error"]["mean_legs"] <= 0.15
    assert report["path_error"]["max_legs"] <= 0.4
    assert report["end_distance_strides"] <= 1.0
    assert [row["used"] for row in report["segments"]] == [True, True, True]


def test_s_curve_has_no_pose_pops(walked):
    _, _, _, report = walked
    assert report["seam_jumps"]["max_over_median"] <= 2.5


def test_foot_lock_keeps_skate_at_capture_level(walked):
    kind, _, _, report = walked
    skate = report["foot_skate"]
    capture = skate["input"] if kind == "retimed" else float(np.mean(list(skate["sources"].values())))
    assert skate["after_lock"] <= capture
    assert skate["after_lock"] < skate["before_lock"]


def test_walk_starts_at_the_first_point_facing_along_the_path(walked, clips):
    _, input_motion, motion, _ = walked
    rig = find_rig(motion.skeleton)
    body = measure_body(input_motion, rig)
    assert motion.skeleton.same_layout(input_motion.skeleton)
    pose = global_pose(motion.with_channels(motion.channels[:40]))
    start = body.horizontal(pose.positions[0, rig["pelvis"]])
    first = np.array(s_curve()["points"][0]) * body.leg_length
    assert np.hypot(start[0] - first[0], start[2] - first[1]) < 0.3 * body.leg_length
    travel = body.horizontal(pose.positions[-1, rig["pelvis"]] - pose.positions[0, rig["pelvis"]])
    path = make_path(s_curve(), body)
    tangent = path.tangent(np.array([0.0]))[0]
    assert travel @ tangent / np.linalg.norm(travel) > 0.9


def test_without_foot_lock_bends_add_skate_and_trim_ends_at_a_stance(clips):
    input_motion = clips[SOURCES[0]]
    source = plain_cycles(clips)
    free, report = synthesize(input_motion, s_curve(), SCHEDULE, clips, cycle_source=source, foot_lock=False)
    assert report["foot_skate"]["after_lock"] == report["foot_skate"]["before_lock"]
    assert report["foot_skate"]["before_lock"] > report["foot_skate"]["sources"][SOURCES[0]]
    trimmed, trim_report = synthesize(input_motion, s_curve(), SCHEDULE, clips, cycle_source=source, end="trim")
    assert trim_report["cycles"] * 2 == pytest.approx(round(trim_report["cycles"] * 2), abs=0.02)
    assert trim_report["end_distance_strides"] <= 1.0


def test_single_source_blend_and_cycles_schedule(clips):
    input_motion = clips[SOURCES[0]]
    blend = [{"timing": [{"clip": SOURCES[0], "weight": 0.7}, {"clip": SOURCES[2], "weight": 0.3}], "cycles": 3},
             {"timing": SOURCES[1], "cycles": 2}]
    path = {"points": [[0, 0], [0, 6], [4, 10]], "units": "leg", "smooth": False}
    motion, report = synthesize(input_motion, path, blend, clips, cycle_source=plain_cycles(clips))
    assert report["segments"][0]["sources"] == [{"clip": SOURCES[0], "weight": 0.7},
                                                {"clip": SOURCES[2], "weight": 0.3}]
    assert report["path_error"]["max_legs"] <= 0.4
    assert report["seam_jumps"]["max_over_median"] <= 2.5
    assert motion.frame_count == report["frames"]


def test_retimed_path_reports_the_quality_of_its_cycles(walked):
    kind, _, _, report = walked
    if kind != "retimed":
        assert "quality" not in report   # plain cycles are the clips' own: nothing re-timed to judge
        return
    quality = report["quality"]
    assert set(quality) == {"input", "sources", "output", "phase_factors", "most_compressed", "most_stretched",
                            "warnings"}
    assert quality["output"]["hinge_violations"]["count"] == 0
    assert quality["most_compressed"]["factor"] <= quality["most_stretched"]["factor"]


def test_path_cycles_carry_the_upper_body_succession_and_leave_the_legs(clips):
    from locomotion.timing.retime import retime
    from locomotion.gait.analysis import analyse

    input_motion = clips[SOURCES[0]]
    segment = parse_schedule([{"timing": SOURCES[2], "cycles": 1}], list(clips))[0]
    (cycle, weight), = retimed_cycles(input_motion, clips)(segment).cycles
    target = analyse(input_motion)
    source = analyse(clips[SOURCES[2]], foot=target.cycle.foot)
    plain = retime(target.cycle, target.rig, target.body, [(source.cycle, source.rig, source.body, 1.0)],
                          fps=input_motion.fps, method="ratio")   # path synthesis keeps Eq. (1): see retimed_cycles
    rig = target.rig
    legs = [rig[f"{s}_{r}"] for s in ("left", "right") for r in ("hip", "knee", "ankle")]
    arms = [rig[f"{s}_{r}"] for s in ("left", "right") for r in ("upper_arm", "forearm", "hand")]
    np.testing.assert_array_equal(cycle.motion.rotations[:, legs], plain.motion.rotations[:, legs])
    assert not np.allclose(cycle.motion.rotations[:, arms], plain.motion.rotations[:, arms], atol=1e-6)


def test_timing_sources_may_have_another_skeleton(clips):
    # Only timing crosses over: a CMU-named, metre, Z-up synthetic walk can drive a Bandai clip along a path.
    from locomotion.samples.synth import synth_walk

    other = synth_walk("tired", cycles=4, fps=60, units="m", naming="cmu", up="z").motion
    path = {"points": [[0, 0], [0, 8]], "units": "leg", "smooth": False}
    motion, report = synthesize(clips[SOURCES[0]], path, [{"timing": "tired"}], {"tired": other})
    assert motion.skeleton.same_layout(clips[SOURCES[0]].skeleton)
    assert report["path_error"]["mean_legs"] <= 0.15
