"""Natural output (issue 9): the smooth bounded warp, the natural upper-body step, the quality block, toe-off.

Synthetic walks carry known arm lags; real pairs are judged with the quality measures of the report.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from locomotion.io.bvh import read_bvh
from locomotion.timing.upper_body import cyclic_shift, dominant_order, harmonic, peak_phase
from locomotion.gait.contact import KeyTimeParams
from locomotion.gait.keytimes import toe_tip
from locomotion.quality.report import ARM_LIMIT, HEAD_WARN_SLACK_DEG, POP_LIMIT, quality_warnings
from locomotion.samples.synth import synth_walk
from locomotion.errors import TransferError
from locomotion.gait.analysis import analyse
from locomotion.timing.transfer import transfer
from locomotion.timing.warp import PACE_RAMP, PACE_SHARE, PHASE_BOUND, bound_phases, check_phases, paced_warp, smooth_warp, speed_range

MEASURE_KEYS = {"name", "max_frame_change_ratio", "arm_leg_correlation", "arm_swing", "head_orientation_range_deg",
                "joint_range_violations", "hinge_violations", "pelvis_speed", "largest_angular_acceleration",
                "straightest_knee_deg", "stance_share", "limp"}
GAIT_WARNINGS = ("pelvis surge:", "snap:", "knees:", "limp:", "arms:")
QUALITY_KEYS = {"input", "sources", "output", "phase_factors", "most_compressed", "most_stretched", "warnings"}


# ------------------------------------------------------------------ time warp

def test_bounded_phases_keep_total_and_every_share_within_the_bound():
    input_phases = np.array([10.0, 12.0, 11.0, 10.0, 12.0, 11.0])
    target = np.array([9.0, 0.0, 14.0, 8.0, 20.0, 1.0])     # one phase of zero length, one very long
    bounded = bound_phases(target, input_phases)
    assert bounded.sum() == pytest.approx(target.sum())
    ratio = (bounded / bounded.sum()) / (input_phases / input_phases.sum())
    assert np.all(ratio >= 1 / PHASE_BOUND - 1e-9) and np.all(ratio <= PHASE_BOUND + 1e-9)
    # Phases inside the bound keep their proportions to each other.
    inside = np.flatnonzero((ratio > 1 / PHASE_BOUND + 1e-6) & (ratio < PHASE_BOUND - 1e-6))
    assert inside.size >= 2
    np.testing.assert_allclose(bounded[inside] / bounded[inside[0]], target[inside] / target[inside[0]], rtol=1e-9)


def test_near_zero_source_phase_is_spread_and_reported():
    labels = ["SS_L", "MS_L", "ES_L", "SS_R", "MS_R", "ES_R"]
    input_phases = np.array([5.0, 11.0, 6.0, 5.0, 11.0, 6.0])
    source = np.array([6.0, 0.0, 10.0, 6.0, 12.0, 10.0])    # MS_L and ES_L on one frame (a bouncy walk)
    checked = check_phases(labels, source.copy(), input_phases, [source])
    assert checked.phases[1] >= input_phases[1] / input_phases.sum() * source.sum() / PHASE_BOUND - 1e-9
    assert any("MS_L->ES_L" in w and "about zero" in w for w in checked.warnings), checked.warnings


def test_smooth_warp_is_monotone_c1_and_hits_every_knot():
    target_knots = np.array([0.0, 3.0, 4.5, 12.0, 15.0, 16.0, 24.0, 30.0])
    input_knots = np.array([0.0, 5.0, 11.0, 16.0, 20.0, 26.0, 31.0, 40.0])
    times = np.linspace(0, 30, 3001)
    warp = smooth_warp(target_knots, input_knots, times)
    assert np.all(np.diff(warp) > 0)
    np.testing.assert_allclose(np.interp(target_knots, times, warp), input_knots, atol=1e-9)
    # C1: the slope just before and just after every knot agrees (also across the loop seam).
    eps = 1e-6
    for knot in target_knots[1:-1]:
        left = smooth_warp(target_knots, input_knots, np.array([knot - eps, knot]))
        right = smooth_warp(target_knots, input_knots, np.array([knot, knot + eps]))
        assert np.diff(left)[0] / eps == pytest.approx(np.diff(right)[0] / eps, rel=1e-3)
    seam = smooth_warp(target_knots, input_knots, np.array([30.0 - eps, 30.0, 30.0 + eps]))
    start = smooth_warp(target_knots, input_knots, np.array([0.0, eps]))
    assert np.diff(seam)[0] == pytest.approx(np.diff(start)[0], rel=1e-3)
    assert np.diff(seam)[1] == pytest.approx(np.diff(start)[0], rel=1e-3)
    slow, fast = speed_range(warp)
    assert 0 < slow <= 1 <= fast


def _arc(speeds: np.ndarray) -> np.ndarray:
    return np.concatenate([[0.0], np.cumsum(speeds)])


def test_paced_warp_follows_the_sources_pelvis_inside_a_phase_and_stays_c1_at_the_knots():
    target_knots = np.array([0.0, 10.0, 20.0])
    input_knots = np.array([0.0, 10.0, 20.0])
    input_arc = _arc(np.ones(20))                              # the input's pelvis moves evenly
    source_arc = _arc(np.r_[np.full(5, 3.0), np.ones(5), np.full(5, 3.0), np.ones(5)])   # fast, then slow
    times = np.linspace(0.0, 20.0, 2001)
    warp = paced_warp(target_knots, input_knots, input_arc, [(input_knots, source_arc, 1.0)], times)
    assert np.all(np.diff(warp) >= 0)
    np.testing.assert_allclose(np.interp(target_knots, times, warp), input_knots, atol=1e-9)
    # Mid-phase (outside the eased ends) the source has covered 3/4 of the phase's arc at half its time.
    middle = np.interp([5.0, 15.0], times, warp)
    np.testing.assert_allclose(middle, np.array([0.0, 10.0]) + 10 * (PACE_SHARE * 0.75 + (1 - PACE_SHARE) * 0.5),
                               atol=1e-6)
    # Near each knot it eases into the PCHIP warp with the same slope on both sides.
    smooth = smooth_warp(target_knots, input_knots, times)
    near = np.abs(times - 10.0) < 1e-9
    assert warp[near] == pytest.approx(smooth[near])
    slope = np.gradient(warp, times)
    knot = int(np.flatnonzero(near)[0])
    assert slope[knot - 1] == pytest.approx(slope[knot + 1], rel=0.02)
    assert PACE_RAMP < 0.5


def test_paced_warp_keeps_a_finite_speed_where_a_pelvis_stands_still():
    input_knots = np.array([0.0, 10.0, 20.0])
    input_arc = _arc(np.r_[np.zeros(10), np.ones(10)])       # standing through the first phase
    source_arc = _arc(np.r_[np.ones(5), np.zeros(15)])
    times = np.linspace(0.0, 20.0, 401)
    warp = paced_warp(input_knots, input_knots, input_arc, [(input_knots, source_arc, 1.0)], times)
    steps = np.diff(warp) / np.diff(times)
    # The source covers its first phase's arc at twice the phase's mean rate; the input's share of uniform
    # time bounds how fast its standing phase may be crossed.
    assert np.all(steps >= 0) and steps.max() <= (2 * PACE_SHARE + 1 - PACE_SHARE) / (1 - PACE_SHARE) + 1e-3


def test_retime_smooth_warp_on_a_synthetic_pair_is_monotone_and_keeps_key_times():
    target = analyse(synth_walk("basic", cycles=3, fps=60).motion)
    source = analyse(synth_walk("bouncy", cycles=3, fps=60).motion, foot=target.cycle.foot)
    output, report = transfer(target.motion, [(source.motion, 1.0)], measure=True, warp="smooth")
    assert report["warp"]["kind"] == "smooth"
    errors = [abs(e) for e in report["global_keytime_errors"] if e is not None]
    assert errors and max(errors) <= 1.5
    factors = report["quality"]["phase_factors"]
    cycle_factor = report["output_frames"] / 60.0 / (target.cycle.frames / 60.0)
    for value in factors.values():
        assert 1 / PHASE_BOUND - 0.02 <= value / cycle_factor <= PHASE_BOUND + 0.02


# ------------------------------------------------------------------ upper body, synthetic ground truth

def test_harmonic_phase_of_a_known_curve():
    frames = np.arange(48)
    curve = np.cos(2 * np.pi * (frames - 10) / 48) + 0.2 * np.cos(4 * np.pi * frames / 48)
    assert dominant_order(curve) == 1
    assert peak_phase(curve, 1) == pytest.approx(10 / 48, abs=1e-6)
    assert peak_phase(curve, 1, origin=4) == pytest.approx(6 / 48, abs=1e-6)
    assert abs(harmonic(curve, 2)) == pytest.approx(0.1, abs=1e-6)


def test_cyclic_shift_delays_a_track_by_fractional_frames():
    from scipy.spatial.transform import Rotation
    n = 40
    angles = 0.4 * np.sin(2 * np.pi * np.arange(n) / n)
    track = Rotation.from_rotvec(angles[:, None] * np.array([1.0, 0.0, 0.0])).as_quat()
    shifted = cyclic_shift(track, 2.5)
    got = Rotation.from_quat(shifted).as_rotvec()[:, 0]
    expected = 0.4 * np.sin(2 * np.pi * (np.arange(n) - 2.5) / n)
    np.testing.assert_allclose(got, expected, atol=2e-3)


@pytest.fixture(scope="module")
def synthetic_lag():
    """An input with little arm lag re-timed by a source with a large one (known ground truth)."""
    target = synth_walk("basic", cycles=3, fps=60, arm_lag=0.03, arm_swing=22)
    source = synth_walk("female", cycles=3, fps=60, arm_lag=0.24, arm_swing=22)
    output, report = transfer(target.motion, [(source.motion, 1.0)])
    return analyse(target.motion), analyse(source.motion), output, report


def test_natural_step_gives_the_hand_the_sources_lag_behind_the_upper_arm(synthetic_lag):
    target, source, output, report = synthetic_lag
    rows = {r["joint"]: r for r in report["upper_body"] if "joint" in r and "order" in r}
    names = output.skeleton.names

    def lag(analysis_rotations, frames):
        from locomotion.core.quat import continuous
        from locomotion.gait.curves import joint_curve
        rot = continuous(analysis_rotations, axis=0)
        upper, hand = names.index("UpperArm_L"), names.index("Hand_L")
        a = peak_phase(joint_curve(rot[:, upper]).curve, 1)
        b = peak_phase(joint_curve(rot[:, hand]).curve, 1)
        return ((b - a + 0.5) % 1.0 - 0.5)

    wanted = lag(np.array(source.cycle.motion.rotations), source.cycle.frames)
    before = lag(np.array(target.cycle.motion.rotations), target.cycle.frames)
    got = lag(np.array(output.rotations), output.frame_count)
    assert abs(wanted - before) > 0.1, "the two walks must differ in arm lag for this test to mean anything"
    assert abs(((got - wanted + 0.5) % 1.0) - 0.5) <= 0.03, (before, wanted, got)
    assert rows["Hand_L"]["phase_source"] is not None


def test_natural_step_keeps_arms_opposed_to_legs_on_synthetic_walks(synthetic_lag):
    _, _, _, report = synthetic_lag
    quality = report["quality"]
    for side in ("left", "right"):
        given = min(quality["input"]["arm_leg_correlation"][side], quality["sources"][0]["arm_leg_correlation"][side])
        assert given >= 0.85
        assert quality["output"]["arm_leg_correlation"][side] >= given - 0.03
    assert quality["output"]["hinge_violations"]["count"] == 0


# ------------------------------------------------------------------ quality block and real pairs

def _check_schema(quality):
    assert set(quality) == QUALITY_KEYS
    for measures in [quality["input"], quality["output"], *quality["sources"]]:
        assert set(measures) == MEASURE_KEYS
        assert set(measures["arm_leg_correlation"]) == {"left", "right"}
        assert set(measures["joint_range_violations"]) == {"count", "worst_deg"}
        assert set(measures["hinge_violations"]) == {"count", "worst_deg"}
    assert set(quality["most_compressed"]) == {"phase", "factor"} == set(quality["most_stretched"])
    assert quality["most_compressed"]["factor"] == min(quality["phase_factors"].values())
    assert isinstance(quality["warnings"], list)


REAL_PAIRS = [("walk_normal_001", "walk_tired_001"), ("walk_happy_001", "walk_sad_001"),
              ("walk_proud_001", "walk_old_001"), ("walk_sad_001", "walk_normal_001")]


@pytest.fixture(scope="module")
def real_reports(shared_data):
    clips = {}
    out = {}
    for a, b in REAL_PAIRS:
        for name in (a, b):
            clips.setdefault(name, read_bvh(shared_data / "bandai" / f"{name}.bvh"))
        out[a, b] = {s: transfer(clips[a], [(clips[b], 1.0)], cycles=2, succession=s, warp=w)[1]
                     for s, w in (("natural", "paced"), ("paper", "linear"))}
    return out


def test_real_pairs_stay_natural(real_reports):
    for (a, b), reports in real_reports.items():
        quality = reports["natural"]["quality"]
        _check_schema(quality)
        inp, src, out = quality["input"], quality["sources"][0], quality["output"]
        where = f"{a} <- {b}"
        assert out["max_frame_change_ratio"] <= POP_LIMIT * max(inp["max_frame_change_ratio"],
                                                                src["max_frame_change_ratio"]), where
        for side in ("left", "right"):
            if inp["arm_leg_correlation"][side] >= ARM_LIMIT and src["arm_leg_correlation"][side] >= ARM_LIMIT:
                assert out["arm_leg_correlation"][side] >= ARM_LIMIT, (where, side, out["arm_leg_correlation"])
        assert out["head_orientation_range_deg"] <= max(inp["head_orientation_range_deg"],
                                                        src["head_orientation_range_deg"]) + HEAD_WARN_SLACK_DEG, where
        assert out["hinge_violations"]["count"] == 0, where
        assert out["joint_range_violations"]["count"] == 0, where
        # Of issue 9's checks only timing notes may remain: near-zero source phases (spread, not snapped) and legs
        # that could not take the whole of the source's contact share. Issue 20's gait checks are judged in
        # tests/locomotion/quality and by bench/bench_naturalness.py.
        assert all(w.startswith(("timing source phase", "legs:") + GAIT_WARNINGS) for w in quality["warnings"]), \
            (where, quality["warnings"])


def test_the_papers_literal_method_stays_reachable_and_its_faults_are_reported(real_reports):
    paper = real_reports["walk_happy_001", "walk_sad_001"]["paper"]
    assert paper["succession"] == "paper" and paper["warp"]["kind"] == "linear"
    quality = paper["quality"]
    _check_schema(quality)
    # Measured: the literal method bends the elbows backwards and lets the head nod on this pair.
    assert quality["output"]["hinge_violations"]["count"] > 0
    assert any(w.startswith("hinges:") for w in quality["warnings"])
    assert quality["warnings"] == quality_warnings(quality["input"], quality["sources"], quality["output"])


def test_near_zero_real_source_phase_is_reported_not_snapped(real_reports):
    report = real_reports["walk_sad_001", "walk_normal_001"]["natural"]
    spread = [w for w in report["timing_warnings"] if "about zero" in w]
    assert spread, report["timing_warnings"]
    assert all(w in report["quality"]["warnings"] for w in spread)
    quality = report["quality"]
    assert quality["most_compressed"]["factor"] > 0.2


def test_quality_is_measured_with_the_output_key_times_only():
    walk = synth_walk("basic", cycles=3, fps=30).motion
    tired = synth_walk("tired", cycles=3, fps=30).motion
    assert transfer(walk, [(tired, 1.0)], measure=False)[1]["quality"] is None
    _check_schema(transfer(walk, [(tired, 1.0)])[1]["quality"])


def test_unknown_succession_is_a_clear_error():
    walk = synth_walk("basic", cycles=3, fps=30).motion
    with pytest.raises(TransferError, match="unknown succession 'literal'"):
        transfer(walk, [(walk, 1.0)], succession="literal")


# ------------------------------------------------------------------ toe-off on ball-of-foot toes

def test_toe_off_waits_for_the_toe_tip_on_ball_of_foot_skeletons(shared_data):
    """Bandai toes are the ball of the foot (End Site at offset 0): ES is where the estimated toe tip
    leaves the ground, at or after the frame where the ball joint starts to rise."""
    motion = read_bvh(shared_data / "bandai" / "walk_normal_001.bvh")
    analysis = analyse(motion)
    params = KeyTimeParams()
    body, rig, pose = analysis.body, analysis.rig, analysis.pose
    checked = 0
    for side in ("left", "right"):
        tip = toe_tip(motion, pose, rig, side)
        assert tip is not None
        ball = body.height(pose.positions[:, rig[f"{side}_toe"]]) / body.leg_length
        tip_height = body.height(tip) / body.leg_length
        for stance in analysis.keytimes.of_foot(side):
            level = ball[stance.ss:stance.es + 1].min()
            rising = stance.ho + int(np.argmax(ball[stance.ho:] - level > params.planted_height))
            assert stance.es >= rising - 1, (side, stance, rising)
            assert tip_height[stance.es] - tip_height[stance.ss:stance.es + 1].min() < params.planted_height
            checked += 1
    assert checked >= 8
    po = np.median([s.es - s.ho for s in analysis.keytimes.stances]) / motion.fps
    assert po >= 0.08, po   # push off lasts a real fraction of a second, not the one frame the ball joint gave


def test_modelled_toe_tips_are_left_alone():
    walk = synth_walk("basic", cycles=3, fps=60)
    analysis = analyse(walk.motion)
    assert all(toe_tip(walk.motion, analysis.pose, analysis.rig, side) is None for side in ("left", "right"))


def test_cli_transfer_takes_the_succession_by_name_and_reports_quality(shared_data, tmp_path, capsys):
    from locomotion.cli.main import main
    bandai = shared_data / "bandai"
    for succession in ("paper", "natural"):
        report_path = tmp_path / f"{succession}.json"
        assert main(["transfer", "--input", str(bandai / "walk_happy_001.bvh"), "--timing",
                     str(bandai / "walk_sad_001.bvh"), "--succession", succession, "--warp", "linear",
                     "--report", str(report_path), "-o", str(tmp_path / f"{succession}.bvh")]) == 0
        report = json.loads(report_path.read_text())
        assert report["succession"] == succession and report["warp"]["kind"] == "linear"
        _check_schema(report["quality"])
    capsys.readouterr()


def test_an_arm_that_barely_swings_in_the_source_swings_as_little_in_the_output():
    # The source's arms swing 2 degrees with a clear rhythm: the input's full swing at the source's timing would
    # swing out of step with the legs; it swings as little as the source's instead (HANGING).
    walk = synth_walk("basic", cycles=3, fps=30).motion
    still = synth_walk("basic", cycles=3, fps=30, arm_swing=2.0).motion
    _, report = transfer(walk, [(still, 1.0)])
    quality = report["quality"]
    rows = [r for r in report["upper_body"] if r.get("limited_by") == "source arm hangs"]
    assert {r["arm"] for r in rows} == {"left", "right"}, report["upper_body"]
    for side in ("left", "right"):
        given, source, output = (m["arm_swing"][side] for m in (quality["input"], quality["sources"][0],
                                                                   quality["output"]))
        # The arm's joints swing 0.15 of theirs; the trunk's own turn still carries the wrist a little.
        assert output <= 0.35 * given, (side, given, source, output)
    assert not any(w.startswith("arms:") for w in quality["warnings"]), quality["warnings"]
