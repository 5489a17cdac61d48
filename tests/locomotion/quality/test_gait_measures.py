"""The quality block's gait measures (issue 20) on synthetic walks whose truth is known: stance shares and
limp, a pelvis surge, a one-frame snap, knees that stay bent, an arm out of step, and their warnings."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from locomotion.core.ops import with_rotations
from locomotion.gait.analysis import analyse
from locomotion.gait.joints import find_hinges
from locomotion.quality.measures import measures
from locomotion.quality.report import (
    KNEE_SLACK_DEG,
    LIMP_SLACK,
    SNAP_LIMIT,
    SURGE_VARIATION_SLACK,
    gait_warnings,
)
from locomotion.samples.synth import PROFILES, synth_walk


@pytest.fixture(scope="module")
def basic():
    return analyse(synth_walk("basic", cycles=3, fps=60).motion)


def _measured(analysis, cycle=None):
    cycle = analysis.cycle if cycle is None else cycle
    return measures("clip", cycle, analysis.rig, analysis.body, hinges=find_hinges(analysis.cycle.motion, analysis.rig))


def _with_knee_turn(analysis, degrees: np.ndarray):
    """The cycle with both knees turned further about their bend axes by `degrees` (N,) per frame."""
    motion = analysis.cycle.motion
    hinges = [h for h in find_hinges(motion, analysis.rig) if h.name.endswith("_knee")]
    rotations = np.array(motion.rotations)
    for h in hinges:
        rotations[:, h.joint] = (Rotation.from_quat(rotations[:, h.joint])
                                 * Rotation.from_rotvec(np.radians(degrees)[:, None] * h.axis)).as_quat()
    return replace(analysis.cycle, motion=with_rotations(motion, [h.joint for h in hinges], rotations))


def test_a_walks_own_cycle_raises_no_gait_warning_and_its_stance_shares_are_the_truth(basic):
    m = _measured(basic)
    profile = PROFILES["basic"]
    cycle_seconds = profile.stance("left") + profile.swing
    for side in ("left", "right"):
        assert m["stance_share"][side] == pytest.approx(profile.stance(side) / cycle_seconds, abs=0.04), side
    truth = abs(profile.stance("left") - profile.stance("right")) / cycle_seconds
    assert m["limp"] == pytest.approx(truth, abs=0.02)
    assert gait_warnings(m, [m], m) == []
    assert set(m["largest_angular_acceleration"]) == {"knee", "elbow"}
    assert set(m["straightest_knee_deg"]) == {"left", "right"}


def test_a_limping_walk_is_measured_and_warned(basic):
    profile = replace(PROFILES["basic"], right_foot_flat=0.02, right_push_off=0.2)
    limping = analyse(synth_walk(profile, cycles=3, fps=60).motion)
    m = _measured(limping)
    truth = abs(profile.stance("left") - profile.stance("right")) / (profile.stance("left") + profile.swing)
    # The contact rule counts the slow, low lift of a toe as contact (gait.contact.CONTACT_SPEED), more of it
    # on the longer push off: the limp it reads is the truth's less up to 0.08 of the cycle.
    assert truth - 0.08 <= m["limp"] <= truth + 0.02
    assert m["limp"] > _measured(basic)["limp"] + LIMP_SLACK
    assert any(w.startswith("limp:") for w in gait_warnings(_measured(basic), [_measured(basic)], m))


def test_a_one_frame_knee_snap_is_a_snap_and_a_smooth_bend_is_not(basic):
    n = basic.cycle.frames
    snap = np.zeros(n)
    snap[n // 3] = 12.0
    reference = _measured(basic)
    snapped = _measured(basic, _with_knee_turn(basic, snap))
    assert snapped["largest_angular_acceleration"]["knee"] > SNAP_LIMIT * reference["largest_angular_acceleration"]["knee"]
    assert any(w.startswith("snap:") for w in gait_warnings(reference, [reference], snapped))
    smooth = _measured(basic, _with_knee_turn(basic, 3.0 * np.sin(2 * np.pi * np.arange(n) / n)))
    assert not any(w.startswith("snap:") for w in gait_warnings(reference, [reference], smooth))


def test_knees_that_never_straighten_are_warned(basic):
    reference = _measured(basic)
    bent = _measured(basic, _with_knee_turn(basic, np.full(basic.cycle.frames, KNEE_SLACK_DEG + 4.0)))
    for side in ("left", "right"):
        assert bent["straightest_knee_deg"][side] == pytest.approx(
            reference["straightest_knee_deg"][side] + KNEE_SLACK_DEG + 4.0, abs=0.5)
    assert sum(w.startswith("knees:") for w in gait_warnings(reference, [reference], bent)) == 2


def test_a_pelvis_played_unevenly_surges(basic):
    cycle = basic.cycle
    n = cycle.frames
    # Play the cycle fast over its first half and slow over its second: the pelvis speed varies with it.
    t = np.arange(n) / n
    warp = (t + 0.12 * np.sin(2 * np.pi * t)) * n
    channels = np.array(cycle.motion.channels)
    extended = np.concatenate([channels, channels[:1]])
    frames = np.arange(n + 1)
    uneven_channels = np.stack([np.interp(warp, frames, extended[:, c]) for c in range(channels.shape[1])], axis=1)
    # The root's travel keeps its wrap: interpolate it on the unwrapped track.
    travel = np.concatenate([channels[:, :3], channels[:1, :3] + (channels[-1, :3] - channels[-2, :3]) + channels[-1, :3]
                             - channels[0, :3]])
    uneven_channels[:, :3] = np.stack([np.interp(warp, frames, travel[:, c]) for c in range(3)], axis=1)
    uneven = replace(cycle, motion=cycle.motion.with_channels(uneven_channels))
    reference, surging = _measured(basic), _measured(basic, uneven)
    assert surging["pelvis_speed"]["variation"] > reference["pelvis_speed"]["variation"] + SURGE_VARIATION_SLACK
    assert any(w.startswith("pelvis surge:") for w in gait_warnings(reference, [reference], surging))


def test_an_arm_out_of_step_with_the_legs_is_warned_where_one_clip_barely_swings():
    swinging = analyse(synth_walk("basic", cycles=3, fps=60).motion)
    still = analyse(synth_walk("basic", cycles=3, fps=60, arm_swing=1.0).motion)
    late = analyse(synth_walk("basic", cycles=3, fps=60, arm_lag=0.0).motion)
    m_swing, m_still = _measured(swinging), _measured(still)
    # An arm swinging half a cycle out of phase: its coordination is far below both clips'.
    shifted = _measured(late, replace(late.cycle, motion=_half_cycle_arms(late)))
    assert shifted["arm_swing"]["left"] >= 0.05
    warnings = gait_warnings(m_swing, [m_still], shifted)
    assert any(w.startswith("arms:") and "swings with the legs" in w for w in warnings), warnings
    assert not any(w.startswith("arms:") for w in gait_warnings(m_swing, [m_still], m_swing))


def _half_cycle_arms(analysis):
    """The cycle's motion with every arm joint played half a cycle late."""
    motion = analysis.cycle.motion
    joints = sorted({j for role, j in analysis.rig.joints.items()
                     if role.split("_", 1)[-1] in ("shoulder", "upper_arm", "forearm", "elbow", "hand")})
    rotations = np.array(motion.rotations)
    rotations[:, joints] = np.roll(rotations[:, joints], analysis.cycle.frames // 2, axis=0)
    return with_rotations(motion, joints, rotations)


def test_a_knee_is_judged_while_its_foot_is_down(basic):
    # Straightened past its stance's straightest in the swing alone, the knee reads as before: a knee straight
    # only at the strike and bent through the stance must not pass as straight.
    from locomotion.gait.joints import signed_bend
    from locomotion.quality.measures import contact_masks
    cycle = basic.cycle
    reference = _measured(basic)
    knees = {h.name.split("_")[0]: h for h in find_hinges(cycle.motion, basic.rig) if h.name.endswith("_knee")}
    down = contact_masks(cycle, basic.rig, basic.body)["left"]
    bend = signed_bend(np.array(cycle.motion.rotations), np.array(cycle.motion.translations), knees["left"])
    change = np.where(down, 0.0, (reference["straightest_knee_deg"]["left"] - 5.0) - bend)
    motion = cycle.motion
    rotations = np.array(motion.rotations)
    h = knees["left"]
    rotations[:, h.joint] = (Rotation.from_quat(rotations[:, h.joint])
                             * Rotation.from_rotvec(np.radians(change)[:, None] * h.axis)).as_quat()
    turned = replace(cycle, motion=with_rotations(motion, [h.joint], rotations))
    after = _measured(basic, turned)
    straight = signed_bend(np.array(turned.motion.rotations), np.array(turned.motion.translations), h)
    assert straight.min() == pytest.approx(reference["straightest_knee_deg"]["left"] - 5.0, abs=0.1)
    assert after["straightest_knee_deg"]["left"] == pytest.approx(reference["straightest_knee_deg"]["left"], abs=0.1)
