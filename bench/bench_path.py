"""Path synthesis benchmark: 60 s of 30 fps walking along a 10-segment path with three timing sources.

    .venv/bin/python bench/bench_path.py [--seconds 60] [--plain]

Times `synthesize` (cycle preparation, time warp, pose blend, path placement, foot locking and
the report) after the clips are read; target under 2 s. Prints the report's figures as JSON.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from locomotion.io.bvh import read_bvh  # noqa: E402
from locomotion.path.sources import plain_cycles  # noqa: E402
from locomotion.path.synthesize import synthesize  # noqa: E402

DATA = ROOT.parent / "shared" / "data" / "bandai"
SOURCES = ("walk_normal_001", "walk_happy_001", "walk_tired_001")


def zigzag(length_legs: float, segments: int = 10) -> dict:
    """A polyline of `segments` legs, alternating 40 degrees left and right of the main direction."""
    step = length_legs / segments
    angles = np.radians(np.where(np.arange(segments) % 2 == 0, 40.0, -40.0))
    moves = np.stack([np.sin(angles), np.cos(angles)], axis=1) * step
    points = np.vstack([[0.0, 0.0], np.cumsum(moves, axis=0)])
    return {"points": points.tolist(), "units": "leg", "smooth": False}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--plain", action="store_true", help="plain loop cycles instead of the timing transfer")
    args = parser.parse_args()
    clips = {name: read_bvh(DATA / f"{name}.bvh") for name in SOURCES}
    input_motion = clips[SOURCES[0]]
    speed_legs_per_second = 1.62   # about the mean walking speed of the three sources
    path = zigzag(args.seconds * speed_legs_per_second)
    schedule = [{"timing": SOURCES[k % 3], "until": (k + 1) / 10} for k in range(10)]
    source = plain_cycles(clips) if args.plain else None
    started = time.perf_counter()
    motion, report = synthesize(input_motion, path, schedule, clips, cycle_source=source)
    elapsed = time.perf_counter() - started
    summary = {"seconds_of_motion": report["seconds"], "frames": report["frames"],
               "synthesize_seconds": round(elapsed, 3), "target_seconds": 2.0,
               "path_error": report["path_error"], "end_distance_strides": report["end_distance_strides"],
               "foot_skate": report["foot_skate"], "seam_jumps": report["seam_jumps"],
               "segments_used": sum(row["used"] for row in report["segments"])}
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
