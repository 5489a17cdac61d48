"""Legs on warps of their own (contact.py): each foot's contact at the source's share and place.

Synthetic walks have contact spans known by construction; the real pairs are judged with the contact
rule of issue 9 on the output, against the input's and the source's own loop cycles.
"""
from __future__ import annotations

import numpy as np
import pytest

from locomotion.io.bvh import read_bvh
from locomotion.timing.legs import LEG_BOUND, STRENGTHS, leg_warp
from locomotion.gait.contact import Span, contact_mask, held_flags, longest_run, span_mask
from locomotion.gait.cycle import cycle_spans, looped_at, looped_feet
from locomotion.gait.cycle import repeat
from locomotion.core.ik import pelvis_drop, solve_leg, toe_pivot
from locomotion.core.kinematics import global_pose
from locomotion.quality.skate import foot_skate
from locomotion.gait.joints import find_hinges, signed_bend
from locomotion.gait.rig import SIDES
from locomotion.samples.synth import synth_walk
from locomotion.gait.cycle import side_of
from locomotion.errors import CycleError
from locomotion.gait.analysis import analyse
from locomotion.timing.transfer import transfer
from locomotion.timing.warp import smooth_warp


def _shares(motion, analysis, copies: int = 3) -> dict[str, float]:
    """Each foot's contact share on the middle copy of a looped output, by the contact rule."""
    pose = global_pose(motion)
    n = motion.frame_count // copies
    out = {}
    for side in SIDES:
        from locomotion.gait.rig import foot_positions
        ankle, toe = foot_positions(motion, pose, analysis.rig, side)
        out[side] = float(contact_mask(ankle, toe, analysis.body, motion.fps)[n:2 * n].mean())
    return out


def _reach(motion, analysis) -> float:
    """The farthest an ankle gets from the pelvis on the ground plane, in leg lengths."""
    pose = global_pose(motion)
    pelvis = pose.positions[:, analysis.rig["pelvis"]]
    return max(float(np.linalg.norm(analysis.body.horizontal(pose.positions[:, analysis.rig[f"{side}_ankle"]] - pelvis),
                                    axis=1).max()) for side in SIDES) / analysis.body.leg_length


def _cycle_shares(analysis) -> dict[str, float]:
    spans = cycle_spans(analysis.cycle, analysis.rig, analysis.body)
    return {side: spans[side].length / analysis.cycle.frames for side in SIDES}


# ------------------------------------------------------------------ spans

def test_longest_run_of_a_cyclic_mask_wraps_the_seam():
    mask = np.zeros(20, dtype=bool)
    mask[[0, 1, 2, 17, 18, 19]] = True     # one run of 6 over the seam
    mask[8:11] = True                      # and a shorter one
    span = longest_run(mask)
    assert (span.start, span.length) == (17.0, 6.0)
    np.testing.assert_array_equal(span_mask(span, 20), mask & ~np.isin(np.arange(20), [8, 9, 10]))
    assert longest_run(np.zeros(5, dtype=bool)) is None and longest_run(np.ones(5, dtype=bool)) is None


@pytest.mark.parametrize("fps,units,up", [(30, "cm", "y"), (120, "m", "z"), (24, "inches", "y")])
def test_contact_spans_of_synthetic_walks_sit_inside_their_stances(fps, units, up):
    walk = synth_walk("sneaky", cycles=4, fps=fps, units=units, up=up, noise=0.0)
    analysis = analyse(walk.motion)
    spans = cycle_spans(analysis.cycle, analysis.rig, analysis.body)
    keys = {k.label: k.frame for k in analysis.cycle.keytimes}
    n = analysis.cycle.frames
    for side, foot in zip(SIDES, "LR"):
        span = spans[side]
        # The rule (CONTACT_SPEED) reads a foot down from about its strike until its toe, lifting slowly and
        # low, is clear: from within a tenth of a second before SS to a quarter second after ES, never less.
        start = ((span.start - keys[f"SS_{foot}"] + n / 2) % n - n / 2) / fps
        end = ((span.start + span.length - keys[f"ES_{foot}"] + n / 2) % n - n / 2) / fps
        assert -0.1 - 1 / fps <= start <= 1 / fps, (side, span, keys)
        assert -1 / fps <= end <= 0.25, (side, span, keys)
    # Thresholds are relative to leg length and fps: the shares do not depend on units or frame rate (this
    # profile's left contact reads 0.70 of the cycle at 30 fps in centimetres, its stance SS-ES 0.62).
    assert spans["left"].length / n == pytest.approx(0.70, abs=0.02)


def test_looped_positions_carry_the_ground_transform_across_cycles():
    analysis = analyse(synth_walk("basic", cycles=4, fps=30).motion)
    cycle = analysis.cycle
    ankle, _ = looped_feet(cycle, analysis.rig, "left", copies=3)
    n = cycle.frames
    track = ankle[:n]
    times = np.array([-n + 2.0, 3.5, n + 4.0, 2 * n + 0.25])
    got = looped_at(track, cycle, times)
    np.testing.assert_allclose(got[1], 0.5 * (track[3] + track[4]))
    np.testing.assert_allclose(got[2], ankle[n + 4])
    np.testing.assert_allclose(got[3], 0.75 * ankle[2 * n] + 0.25 * ankle[2 * n + 1])
    np.testing.assert_allclose(cycle.transform.apply(got[:1])[0], track[2], atol=1e-9)


# ------------------------------------------------------------------ the leg's warp

def _body_warp(n_out: int, n_in: int) -> np.ndarray:
    target = np.array([0.0, 6.0, 14.0, 21.0, n_out])
    given = np.array([0.0, 9.0, 17.0, 28.0, n_in])
    return smooth_warp(target, given, np.arange(n_out + 1, dtype=float))


def test_leg_warp_moves_the_input_span_onto_the_plan_monotone_and_periodic():
    body = _body_warp(30, 40)
    span = Span(3.0, 20.0)
    planned = Span(28.0, 15.0)            # across the seam, shorter
    warp, reached = leg_warp(body, 40.0, span, planned)
    assert np.all(np.diff(warp) > 0)
    assert warp[-1] - warp[0] == pytest.approx(40.0)
    assert (reached.start, reached.length) == pytest.approx((planned.start, planned.length))
    times = np.arange(31, dtype=float)
    # The input's span starts and ends where the plan says.
    unwrapped = np.concatenate([warp[:-1] - 40, warp, warp[1:] + 40])
    at = np.interp([span.start, span.start + span.length], unwrapped, np.concatenate([times[:-1] - 30, times,
                                                                                       times[1:] + 30]))
    assert (at[0] - planned.start + 15) % 30 - 15 == pytest.approx(0.0, abs=1e-3)
    assert at[1] - at[0] == pytest.approx(planned.length, abs=1e-3)


def test_leg_warp_is_bounded_and_strength_zero_is_the_body_warp():
    body = _body_warp(30, 40)
    span = Span(3.0, 20.0)
    on_body = np.interp(span.length + span.start, body, np.arange(31.0)) - np.interp(span.start, body, np.arange(31.0))
    warp, reached = leg_warp(body, 40.0, span, Span(10.0, 2.0))      # a stance of 2 frames asked for
    assert reached.length == pytest.approx(on_body / LEG_BOUND, abs=0.01)
    same, _ = leg_warp(body, 40.0, span, Span(10.0, 2.0), strength=0.0)
    np.testing.assert_allclose(same, body, atol=1e-9)
    assert STRENGTHS[0] == 1.0 and STRENGTHS[-1] == 0.0


def test_ms_is_placed_by_the_other_legs_swing():
    assert [side_of(x) for x in ("SS_L", "ES_L", "MS_L", "SS_R", "MS_R")] == ["left", "left", "right", "right",
                                                                                  "left"]


# ------------------------------------------------------------------ reach: toe pivot, pelvis drop, knee

def test_toe_pivot_keeps_the_toe_and_puts_the_ankle_within_reach():
    hip = np.array([[0.0, 90.0, 0.0], [0.0, 90.0, 0.0]])
    ankle = np.array([[-40.0, 8.0, 0.0], [-10.0, 8.0, 0.0]])     # the first out of reach (90.6 > 88)
    toe = ankle + np.array([15.0, -6.0, 0.0])
    reach = np.array([88.0, 88.0])
    goal, orientation = toe_pivot(hip, ankle, toe, reach, np.broadcast_to(np.eye(3), (2, 3, 3)))
    assert np.linalg.norm(hip[0] - goal[0]) == pytest.approx(88.0)
    assert np.linalg.norm(goal[0] - toe[0]) == pytest.approx(np.linalg.norm(ankle[0] - toe[0]))
    assert goal[0, 1] > ankle[0, 1]                                # the heel lifts
    np.testing.assert_allclose(orientation[0] @ (ankle[0] - toe[0]) / np.linalg.norm(ankle[0] - toe[0]),
                               (goal[0] - toe[0]) / np.linalg.norm(goal[0] - toe[0]), atol=1e-9)
    np.testing.assert_allclose(goal[1], ankle[1])
    np.testing.assert_allclose(orientation[1], np.eye(3))


def test_toe_pivot_eases_out_by_its_weight():
    hip = np.array([[0.0, 90.0, 0.0]] * 3)
    ankle = np.array([[-40.0, 8.0, 0.0]] * 3)                     # out of reach (90.6 > 88) in every frame
    toe = ankle + np.array([15.0, -6.0, 0.0])
    full, _ = toe_pivot(hip, ankle, toe, np.full(3, 88.0), np.broadcast_to(np.eye(3), (3, 3, 3)))
    eased, turn = toe_pivot(hip, ankle, toe, np.full(3, 88.0), np.broadcast_to(np.eye(3), (3, 3, 3)),
                            np.array([1.0, 0.5, 0.0]))
    np.testing.assert_allclose(eased[0], full[0])
    np.testing.assert_allclose(eased[1], 0.5 * (ankle[1] + full[1]))
    np.testing.assert_allclose(eased[2], ankle[2])
    np.testing.assert_allclose(turn[2], np.eye(3))


def test_the_lock_holds_a_foot_only_where_it_is_planted_within_its_span():
    frames = 20
    span = Span(4.0, 10.0)                              # frames 4-13, and 3 and 14 beside it
    ankle = np.zeros(frames, dtype=bool)
    ankle[6:10] = True                                  # the heel lands two frames into the span
    toe = np.zeros(frames, dtype=bool)
    toe[7:13] = True                                    # the toe is down from 7 and rolls off at 12
    held_ankle, held_toe = held_flags(span, ankle, toe, frames)
    # The ankle from its first planted frame to its last; the toe where it is planted or the ankle held. The
    # slow approach (frames 3-5) and lift (13-14) the span also holds are left to the leg.
    assert np.flatnonzero(held_ankle).tolist() == [6, 7, 8, 9]
    assert np.flatnonzero(held_toe).tolist() == [6, 7, 8, 9, 10, 11, 12]
    # A toe walker: the toe lands first, and the ankle is held from there.
    toe_first = np.zeros(frames, dtype=bool)
    toe_first[5:13] = True
    held_ankle, _ = held_flags(span, ankle, toe_first, frames)
    assert np.flatnonzero(held_ankle).tolist() == [5, 6, 7, 8, 9]
    # Across the loop's seam.
    shifted = held_flags(Span(14.0, 10.0), np.roll(ankle, 10), np.roll(toe, 10), frames)
    assert np.flatnonzero(shifted[0]).tolist() == sorted((np.arange(6, 10) + 10) % frames)


def test_pelvis_drop_lowers_only_where_a_leg_cannot_reach_and_is_bounded():
    frames = 40
    hips = np.zeros((1, frames, 3))
    hips[..., 1] = 90.0
    goals = np.zeros((1, frames, 3))
    goals[0, :, 0] = 30.0
    goals[0, 18:22, 0] = 50.0                 # out of reach (sqrt(50^2 + 90^2) = 103 > 95)
    reach = np.full((1, frames), 95.0)
    drop = pelvis_drop(hips, goals, reach, np.array([0.0, 1.0, 0.0]), 20.0, 3)
    need = 90.0 - np.sqrt(95.0 ** 2 - 50.0 ** 2)
    assert np.all(drop[18:22] >= 0.97 * need) and np.all(drop <= 20.0)
    assert drop[0] == pytest.approx(0.0, abs=1e-6) and drop[-1] == pytest.approx(0.0, abs=1e-6)
    assert np.max(np.abs(np.diff(drop))) < 0.5 * need           # it eases in and out
    assert not pelvis_drop(hips, goals * 0.5, reach, np.array([0.0, 1.0, 0.0]), 20.0, 3).any()


def test_knee_ik_bends_a_straight_knee_forward_never_backward():
    walk = synth_walk("basic", cycles=2, fps=30)
    analysis = analyse(walk.motion)
    motion, rig = walk.motion, analysis.rig
    rotations, translations = np.array(motion.rotations), np.array(motion.translations)
    hinge = next(h for h in find_hinges(motion, rig) if h.joint == rig["left_knee"])
    bend = signed_bend(rotations, translations, hinge)
    frames = np.argsort(np.abs(bend))[:3]                              # the straightest knees of the walk
    # Overstretch them 3 degrees past straight: the bend plane of the pose itself now points backward.
    from scipy.spatial.transform import Rotation
    knee = rig["left_knee"]
    turn = Rotation.from_rotvec(np.radians(-(bend[frames] + 3.0))[:, None] * hinge.axis[None])
    rotations[frames, knee] = (turn * Rotation.from_quat(rotations[frames, knee])).as_quat()
    assert np.all(signed_bend(rotations, translations, hinge)[frames] == pytest.approx(-3.0, abs=0.5))
    from locomotion.core.kinematics import forward_kinematics
    pose = forward_kinematics(motion.skeleton, rotations, translations)
    hip, ankle = pose.positions[:, rig["left_hip"]], pose.positions[:, rig["left_ankle"]]
    target = hip + 0.85 * (ankle - hip)                               # closer: the knee must bend
    weight = np.zeros(motion.frame_count)
    weight[frames] = 1.0                                              # only the overstretched frames move
    solved = solve_leg(motion.skeleton, rotations, translations, rig["left_hip"], rig["left_knee"],
                       rig["left_ankle"], target, weight)
    after = signed_bend(solved, translations, hinge)[frames]
    assert np.all(after > 10.0), after                                 # forward, as the walk bends it
    reached = forward_kinematics(motion.skeleton, solved, translations).positions[frames, rig["left_ankle"]]
    np.testing.assert_allclose(reached, target[frames], atol=1e-6 * analysis.body.leg_length)


# ------------------------------------------------------------------ transfers

def test_synthetic_output_takes_the_sources_contact_shares():
    basic = synth_walk("basic", cycles=4, fps=30, noise=0.0).motion
    energetic = synth_walk("energetic", cycles=4, fps=30, noise=0.0).motion
    given, source = analyse(basic), analyse(energetic, foot="left")
    wanted, before = _cycle_shares(source), _cycle_shares(given)
    output, report = transfer(basic, [(energetic, 1.0)], cycles=3)
    got = _shares(output, given)
    one_warp, _ = transfer(basic, [(energetic, 1.0)], cycles=3, leg_timing=False)
    plain = _shares(one_warp, given)
    frame = 1.0 / report["output_frames"]
    for side in SIDES:
        assert abs(got[side] - wanted[side]) <= 1.5 * frame, (side, got, wanted, before)
        assert abs(got[side] - wanted[side]) < abs(plain[side] - wanted[side]) or abs(plain[side] - wanted[side]) \
            <= 1.5 * frame
    assert report["contact"]["planned"]["left"][1] == pytest.approx(wanted["left"] * report["output_frames"], abs=0.5)


def test_legs_go_only_as_far_as_the_foot_shift_bound_allows(monkeypatch):
    import locomotion.timing.legs as legs
    basic = synth_walk("basic", cycles=4, fps=30, noise=0.0).motion
    energetic = synth_walk("energetic", cycles=4, fps=30, noise=0.0).motion
    _, free = transfer(basic, [(energetic, 1.0)], cycles=1)
    assert free["contact"]["strength"] == 1.0 and not any("of the way" in w for w in free["timing_warnings"])
    monkeypatch.setattr(legs, "SHIFT_BOUND", 1e-6)     # no foot may leave its leg's own pose
    _, held = transfer(basic, [(energetic, 1.0)], cycles=1)
    assert any("went 0% of the way" in w for w in held["timing_warnings"]), held["timing_warnings"]
    assert held["contact"]["strength"] == 0.0
    # At strength 0 each leg plays on the body's warp: its reached span is where that warp puts the input's.
    np.testing.assert_allclose(held["leg_warps"]["left"], held["time_warp"], atol=1e-3)


def test_legs_that_make_the_feet_skate_go_less_far(monkeypatch):
    import locomotion.timing.legs as legs
    basic = synth_walk("basic", cycles=4, fps=30, noise=0.0).motion
    energetic = synth_walk("energetic", cycles=4, fps=30, noise=0.0).motion
    monkeypatch.setattr(legs, "SKATE_GUARD", 0.0)       # any skate at all is too much ...
    monkeypatch.setattr(legs, "SKATE_FLOOR", 0.0)
    _, report = transfer(basic, [(energetic, 1.0)], cycles=1)
    assert report["contact"]["strength"] == 0.0             # ... so the legs end on the body's warp
    assert any("skated past" in w for w in report["timing_warnings"]), report["timing_warnings"]


def test_methods_ratio_and_paper_and_phase_edits_keep_one_warp():
    basic = synth_walk("basic", cycles=4, fps=30).motion
    tired = synth_walk("tired", cycles=4, fps=30).motion
    for options in ({"method": "ratio"}, {"method": "ratio", "warp": "linear", "succession": "paper"},
                    {"stretch": {"MS-ES": 1.3}}, {"leg_timing": False}):
        _, report = transfer(basic, [(tired, 1.0)], **options)
        assert report["contact"] is None


REAL_PAIRS = [("normal", "tired"), ("happy", "sad"), ("not-confident", "masculinity"), ("proud", "happy"),
              ("old", "childish"), ("sad", "angry")]


@pytest.fixture(scope="module")
def real_transfers(shared_data):
    """pair -> (input Analysis, source Analysis, output of 3 cycles, report), each transfer made once."""
    made = {}

    def get(pair):
        if pair not in made:
            given_motion, source_motion = (read_bvh(shared_data / "bandai" / f"walk_{name}_001.bvh") for name in pair)
            given = analyse(given_motion)
            try:
                source = analyse(source_motion, foot=given.cycle.foot, require_cycle=True)
            except CycleError:
                source = analyse(source_motion)
            made[pair] = (given, source, *transfer(given_motion, [(source_motion, 1.0)], cycles=3))
        return made[pair]
    return get


# Measured since the contact rule reads the slow approach and lift as contact (CONTACT_SPEED 1.0 L/s) and the
# lock holds a foot only where it is planted: walk_happy's legs cannot go toward walk_sad's long stance at all
# (the foot would move more than SHIFT_BOUND from its leg's pose: strength 0) and the body's warp shortens the
# right one; walk_not-confident's left foot, held over its planned span, stays low and slow 0.13 of the cycle
# longer than planned, as the lock eases it in and out.
SHORT_OF_CONTACT = {("happy", "sad"), ("not-confident", "masculinity")}


@pytest.mark.parametrize("pair", [pytest.param(p, marks=pytest.mark.xfail(strict=True, reason="see SHORT_OF_CONTACT"))
                                  if p in SHORT_OF_CONTACT else p for p in REAL_PAIRS],
                         ids=["-".join(p) for p in REAL_PAIRS])
def test_real_outputs_carry_the_sources_contact(real_transfers, pair):
    given, source, output, report = real_transfers(pair)
    got, wanted, before = _shares(output, given), _cycle_shares(source), _cycle_shares(given)
    n_out = report["output_frames"]
    reached = {side: report["contact"]["reached"][side][1] / n_out for side in SIDES}
    for side in SIDES:
        # The foot is down over the span the legs reached (the lock grows it into frames where the foot is
        # already down, within a tenth of a second), and that span lies toward the source's share (the whole way
        # unless the leg's bound or the pop guard stopped it).
        slack = (0.1 * output.fps + 0.5) / n_out
        assert abs(got[side] - reached[side]) <= slack, (side, got, reached)
        assert abs(reached[side] - wanted[side]) <= abs(before[side] - wanted[side]) + 1.0 / n_out, \
            (side, reached, wanted, before)


def test_real_outputs_carry_the_sources_contact_on_the_whole(real_transfers):
    # Over the six pairs and both feet, the outputs' contact shares lie clearly nearer the sources' than the
    # inputs' do (measured: 0.07 against 0.11 of the cycle on average).
    got, given = [], []
    for pair in REAL_PAIRS:
        analysis, source, output, _ = real_transfers(pair)
        shares, wanted, before = _shares(output, analysis), _cycle_shares(source), _cycle_shares(analysis)
        got += [abs(shares[side] - wanted[side]) for side in SIDES]
        given += [abs(before[side] - wanted[side]) for side in SIDES]
    assert np.mean(got) <= 0.75 * np.mean(given), (np.round(got, 3), np.round(given, 3))


@pytest.mark.parametrize("pair", REAL_PAIRS, ids=["-".join(p) for p in REAL_PAIRS])
def test_real_outputs_keep_the_feet_and_knees(real_transfers, pair):
    given, source, output, report = real_transfers(pair)
    # No lunge: the ankles reach no further from the pelvis than in input or source, but for a little.
    assert _reach(output, given) <= 1.25 * max(_reach(repeat(given.cycle, 3), given),
                                               _reach(repeat(source.cycle, 3), source))
    reference = foot_skate(repeat(given.cycle, 3), given.rig, given.body)
    assert foot_skate(output, given.rig, given.body) <= 1.1 * reference
    quality = report["quality"]
    assert quality["output"]["hinge_violations"]["count"] <= max(quality["input"]["hinge_violations"]["count"],
                                                                  *(s["hinge_violations"]["count"]
                                                                    for s in quality["sources"]))
    errors = np.abs([e for e in report["global_keytime_errors"] if e is not None])
    assert np.mean(errors <= 1.0 + 1e-6) >= 0.6, report["global_keytime_errors"]
