"""Cycle sources: what loop cycles walk each segment of a schedule.

A cycle source is called with a Segment and returns its SegmentCycles: weighted loop cycles
(their stances relative to the cycle start) and, when the cycle is the input's re-timed by the
segment's timing, the quality block that judges it. `retimed_cycles` (the default) re-times the
input's cycle by each segment's timing; `plain_cycles` walks the timing clips' own cycles.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from locomotion.core.kinematics import global_pose
from locomotion.core.skeleton import Motion
from locomotion.errors import CycleError, PathError
from locomotion.gait.analysis import analyse
from locomotion.gait.cycle import Cycle
from locomotion.gait.loop import build_cycle
from locomotion.gait.keytimes import Stance, detect_keytimes
from locomotion.gait.rig import find_rig, measure_body
from locomotion.path.schedule import Segment
from locomotion.quality.report import quality_of_transfer
from locomotion.timing.retime import retime
from locomotion.timing.upper_body import upper_body


@dataclass(frozen=True)
class SegmentCycles:
    """One segment's loop cycles with their weights (summing to 1), and the quality block of the re-timed cycle
    (None when the cycles are the clips' own: nothing re-timed to judge). Segments of the same timing get the
    same cycle objects and the same quality block."""

    cycles: tuple[tuple[Cycle, float], ...]
    quality: dict | None = None


# A cycle source turns a segment into its weighted loop cycles (their stances relative to the cycle start).
CycleSource = Callable[[Segment], SegmentCycles]


def plain_cycles(timing_clips: dict[str, Motion], input_motion: Motion | None = None) -> CycleSource:
    """Each timing clip's own (un-retimed) loop cycle; a blend becomes a weighted mixture of cycles.

    The clips' poses are walked, so they must share the skeleton layout (of `input_motion`, if given).
    """
    reference = input_motion if input_motion is not None else next(iter(timing_clips.values()), None)
    for name, clip in timing_clips.items():
        if reference is not None and not clip.skeleton.same_layout(reference.skeleton):
            raise PathError(f"timing clip {name!r} has a different skeleton layout from the input: plain cycles "
                             f"walk the clips' own poses, so they must share one skeleton")
    cache: dict[str, Cycle] = {}

    def source(segment: Segment) -> SegmentCycles:
        out = []
        for clip, weight in segment.timing:
            if clip not in cache:
                motion = timing_clips[clip]
                rig = find_rig(motion.skeleton)
                pose = global_pose(motion)
                body = measure_body(motion, rig, pose)
                keytimes = detect_keytimes(motion, rig, body, pose=pose)
                cache[clip] = build_cycle(motion, keytimes, rig, body, pose=pose)
            out.append((cache[clip], weight))
        return SegmentCycles(tuple(out))

    return source


def retimed_cycles(input_motion: Motion, timing_clips: dict[str, Motion], method: str = "ratio",
                   mirror_half: bool = False, succession: str = "natural") -> CycleSource:
    """The input's loop cycle re-timed by each segment's timing: global transfer (transfer.retime, Eq. 1 by
    default) and the upper-body succession of its sources (transfer.upper_body, `succession` by name), with
    the quality block that judges it. The legs are left as the global transfer has them: the path locks them."""
    target = analyse(input_motion, mirror_half=mirror_half, require_cycle=True, what="input")
    analyses: dict[str, object] = {}
    cache: dict[tuple, SegmentCycles] = {}

    def analysed(clip: str):
        if clip not in analyses:
            try:
                analyses[clip] = analyse(timing_clips[clip], foot=target.cycle.foot, mirror_half=mirror_half,
                                         require_cycle=True, what=f"timing {clip!r}")
            except CycleError:
                analyses[clip] = analyse(timing_clips[clip], mirror_half=mirror_half, require_cycle=True,
                                         what=f"timing {clip!r}")
        return analyses[clip]

    def source(segment: Segment) -> SegmentCycles:
        key = (segment.timing, tuple(sorted((segment.stretch or {}).items())))
        if key not in cache:
            weighted = [(analysed(c), w) for c, w in segment.timing]
            sources = [(a.cycle, a.rig, a.body, w) for a, w in weighted]
            result = retime(target.cycle, target.rig, target.body, sources, method=method,
                            stretch=segment.stretch, fps=input_motion.fps)
            # The upper body takes the segment's succession too (legs untouched: the path locks them).
            upper = upper_body(result, target, weighted, method=succession)
            result = replace(result, motion=upper.motion, cycle=upper.cycle)
            quality = quality_of_transfer(target, [a for a, _ in weighted], upper.cycle, result.phase_factors(),
                                          list(result.warnings))
            # Stances of the input cycle, carried through the time warp onto the re-timed frames.
            out_times = np.arange(result.warp.size, dtype=float)
            n_in = target.cycle.frames

            def to_out(frame: int) -> int:
                wraps, inside = divmod(frame, n_in)
                return int(round(np.interp(inside, result.warp, out_times))) + wraps * (result.warp.size - 1)

            stances = [Stance(s.foot, *(to_out(getattr(s, f)) for f in ("ss", "ff", "ms", "ho", "es")), s.strike)
                       for s in target.cycle.stances]
            c = result.cycle
            cycle = Cycle(c.motion, c.foot, c.start, c.end, c.keytimes, c.transform, c.root_joint,
                          c.stance_index, c.dtw_cost, stances)
            cache[key] = SegmentCycles(((cycle, 1.0),), quality)
        return cache[key]

    return source
