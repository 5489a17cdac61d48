"""A transfer's output loop cycle laid end to end three times, so that every stance in the middle copy
is complete and the detector finds its key times (a single cycle cuts its stances at both ends)."""
from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from locomotion.core.skeleton import Motion
from locomotion.errors import PlotError
from locomotion.gait.cycle import Cycle, GroundTransform, repeat

COPIES = 3


def looped_output(report: dict, output: Motion) -> tuple[Motion, tuple[int, int] | None]:
    """(motion to analyse, the frames of the middle copy) for a transfer report's output; the output
    itself and None when the report does not say how the cycle continues."""
    loop = report.get("loop_transform")
    frames = report.get("output_frames")
    if not isinstance(loop, dict) or not frames or int(frames) > output.frame_count:
        return output, None
    frames = int(frames)
    try:
        root = output.skeleton.index(loop["root_joint"])
        transform = GroundTransform(Rotation.from_rotvec(np.asarray(loop["rotation_vector"], dtype=float)),
                                    np.asarray(loop["pivot"], dtype=float), np.asarray(loop["shift"], dtype=float))
    except (KeyError, TypeError, ValueError) as error:
        raise PlotError(f"the report's loop_transform does not fit the output clip: {error}") from None
    cycle_motion = output if frames == output.frame_count else output.with_channels(output.channels[:frames])
    cycle = Cycle(cycle_motion, "left", 0, frames, [], transform, root, 0)
    tripled = repeat(cycle, COPIES)
    return Motion(tripled.skeleton, tripled.frame_time, tripled.channels, name=output.name), (frames, 2 * frames)
