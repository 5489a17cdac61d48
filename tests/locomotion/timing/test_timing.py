"""Global timing transfer: Eq. (1) by hand, key-time matching, phase edits, blends, and the whole transfer
on synthetic walks (known timing) and on the shared real walks."""
from __future__ import annotations

from itertools import permutations
from types import SimpleNamespace

import numpy as np
import pytest

from locomotion.io.bvh import read_bvh, write_bvh
from locomotion.gait.cycle import KeyTime, repeat
from locomotion.core.kinematics import global_pose, root_relative
from locomotion.quality.skate import distance_to_track, foot_skate
from locomotion.samples.synth import synth_walk
from locomotion.timing.warp import GUARD_STEPS
from locomotion.errors import CycleError, TransferError
from locomotion.gait.analysis import analyse
from locomotion.timing.transfer import transfer
from locomotion.timing.match import match_keytimes, phases_in_order
from locomotion.timing.phases import parse_stretch, ratio_phases
from locomotion.timing.retime import retime

LABELS = ["SS_L", "MS_L", "ES_L", "SS_R", "MS_R", "ES_R"]


def _arc(phase_frames, phase_arcs):
    """Cumulative arc (N + 1,) moving at constant speed inside each phase."""
    steps = np.concatenate([np.full(n, a / n) for n, a in zip(phase_frames, phase_arcs)])
    return np.concatenate([[0.0], np.cumsum(steps)])


def _fake_cycle(labels, frames, foot, length=None):
    keys = [KeyTime(label.split("_")[0], "left" if label.endswith("L") else "right", f)
            for label, f in zip(labels, frames)]
    return SimpleNamespace(keytimes=keys, foot=foot, frames=length or max(frames) + 2)


# ------------------------------------------------------------------ Eq. (1) by hand

def test_ratio_phases_match_hand_computed_values():
    # Input: phases 10, 10, 20 frames covering 1, 1, 2 leg lengths. Source: 5, 10, 15 frames covering 0.5, 2, 1.5.
    input_arc = _arc([10, 10, 20], [1.0, 1.0, 2.0])
    source_arc = _arc([5, 10, 15], [0.5, 2.0, 1.5])
    got = ratio_phases(np.array([0, 10, 20.0]), input_arc, 30.0, np.array([0, 5, 15.0]), source_arc, 30.0, 30, 30.0)
    # è = o ë / ö = 1*5/0.5, 1*10/2, 2*15/1.5 = 10, 5, 20; ê = 30 è / 35
    np.testing.assert_allclose(got, [30 * 10 / 35, 30 * 5 / 35, 30 * 20 / 35])


def test_ratio_phases_convert_fps_and_keep_source_duration_in_seconds():
    input_arc = _arc([20, 20, 40], [1.0, 1.0, 2.0])            # the same input at 60 fps
    source_arc = _arc([5, 10, 15], [0.5, 2.0, 1.5])            # source at 30 fps, 1 s
    got = ratio_phases(np.array([0, 20, 40.0]), input_arc, 60.0, np.array([0, 5, 15.0]), source_arc, 30.0, 30, 120.0)
    np.testing.assert_allclose(got, np.array([10, 5, 20]) * 120 / 35)
    assert got.sum() == pytest.approx(120.0)


def test_ratio_phases_fall_back_to_source_lengths_where_the_source_stands_still():
    input_arc = _arc([10, 10, 20], [1.0, 1.0, 2.0])
    source_arc = _arc([5, 10, 15], [0.5, 0.0, 1.5])            # no travel in phase 2
    got = ratio_phases(np.array([0, 10, 20.0]), input_arc, 30.0, np.array([0, 5, 15.0]), source_arc, 30.0, 30, 30.0)
    np.testing.assert_allclose(got, 30 * np.array([10, 10, 20]) / 40)


# ------------------------------------------------------------------ correspondence and phase edits

def test_match_keytimes_same_order():
    c = match_keytimes(_fake_cycle(LABELS, [0, 4, 15, 16, 21, 31], "left"),
                       _fake_cycle(LABELS, [0, 6, 20, 22, 28, 40], "left"))
    assert c.labels == tuple(LABELS) and not c.mirrored and not c.dropped_input
    np.testing.assert_array_equal(c.source_frames, [0, 6, 20, 22, 28, 40])


def test_match_keytimes_mirrors_feet_and_meets_key_times_out_of_order_halfway():
    source = ["SS_R", "ES_L", "MS_R", "SS_L", "ES_R", "MS_L"]   # double support: ES of the other foot first
    c = match_keytimes(_fake_cycle(LABELS, [0, 4, 15, 16, 21, 31], "left", 32),
                       _fake_cycle(source, [0, 3, 6, 20, 23, 26], "right", 40))
    assert c.mirrored and not c.dropped_input and not c.dropped_source
    assert c.labels == tuple(LABELS)
    # Mirrored, the source reads SS_L 0, ES_R 3, MS_L 6, SS_R 20, ES_L 23, MS_R 26 (of 40). The input has ES_L
    # before SS_R, the source after it (23 > 20): both meet at 21.5, a quarter frame apart.
    # The input's ES_R ends its cycle (31 of 32): the source's one at 3 is taken a cycle later (43), past
    # the end, and is held a quarter frame before it.
    np.testing.assert_allclose(c.source_frames, [0, 6, 21.5, 21.75, 26, 39.75])
    assert set(c.reordered) == {"ES_L", "SS_R", "ES_R", "SS_L"}   # ES_R meets the next cycle's SS_L


def test_match_keytimes_keeps_frames_where_orders_agree():
    source = ["SS_L", "MS_L", "ES_R", "SS_R", "MS_R", "ES_L"]
    c = match_keytimes(_fake_cycle(source, [0, 5, 8, 20, 25, 28], "left", 40),
                       _fake_cycle(source, [0, 6, 10, 22, 27, 33], "left", 44))
    np.testing.assert_array_equal(c.source_frames, [0, 6, 10, 22, 27, 33])
    assert not c.reordered


def test_output_phases_follow_the_reference_order_across_the_seam():
    # The output's start key time found one frame before the seam (at 37 of 37), its last one just past it
    # (at 0), and SS_R a frame before ES_L where the reference has ES_L first: differencing in label order
    # gave [-30, 13, -1, 6, -25, 37].
    reference = np.array([0, 4, 16, 16.25, 20, 31], dtype=float)
    found = np.array([37, 7, 20, 19, 25, 0], dtype=float)
    phases, moved = phases_in_order(reference, 32, found, 37)
    assert phases.min() >= 0 and phases.sum() == pytest.approx(37)
    assert phases.tolist() == pytest.approx([7, 12.5, 0, 5.5, 12, 0])
    assert moved.tolist() == [False, False, True, True, False, False]
    in_order = np.array([1, 5, 17, 18, 22, 33], dtype=float)
    phases, moved = phases_in_order(reference, 32, in_order, 36)
    assert phases.tolist() == pytest.approx([4, 12, 1, 4, 11, 4]) and not moved.any()


def test_match_keytimes_names_the_mismatch():
    with pytest.raises(TransferError, match="source cycle at MS_L"):
        match_keytimes(_fake_cycle(LABELS, [0, 4, 15, 16, 21, 31], "left"),
                       _fake_cycle(["MS_L", "SS_L"], [0, 5], "left"))


def test_parse_stretch_by_kind_and_by_foot():
    np.testing.assert_array_equal(parse_stretch({"MS-ES": 1.5}, LABELS), [1, 1.5, 1, 1, 1.5, 1])
    np.testing.assert_array_equal(parse_stretch({"MS_L-ES_L": 2, "ES_L-SS_L": 3}, LABELS), [1, 2, 3, 3, 3, 3])
    walking = ["SS_R", "ES_L", "MS_R", "SS_L", "ES_R", "MS_L"]    # a span may cover several phases
    np.testing.assert_array_equal(parse_stretch({"MS-ES": 2}, walking), [2, 1, 2, 2, 1, 2])
    np.testing.assert_array_equal(parse_stretch({"MS_R-ES_L": 2}, walking), [2, 1, 2, 2, 2, 2])
    with pytest.raises(TransferError, match="key times are SS_L MS_L"):
        parse_stretch({"HS-ES": 2}, LABELS)
    with pytest.raises(TransferError, match="positive"):
        parse_stretch({"MS-ES": -1}, LABELS)
    with pytest.raises(TransferError, match="both ends"):
        parse_stretch({"MS_L-ES": 2}, LABELS)


# ------------------------------------------------------------------ synthetic walks

@pytest.fixture(scope="module")
def walks():
    out = {name: synth_walk(name, cycles=3, fps=30) for name in ("basic", "female", "tired", "jogging", "sneaky")}
    # Another skeleton, unit and up axis: only timing may cross over.
    out["female_cmu"] = synth_walk("female", cycles=3, fps=30, units="m", naming="cmu", up="z")
    return out


@pytest.fixture(scope="module")
def analyses(walks):
    return {name: analyse(w.motion) for name, w in walks.items()}


def test_constant_speed_walks_keep_their_own_phase_proportions(walks, analyses):
    # Both synthetic pelvises travel at a constant speed, so Eq. (1) reduces to e_i * N_T / N_I.
    a, b = analyses["basic"], analyses["female_cmu"]
    result = retime(a.cycle, a.rig, a.body, [(b.cycle, b.rig, b.body, 1.0)], method="ratio")
    expected = result.input_phases * b.cycle.frames / a.cycle.frames
    np.testing.assert_allclose(result.target_phases, expected, atol=0.05 * expected.max())
    assert result.motion.frame_count == b.cycle.frames


@pytest.mark.parametrize("pair", [("female", "basic"), ("tired", "female_cmu"), ("jogging", "basic"),
                                  ("basic", "jogging"), ("female", "tired")])
def test_output_key_times_where_eq1_puts_them(walks, pair):
    output, report = transfer(walks[pair[0]].motion, [(walks[pair[1]].motion, 1.0)], shift=False, scale=False,
                              method="ratio")
    assert abs(report["output_frames"] - report["source_frames"]) <= 1
    errors = np.array(report["output_keytime_errors"], dtype=float)
    assert not np.isnan(errors).any(), report["output_keytimes"]
    # Detected key times are whole frames; Eq. (1) puts them between frames: compare with its nearest frame.
    targets = np.array(report["target_keytimes"], dtype=float)
    frame_errors = np.array(report["output_keytimes"], dtype=float) - np.round(targets)
    assert np.abs(frame_errors).max() <= 1.0 + 1e-6, dict(zip(report["labels"], frame_errors))
    assert np.abs(errors).max() <= 1.5, dict(zip(report["labels"], errors))


def test_shares_put_key_times_where_the_source_has_them(walks, analyses):
    # "shares" takes the source's phase durations (bounded: see warp.PHASE_BOUND): the stance and
    # double-support shares are the source's, whatever the input's were.
    a, b = analyses["basic"], analyses["tired"]
    result = retime(a.cycle, a.rig, a.body, [(b.cycle, b.rig, b.body, 1.0)], method="shares")
    assert result.method == "shares" and result.warp_kind == "paced"
    source_share = result.source_phases / result.source_phases.sum()
    input_share = result.input_phases / result.input_phases.sum()
    share = result.target_phases / result.target_phases.sum()
    bound = result.guard[0]   # the pop guard may have tightened warp.PHASE_BOUND (warp.GUARD_STEPS)
    assert bound in {step[0] for step in GUARD_STEPS}
    inside = (source_share > input_share / bound) & (source_share < input_share * bound)
    assert inside.all()
    np.testing.assert_allclose(share[inside], source_share[inside] * share[inside].sum() / source_share[inside].sum(),
                               rtol=1e-6)
    output, report = transfer(walks["basic"].motion, [(walks["tired"].motion, 1.0)], shift=False, scale=False,
                              method="shares")
    errors = np.abs(np.array(report["output_keytime_errors"], dtype=float))
    assert not np.isnan(errors).any() and errors.max() <= 1.5, dict(zip(report["labels"], errors))


def test_output_duration_is_the_source_cycle_duration_at_any_fps(walks):
    source = walks["tired"].motion
    output, report = transfer(walks["basic"].motion, [(source, 1.0)], fps=60, measure=False)
    source_seconds = report["source_frames"] / source.fps
    assert output.fps == pytest.approx(60.0)
    assert abs(output.frame_count - source_seconds * 60) <= 1


@pytest.mark.parametrize("method", ["ratio", "arclength"])
def test_global_transfer_never_invents_poses(walks, analyses, method):
    a, b = analyses["basic"], analyses["sneaky"]
    result = retime(a.cycle, a.rig, a.body, [(b.cycle, b.rig, b.body, 1.0)], method=method)
    pelvis = a.rig["pelvis"]
    track = root_relative(global_pose(repeat(a.cycle, 2)), pelvis)[:a.cycle.frames + 1]
    points = root_relative(global_pose(result.motion), pelvis)
    distance = distance_to_track(points.reshape(len(points), -1), track.reshape(len(track), -1), 16)
    # The flattened distance bounds every single joint's distance.
    assert distance.max() < 0.01 * a.body.leg_length


def test_arclength_baseline_follows_the_source_arc(analyses):
    a, b = analyses["basic"], analyses["female"]
    result = retime(a.cycle, a.rig, a.body, [(b.cycle, b.rig, b.body, 1.0)], method="arclength")
    warp = result.warp
    assert np.all(np.diff(warp) > 0) and warp[0] == 0 and warp[-1] == pytest.approx(a.cycle.frames)
    assert result.motion.frame_count == b.cycle.frames


def test_output_loops_onto_the_moved_input_cycle(analyses):
    a, b = analyses["female"], analyses["basic"]
    result = retime(a.cycle, a.rig, a.body, [(b.cycle, b.rig, b.body, 1.0)])
    pose = global_pose(repeat(result.cycle, 2))
    relative = root_relative(pose, a.rig["pelvis"])
    jumps = np.linalg.norm(np.diff(relative, axis=0), axis=-1).max(axis=1)
    n = result.motion.frame_count
    assert jumps[n - 1] < 2.0 * np.median(jumps)


def test_foot_skate_no_worse_than_the_input_cycle(walks, analyses):
    for source in ("tired", "jogging"):
        a = analyses["basic"]
        output, _ = transfer(walks["basic"].motion, [(walks[source].motion, 1.0)], cycles=3, measure=False)
        reference = foot_skate(repeat(a.cycle, 3), a.rig, a.body)
        assert foot_skate(output, a.rig, a.body) <= 1.1 * reference + 0.01, source


def test_phase_edit_without_source(walks, analyses):
    a = analyses["basic"]
    plain = retime(a.cycle, a.rig, a.body)
    edited = retime(a.cycle, a.rig, a.body, stretch={"MS-ES": 2.0})
    factors = parse_stretch({"MS-ES": 2.0}, plain.labels)
    expected = plain.input_phases * factors
    np.testing.assert_allclose(edited.target_phases, expected * edited.motion.frame_count / expected.sum())
    assert abs(edited.motion.frame_count - expected.sum()) <= 0.5


def test_phase_edit_on_top_of_a_source(analyses):
    a, b = analyses["basic"], analyses["tired"]
    plain = retime(a.cycle, a.rig, a.body, [(b.cycle, b.rig, b.body, 1.0)])
    edited = retime(a.cycle, a.rig, a.body, [(b.cycle, b.rig, b.body, 1.0)], stretch={"ES_L-SS_L": 2})
    ratio = edited.target_phases / plain.target_phases
    stretched = parse_stretch({"ES_L-SS_L": 2}, plain.labels) > 1
    assert stretched.any() and not stretched.all()
    np.testing.assert_allclose(ratio[stretched] / ratio[~stretched].mean(), 2.0, rtol=1e-6)


def test_timing_blend_mixes_target_phase_lengths(analyses):
    a, b, c = analyses["basic"], analyses["tired"], analyses["female"]
    # The source's shares blend linearly ("rhythm" then chooses among blends of such targets).
    only_b = retime(a.cycle, a.rig, a.body, [(b.cycle, b.rig, b.body, 1.0)], method="shares")
    only_c = retime(a.cycle, a.rig, a.body, [(c.cycle, c.rig, c.body, 1.0)], method="shares")
    zero_c = retime(a.cycle, a.rig, a.body, [(b.cycle, b.rig, b.body, 1.0), (c.cycle, c.rig, c.body, 0.0)],
                    method="shares")
    mixed = retime(a.cycle, a.rig, a.body, [(b.cycle, b.rig, b.body, 0.7), (c.cycle, c.rig, c.body, 0.3)],
                   method="shares")
    assert only_b.labels == only_c.labels == mixed.labels
    np.testing.assert_allclose(zero_c.target_phases, only_b.target_phases)
    blend = 0.7 * only_b.target_phases + 0.3 * only_c.target_phases
    np.testing.assert_allclose(mixed.target_phases, blend * mixed.motion.frame_count / blend.sum())
    assert abs(mixed.motion.frame_count - blend.sum()) <= 0.5


def test_bad_requests_fail_with_clear_errors(walks):
    basic = walks["basic"].motion
    with pytest.raises(TransferError, match="unknown method"):
        transfer(basic, [(basic, 1.0)], method="magic")
    with pytest.raises(TransferError, match="weights"):
        transfer(basic, [(basic, -1.0)])
    with pytest.raises(TransferError, match="cycles"):
        transfer(basic, [(basic, 1.0)], cycles=0)
    standing = basic.with_channels(np.repeat(basic.channels[:1], 60, axis=0))
    with pytest.raises(CycleError, match="timing source 1"):
        transfer(basic, [(standing, 1.0)])


def test_output_keeps_skeleton_and_writes(walks):
    output, report = transfer(walks["basic"].motion, [(walks["female_cmu"].motion, 1.0)], cycles=2)
    assert output.skeleton.same_layout(walks["basic"].motion.skeleton)
    again = read_bvh(write_bvh(output))
    assert again.frame_count == 2 * report["output_frames"]
    for key in ("input_phases", "source_phases", "target_phases", "output_phases", "output_frames",
                "source_frames", "upper_body"):
        assert key in report


# ------------------------------------------------------------------ real clips

SUBSET = ["walk_normal_001.bvh", "walk_tired_001.bvh", "walk_musical_001.bvh", "walk_childish_001.bvh",
          "walk_angry_001.bvh"]


@pytest.fixture(scope="module")
def real_walks(shared_data):
    return {name: read_bvh(shared_data / "bandai" / name) for name in SUBSET}


def test_real_walk_pairs_transfer(real_walks):
    for a, b in permutations(SUBSET, 2):
        output, report = transfer(real_walks[a], [(real_walks[b], 1.0)], measure=False)
        assert abs(report["output_frames"] - report["source_frames"]) <= 1, (a, b)
        assert output.skeleton.same_layout(real_walks[a].skeleton)
        assert {"SS_L", "SS_R"} <= set(report["labels"]), (a, b, report["labels"])


def test_real_walk_foot_skate_and_key_times(real_walks):
    a = analyse(real_walks["walk_normal_001.bvh"])
    for name in ("walk_tired_001.bvh", "walk_childish_001.bvh"):
        output, report = transfer(real_walks["walk_normal_001.bvh"], [(real_walks[name], 1.0)], cycles=3)
        reference = foot_skate(repeat(a.cycle, 3), a.rig, a.body)
        assert foot_skate(output, a.rig, a.body) <= 1.1 * reference + 0.01, name
        errors = np.array(report["global_keytime_errors"], dtype=float)
        assert np.nanmax(np.abs(errors)) <= 1.5, (name, report["labels"], errors)
        # The foot lock holds a rolling toe until it lifts, which the detector sees a little later: it may
        # move a key time by up to 2.5 frames (30 fps) from where the time warp alone put it.
        locked = np.array(report["output_keytime_errors"], dtype=float)
        assert np.nanmax(np.abs(locked - errors)) <= 2.5, (name, report["labels"], locked, errors)


def test_real_output_phases_are_lengths_that_fill_the_cycle(real_walks):
    for a, b in permutations(SUBSET[:3], 2):
        _, report = transfer(real_walks[a], [(real_walks[b], 1.0)])
        phases = np.array(report["output_phases"], dtype=float)
        assert phases.min() >= 0 and phases.sum() == pytest.approx(report["output_frames"]), (a, b, phases)
        assert set(report["output_reordered_keytimes"]) <= set(report["labels"])


def test_real_non_walk_source_names_the_problem(real_walks, shared_data):
    bow = read_bvh(shared_data / "bandai" / "bow_normal_001.bvh")
    with pytest.raises(CycleError, match="timing source 1"):
        transfer(real_walks["walk_normal_001.bvh"], [(bow, 1.0)])


def test_foot_lock_moves_only_the_legs_and_holds_planted_ankles(analyses):
    from dataclasses import replace

    from locomotion.gait.contact import planted_speeds
    from locomotion.gait.footlock import lock_feet
    a, b = analyses["basic"], analyses["sneaky"]
    result = retime(a.cycle, a.rig, a.body, [(b.cycle, b.rig, b.body, 1.0)])
    locked, info = lock_feet(result.cycle, a.rig, a.body)
    skeleton = locked.skeleton
    legs = {a.rig[f"{side}_{role}"] for side in ("left", "right") for role in ("hip", "knee", "ankle")}
    starts = skeleton.channel_starts
    others = np.concatenate([np.arange(starts[j], starts[j + 1]) for j in range(skeleton.joint_count) if j not in legs])
    assert np.array_equal(locked.channels[:, others], result.motion.channels[:, others])
    assert info["frames"] > 0 and info["largest_correction"] < 0.05

    def ankle_skate(motion):
        speeds, planted = planted_speeds(repeat(replace(result.cycle, motion=motion), 3), a.rig, a.body)
        return float(speeds[:, [0, 2]][planted[:, [0, 2]]].mean())
    assert ankle_skate(locked) < 0.5 * ankle_skate(result.motion)


@pytest.mark.xfail(strict=True, reason="known since issues 9 and 11 met: walk_not-confident keeps ES_L 3 frames after "
                   "SS_R (the toe-tip release), walk_angry lifts that foot as the other lands; the warp puts ES_L "
                   "at output frame 1.1, but the detector finds the output's ES_L at frame 7, outside the limit")
def test_output_key_times_found_where_stances_touch(shared_data):
    # walk_not-confident re-timed by walk_angry gives contacts of one foot that touch after looping.
    output, report = transfer(read_bvh(shared_data / "bandai" / "walk_not-confident_001.bvh"),
                              [(read_bvh(shared_data / "bandai" / "walk_angry_001.bvh"), 1.0)])
    assert report["output_keytimes"] is not None and None not in report["output_keytimes"], report
    # 1.52 frames at 30 fps since ES waits for the toe tip (keytimes._released_by_toe_tip); 1.41 before.
    assert np.nanmax(np.abs(np.array(report["output_keytime_errors"], dtype=float))) <= 2.0


def test_fast_source_on_a_rolling_foot_keeps_foot_skate_down(shared_data):
    # walk_happy's toes roll and slide in push off; re-timed by the faster walk_angry that slide would
    # speed up (1.5x the input cycle's skate before the toe was held in push off).
    happy = read_bvh(shared_data / "bandai" / "walk_happy_001.bvh")
    output, _ = transfer(happy, [(read_bvh(shared_data / "bandai" / "walk_angry_001.bvh"), 1.0)], cycles=3,
                         measure=False)
    a = analyse(happy)
    assert foot_skate(output, a.rig, a.body) <= 1.1 * foot_skate(repeat(a.cycle, 3), a.rig, a.body)
