"""The pipeline front door: overrides carried by clips, parameter checks, clear errors."""
from __future__ import annotations

import pytest

from locomotion import pipeline
from locomotion.errors import LocomotionError
from locomotion.core.skeleton import Motion
from locomotion.samples.synth import synth_walk


def _with_meta(motion: Motion, **meta) -> Motion:
    return Motion(motion.skeleton, motion.frame_time, motion.channels, name=motion.name, meta=meta)


@pytest.fixture(scope="module")
def walk():
    return synth_walk("basic", cycles=3, fps=30)


def test_stances_carried_by_the_clip_replace_detection(walk):
    rows = [{"foot": t.foot, "ss": t.ss, "ff": t.ff, "ms": t.ms, "ho": t.ho, "es": t.es} for t in walk.stances[:3]]
    result = pipeline.analyse(_with_meta(walk.motion, stances=rows))
    assert [(s.foot, s.ss, s.es) for s in result.keytimes.stances] == [(r["foot"], r["ss"], r["es"]) for r in rows]
    assert result.cycle.start == rows[0]["ss"] and result.cycle.end == rows[2]["ss"]


def test_roles_carried_by_the_clip_are_used_and_checked(walk):
    info = pipeline.clip_info(_with_meta(walk.motion, roles={"head": "Neck"}))
    assert info["rig"]["head"] == "Neck"
    with pytest.raises(LocomotionError, match="'NoSuchJoint', which is not a joint"):
        pipeline.analyse(_with_meta(walk.motion, roles={"left_ankle": "NoSuchJoint"}))


def test_transfer_uses_the_timing_clips_own_overrides(walk):
    source = synth_walk("tired", cycles=3, fps=30)
    # Method "shares" on one warp: the output's key times are where the source's shares put them (method "rhythm"
    # may pick another blend for the edited source, and legs on warps of their own move their feet's key times
    # with the contacts).
    options = {"cycles": 1, "method": "shares", "leg_timing": False}
    plain, plain_report = pipeline.run_transfer(walk.motion, [(source.motion, 1.0)], options)
    # Hand-set key times on the source (every mid-stance 3 frames later) change the phases it gives.
    rows = [{"foot": t.foot, "ss": t.ss, "ff": t.ff, "ms": t.ms + 3, "ho": max(t.ho, t.ms + 3), "es": t.es}
            for t in source.stances]
    edited, edited_report = pipeline.run_transfer(walk.motion, [(_with_meta(source.motion, stances=rows), 1.0)],
                                                  options)
    assert edited_report["source_phases"] != plain_report["source_phases"]
    moved = dict(zip(edited_report["labels"], edited_report["target_keytimes"]))
    before = dict(zip(plain_report["labels"], plain_report["target_keytimes"]))
    assert moved["MS_L"] > before["MS_L"]


def test_transfer_parameters_are_checked(walk):
    with pytest.raises(LocomotionError, match="give at least one timing source"):
        pipeline.run_transfer(walk.motion, [], {})
    with pytest.raises(LocomotionError, match=r"unknown transfer parameter\(s\) \['speed'\]"):
        pipeline.run_transfer(walk.motion, [(walk.motion, 1.0)], {"speed": 2})
    with pytest.raises(LocomotionError, match="cycles must be a whole number from 1 to 100, got 0"):
        pipeline.run_transfer(walk.motion, [(walk.motion, 1.0)], {"cycles": 0})


def test_stretch_alone_edits_the_inputs_own_timing(walk):
    out, report = pipeline.run_transfer(walk.motion, [], {"stretch": {"MS-ES": 1.5}})
    assert out.frame_count > pipeline.analyse(walk.motion).cycle.frames


def test_synthesis_parameters_are_checked(walk):
    path = {"points": [[0, 0], [0, 10]], "units": "leg", "smooth": False}
    with pytest.raises(LocomotionError, match="end must be 'finish' or 'trim'"):
        pipeline.run_synthesize(walk.motion, path, [{"timing": "a"}], {"a": walk.motion}, {"end": "stop"})
    with pytest.raises(LocomotionError, match="schedule segment 0: 'timing' clip 'b' is not loaded"):
        pipeline.run_synthesize(walk.motion, path, [{"timing": "b"}], {"a": walk.motion}, {})
    assert pipeline.schedule_clip_keys([{"timing": "a", "cycles": 1},
                                        {"timing": [{"clip": "b", "weight": 1}, {"clip": "a", "weight": 1}]}]) == ["a", "b"]


def test_cycle_of_a_clip_without_one_says_why(walk):
    still = walk.motion.with_channels(walk.motion.channels[:1].repeat(40, axis=0))
    with pytest.raises(LocomotionError, match="not locomotion"):
        pipeline.run_cycle(still, {})
