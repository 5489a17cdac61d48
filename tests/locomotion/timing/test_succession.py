"""Upper-body timing transfer: peak offsets follow the source, amplitudes follow δ, legs untouched."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from locomotion.io.bvh import read_bvh
from locomotion.core.quat import continuous
from locomotion.gait.curves import FLAT_AMPLITUDE, cyclic_peak, joint_curve
from locomotion.gait.rig import leg_joints, upper_pairs
from locomotion.timing.succession import pair_measures, transfer_upper_body
from locomotion.core.quat import wrap_fraction
from locomotion.samples.synth import synth_walk
from locomotion.gait.analysis import analyse
from locomotion.timing.transfer import transfer
from locomotion.timing.retime import retime


def _rotations(motion):
    return continuous(np.array(motion.rotations), axis=0)


def _leg_columns(motion, rig):
    starts = motion.skeleton.channel_starts
    return np.concatenate([np.arange(starts[j], starts[j + 1]) for j in leg_joints(rig, motion.skeleton)])


def _check_offsets_and_amplitudes(target, source, global_result, upper):
    pairs = upper_pairs(target.rig, target.motion.skeleton)
    axes = {j: c.axis for j, c in pair_measures(_rotations(target.cycle.motion), pairs).items()}
    out, before = _rotations(upper.motion), _rotations(global_result.motion)
    frames = upper.motion.frame_count
    checked = 0
    for (p, c), row in zip(pairs, upper.report):
        child, parent = joint_curve(out[:, c], axes[c]), joint_curve(out[:, p], axes[p])
        original = joint_curve(before[:, c], axes[c])
        if row["beta_source"] is not None and original.amplitude >= FLAT_AMPLITUDE:
            offset = wrap_fraction((child.peak - parent.peak) / frames)
            assert abs(wrap_fraction(offset - row["beta_source"])) * frames <= 1.0, row
            checked += 1
        assert child.amplitude == pytest.approx(row["scale"] * original.amplitude, rel=0.03, abs=1e-4), row
    assert checked >= len(pairs) // 2
    return pairs


def test_cyclic_peak_refines_to_subframes():
    frames = np.arange(40)
    curve = np.cos(2 * np.pi * (frames - 7.3) / 40)
    assert cyclic_peak(curve) == pytest.approx(7.3, abs=0.05)
    assert cyclic_peak(np.roll(curve, -8)) == pytest.approx(39.3, abs=0.05)   # peak across the wrap


def test_joint_curve_projects_on_the_principal_axis():
    t = np.linspace(0, 2 * np.pi, 60, endpoint=False)
    axis = np.array([0.0, 0.6, 0.8])
    base = Rotation.from_euler("x", 30, degrees=True)
    track = (base * Rotation.from_rotvec(0.3 * np.sin(t)[:, None] * axis)).as_quat()
    curve = joint_curve(track)
    np.testing.assert_allclose(np.abs(curve.axis), axis, atol=1e-3)
    assert curve.amplitude == pytest.approx(0.6, rel=0.01)
    assert curve.peak == pytest.approx(15.0, abs=0.1) or curve.peak == pytest.approx(45.0, abs=0.1)


@pytest.fixture(scope="module")
def synthetic():
    target = analyse(synth_walk("basic", cycles=3, fps=30).motion)
    # Much later arms and wider swing in the source: shifts and scales are not trivial.
    source = analyse(synth_walk("female", cycles=3, fps=30, arm_lag=0.25, arm_swing=35).motion)
    global_result = retime(target.cycle, target.rig, target.body, [(source.cycle, source.rig, source.body, 1.0)])
    return target, source, global_result


def test_offsets_follow_the_source_and_amplitudes_follow_delta(synthetic):
    target, source, global_result = synthetic
    upper = transfer_upper_body(global_result, target, [(source, 1.0)])
    _check_offsets_and_amplitudes(target, source, global_result, upper)
    assert any(row["shift_frames"] != 0 for row in upper.report)
    assert any(abs(row["scale"] - 1) > 0.05 for row in upper.report)


def test_delta_is_the_ratio_of_amplitude_ratios(synthetic):
    target, source, global_result = synthetic
    upper = transfer_upper_body(global_result, target, [(source, 1.0)], shift=False)
    pairs = upper_pairs(target.rig, target.motion.skeleton)
    mine = pair_measures(_rotations(target.cycle.motion), pairs)
    theirs = pair_measures(_rotations(source.cycle.motion), pairs)
    for (p, c), row in zip(pairs, upper.report):
        if min(mine[p].amplitude, mine[c].amplitude, theirs[p].amplitude, theirs[c].amplitude) < FLAT_AMPLITUDE:
            assert row["scale"] == 1.0
            continue
        delta = (theirs[c].amplitude / theirs[p].amplitude) / (mine[c].amplitude / mine[p].amplitude)
        assert row["scale"] == pytest.approx(np.clip(delta, 0.25, 4.0), rel=1e-4), row
        assert row["shift_frames"] == 0


def test_switches_and_legs_are_bit_identical(synthetic):
    target, source, global_result = synthetic
    legs = _leg_columns(global_result.motion, target.rig)
    for shift, scale in ((True, True), (True, False), (False, True)):
        upper = transfer_upper_body(global_result, target, [(source, 1.0)], shift=shift, scale=scale)
        assert np.array_equal(upper.motion.channels[:, legs], global_result.motion.channels[:, legs])
        assert shift or all(row["shift_frames"] == 0 for row in upper.report)
        assert scale or all(row["scale"] == 1.0 for row in upper.report)
    off = transfer_upper_body(global_result, target, [(source, 1.0)], shift=False, scale=False)
    assert np.array_equal(off.motion.channels, global_result.motion.channels)


@pytest.mark.parametrize("succession", ["paper", "natural"])
def test_whole_transfer_keeps_legs_of_global_transfer(synthetic, succession):
    target, source, _ = synthetic
    full, report = transfer(target.motion, [(source.motion, 1.0)], cycles=2, measure=False, succession=succession)
    plain, _ = transfer(target.motion, [(source.motion, 1.0)], cycles=2, shift=False, scale=False, measure=False,
                        succession=succession)
    legs = _leg_columns(full, target.rig)
    assert np.array_equal(full.channels[:, legs], plain.channels[:, legs])
    assert not np.array_equal(full.channels, plain.channels)
    rows = {"paper": {"parent", "child", "beta_input", "beta_source", "shift_frames", "scale"},
            "natural": {"joint", "order", "phase_input", "phase_source", "shift_frames", "scale"}}
    assert rows[succession] <= set(report["upper_body"][0])
    assert report["succession"] == succession


def test_blend_of_offsets_is_circular(synthetic):
    target, source, global_result = synthetic
    both = transfer_upper_body(global_result, target, [(source, 0.5), (source, 0.5)])
    one = transfer_upper_body(global_result, target, [(source, 1.0)])
    for a, b in zip(both.report, one.report):
        assert a["beta_source"] == pytest.approx(b["beta_source"], abs=1e-6)
        assert a["scale"] == pytest.approx(b["scale"], rel=1e-6)


def test_real_walks_offsets_and_amplitudes(shared_data):
    target = analyse(read_bvh(shared_data / "bandai" / "walk_normal_001.bvh"))
    for name in ("walk_tired_001.bvh", "walk_proud_001.bvh"):
        source = analyse(read_bvh(shared_data / "bandai" / name), foot=target.cycle.foot)
        global_result = retime(target.cycle, target.rig, target.body, [(source.cycle, source.rig, source.body, 1.0)])
        upper = transfer_upper_body(global_result, target, [(source, 1.0)])
        _check_offsets_and_amplitudes(target, source, global_result, upper)
        legs = _leg_columns(global_result.motion, target.rig)
        assert np.array_equal(upper.motion.channels[:, legs], global_result.motion.channels[:, legs])
