"""Plot benchmark: every clip plot of a 10 s, 120 fps walk, as PNG and SVG; every report plot of a transfer.

    .venv/bin/python bench/bench_plots.py [--seconds 10] [--repeats 5]

Times `render_clip_plot` with the clip's analysis given (as the service has it; the analysis is timed
apart), after matplotlib is imported and one warm-up plot drawn; median of --repeats, wall and CPU
seconds (with the load average: on a busy machine wall time counts the wait for a core). Target: a
plot of a 10 s 120 fps clip under 0.3 s. The report plots (of a real Bandai transfer, which include
re-analysing clips for gait, curves, path and upper-body) are timed for information.
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from locomotion import pipeline, read_bvh  # noqa: E402
from locomotion.gait.analysis import analyse  # noqa: E402
from locomotion.plots import CLIP_KINDS, render_clip_plot, render_report_plot, report_kinds  # noqa: E402
from locomotion.samples.synth import PROFILES, synth_walk  # noqa: E402

DATA = ROOT.parent / "shared" / "data" / "bandai"
SIZE = (1200, 700)


def timed(call, repeats: int) -> dict:
    """Median wall and CPU seconds of `call`: on a shared machine the CPU time is the steadier figure."""
    wall, cpu = [], []
    for _ in range(repeats):
        started, started_cpu = time.perf_counter(), time.process_time()
        call()
        wall.append(time.perf_counter() - started)
        cpu.append(time.process_time() - started_cpu)
    return {"wall": round(statistics.median(wall), 4), "cpu": round(statistics.median(cpu), 4)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    period = PROFILES["basic"].cycle
    walk = synth_walk("basic", cycles=max(args.seconds / period - 0.5, 1.0), fps=120)
    motion = walk.motion
    started = time.perf_counter()
    result = analyse(motion)
    analysis_seconds = time.perf_counter() - started
    render_clip_plot(motion, result, "gait", "png", "warm-up", SIZE)
    clip = {f"{kind}.{fmt}": timed(lambda: render_clip_plot(motion, result, kind, fmt, "bench walk", SIZE),
                                   args.repeats)
            for kind in CLIP_KINDS for fmt in ("png", "svg")}
    summary = {"clip": {"seconds": round(motion.duration, 3), "fps": motion.fps, "frames": motion.frame_count,
                        "stances": len(result.keytimes.stances)},
               "analysis_seconds": round(analysis_seconds, 4), "clip_plot_seconds": clip,
               "slowest_clip_plot_seconds": {k: max(v[k] for v in clip.values()) for k in ("wall", "cpu")},
               "target_seconds": 0.3, "load_average": [round(v, 2) for v in os.getloadavg()]}
    if DATA.is_dir():
        clips = {"input": read_bvh(DATA / "walk_normal_001.bvh"), "source0": read_bvh(DATA / "walk_old_001.bvh")}
        clips["output"], report = pipeline.run_transfer(clips["input"], [(clips["source0"], 1.0)])
        summary["report_plot_seconds"] = {
            f"{kind}.png": timed(lambda: render_report_plot(report, clips, kind, "png", SIZE), max(args.repeats // 2, 1))
            for kind in report_kinds(report)}
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
