"""One-frame knee snaps eased (timing/snaps.py): a snap put into a synthetic walk's swing is smoothed away, and
frames where the foot is down keep their pose."""
from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.spatial.transform import Rotation

from locomotion.core.ops import with_rotations
from locomotion.gait.analysis import analyse
from locomotion.gait.contact import contact_mask
from locomotion.gait.joints import find_hinges, signed_bend
from locomotion.gait.rig import foot_positions
from locomotion.samples.synth import synth_walk
from locomotion.timing.retime import retime
from locomotion.timing.snaps import ease_snaps


def test_a_knee_snapping_in_the_swing_is_eased_and_planted_frames_keep_their_pose():
    walk = analyse(synth_walk("basic", cycles=4, fps=30, noise=0.0).motion)
    same = retime(walk.cycle, walk.rig, walk.body, [(walk.cycle, walk.rig, walk.body, 1.0)])
    motion = same.motion
    knee = next(h for h in find_hinges(walk.cycle.motion, walk.rig) if h.name == "left_knee")
    ankle, toe = foot_positions(motion, same.cycle.pose, walk.rig, "left")
    planted = contact_mask(ankle, toe, walk.body, motion.fps)
    swing = int(np.flatnonzero(~planted)[len(np.flatnonzero(~planted)) // 2])
    rotations = np.array(motion.rotations)
    rotations[swing, knee.joint] = (Rotation.from_quat(rotations[swing, knee.joint])
                                    * Rotation.from_rotvec(np.radians(15.0) * knee.axis)).as_quat()
    snapped_motion = with_rotations(motion, [knee.joint], rotations)
    snapped = replace(same, motion=snapped_motion, cycle=replace(same.cycle, motion=snapped_motion))
    eased, report = ease_snaps(snapped, walk, [(walk, 1.0)])
    assert report["frames"] > 0

    def acceleration(m):
        bend = signed_bend(np.array(m.rotations), np.array(m.translations), knee)
        return np.abs(np.roll(bend, -1) - 2 * bend + np.roll(bend, 1)).max() * m.fps ** 2

    assert acceleration(eased.motion) < 0.6 * acceleration(snapped_motion)
    down = np.flatnonzero(planted)
    np.testing.assert_allclose(np.array(eased.motion.rotations)[down], np.array(snapped_motion.rotations)[down],
                               atol=1e-9)
    untouched, none = ease_snaps(same, walk, [(walk, 1.0)])
    assert none["frames"] == 0 and untouched is same
