"""The pelvis's rhythm (timing/pelvis.py) on synthetic walks whose pelvis is known: its speed profile, bob and
sway take the source's timing, the feet keep their ground."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from locomotion.gait.analysis import analyse
from locomotion.gait.cycle import repeat
from locomotion.quality.skate import foot_skate
from locomotion.samples.synth import synth_walk
from locomotion.timing.pelvis import pelvis_rhythm
from locomotion.timing.retime import retime
from locomotion.timing.transfer import transfer


def _with_late_bob(analysis, frames: int):
    """The analysis with its loop cycle's pelvis height played `frames` later (the root's vertical channel
    delayed cyclically), its key times kept: a source whose bob comes later against the same contacts."""
    cycle = analysis.cycle
    skeleton = cycle.motion.skeleton
    column = skeleton.channel_starts[cycle.root_joint] + list(skeleton.channels[cycle.root_joint]).index("Yposition")
    channels = np.array(cycle.motion.channels)
    channels[:, column] = np.roll(channels[:, column], frames)
    return replace(analysis, cycle=replace(cycle, motion=cycle.motion.with_channels(channels)))


def test_a_sources_later_bob_is_taken_and_nothing_else_moves():
    walk = analyse(synth_walk("basic", cycles=4, fps=30, noise=0.0).motion)
    same = retime(walk.cycle, walk.rig, walk.body, [(walk.cycle, walk.rig, walk.body, 1.0)])
    moved, report = pelvis_rhythm(same, walk, [(_with_late_bob(walk, 3), 1.0)])
    assert report["bob"]["shift_frames"] == pytest.approx(3.0, abs=0.25), report
    assert abs(report["sway"]["shift_frames"]) <= 0.25, report
    assert report["progress"]["largest_shift"] <= 0.005, report
    # The output's pelvis height is the input's, 3 frames later; its feet stay where they were.
    rig = walk.rig
    before, after = same.cycle.pose.positions, moved.cycle.pose.positions
    height = walk.body.height
    np.testing.assert_allclose(height(after[:, rig["pelvis"]]), np.roll(height(before[:, rig["pelvis"]]), 3),
                               atol=0.002 * walk.body.leg_length)
    for side in ("left", "right"):
        ankle = rig[f"{side}_ankle"]
        assert np.abs(after[:, ankle] - before[:, ankle]).max() <= 0.002 * walk.body.leg_length
    _, own = pelvis_rhythm(same, walk, [(walk, 1.0)])
    assert abs(own["bob"]["shift_frames"]) <= 0.05 and own["progress"]["largest_shift"] <= 0.005, own


def test_the_pelvis_keeps_the_sources_even_speed_where_the_warp_would_surge():
    # Synthetic pelvises travel at an even speed; re-timed by a walk of other phase shares, the warp plays the
    # input's path fast in some phases and slow in others, unless the pelvis takes the source's profile.
    walk = synth_walk("basic", cycles=4, fps=30, noise=0.0).motion
    source = synth_walk("tired", cycles=4, fps=30, noise=0.0).motion
    output, report = transfer(walk, [(source, 1.0)], cycles=3)
    _, warped = transfer(walk, [(source, 1.0)], pelvis=False)
    theirs = report["quality"]["sources"][0]["pelvis_speed"]["variation"]
    plain = warped["quality"]["output"]["pelvis_speed"]["variation"]
    mine = report["quality"]["output"]["pelvis_speed"]["variation"]
    assert plain > theirs + 0.1
    assert mine <= theirs + 0.05, (mine, theirs, plain)
    a = analyse(walk)
    assert foot_skate(output, a.rig, a.body) <= 1.1 * foot_skate(repeat(a.cycle, 3), a.rig, a.body) + 0.01
    assert report["pelvis"] is not None and warped["pelvis"] is None


def test_the_papers_method_and_phase_edits_leave_the_pelvis_on_the_warp():
    walk = synth_walk("basic", cycles=4, fps=30, noise=0.0).motion
    source = synth_walk("tired", cycles=4, fps=30, noise=0.0).motion
    for options in ({"method": "ratio"}, {"method": "arclength"}, {"stretch": {"MS-ES": 1.3}}):
        _, report = transfer(walk, [(source, 1.0)], **options)
        assert report["pelvis"] is None, options

