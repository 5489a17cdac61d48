"""Temporal transfer benchmark and all-pairs run over the shared walks.

    .venv/bin/python bench/bench_transfer.py [--repeats 5] [--skip-pairs]

1. Speed (target < 200 ms on one core): both analyses (rig, body, key times, loop cycle), global
   and upper-body transfer and writing BVH text, for two 10-second 120 fps clips: a synthetic pair
   and a pair of shared clips resampled to 120 fps (cut or looped to 10 s). Best and median of
   several runs, without and with measuring the output (the report's output key times and quality
   block; measure=True is what the CLI and the service's jobs run), wall clock and CPU time (on a
   shared machine the wall clock also counts other jobs' work), with the load average.
2. All ordered pairs of shared walks: failures (with their messages), time per pair, key-time
   errors on the output (frames at 30 fps, against Eq. (1)'s targets), foot skate of the output
   over the input cycle's, how many pairs dropped key times (one cycle lacks them) and how many
   order some key times differently (those meet halfway: timing.match_keytimes).
"""
from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")   # one core, as the target says

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from itertools import permutations  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from locomotion.io.bvh import read_bvh, write_bvh  # noqa: E402
from locomotion.gait.cycle import repeat  # noqa: E402
from locomotion.quality.skate import foot_skate  # noqa: E402
from locomotion.core.ops import resample, sample  # noqa: E402
from locomotion.samples.synth import synth_walk  # noqa: E402
from locomotion.errors import LocomotionError  # noqa: E402
from locomotion.gait.analysis import analyse  # noqa: E402
from locomotion.timing.transfer import transfer  # noqa: E402

DATA = ROOT.parent / "shared" / "data" / "bandai"


def ten_seconds(motion, fps=120.0):
    """The clip at `fps`, cut to (or looped up to) 10 s."""
    motion = resample(motion, fps)
    frames = int(round(10 * fps))
    if motion.frame_count >= frames:
        return motion.with_channels(motion.channels[:frames])
    # Ping-pong would reverse the walk; repeat the clip instead (a seam is fine for timing).
    index = np.arange(frames) % motion.frame_count
    return sample(motion, index.astype(float))


def time_pair(a, b, repeats: int, measure: bool) -> tuple[list[float], list[float]]:
    """Wall-clock and CPU seconds of `repeats` transfers (after one warm-up run)."""
    transfer(a, [(b, 1.0)], measure=measure)
    times, cpu = [], []
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        output, _ = transfer(a, [(b, 1.0)], measure=measure)
        write_bvh(output)
        times.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    return times, cpu


def time_analysed_pair(a, b, repeats: int, measure: bool) -> tuple[list[float], list[float]]:
    """As time_pair, on the two clips' Analyses made once before (what a preview slider or a job on
    clips analysed at upload does): the transfer alone, without writing the BVH."""
    a, b = analyse(a, require_cycle=True), analyse(b, require_cycle=True)
    transfer(a, [(b, 1.0)], measure=measure)
    times, cpu = [], []
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        transfer(a, [(b, 1.0)], measure=measure)
        times.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    return times, cpu


def speed(repeats: int) -> None:
    pairs = {"synthetic basic <- tired (120 fps, 10 s)": (
        synth_walk("basic", cycles=10 / 1.15, fps=120).motion, synth_walk("tired", cycles=10 / 1.45, fps=120).motion)}
    if DATA.is_dir():
        pairs["shared not-confident <- sad (resampled to 120 fps, 10 s)"] = (
            ten_seconds(read_bvh(DATA / "walk_not-confident_001.bvh")), ten_seconds(read_bvh(DATA / "walk_sad_001.bvh")))
    for label, (a, b) in pairs.items():
        a = a.with_channels(a.channels[:1200])
        b = b.with_channels(b.channels[:1200])
        for measure in (False, True):
            times, cpu = (np.array(values) * 1000 for values in time_pair(a, b, repeats, measure))
            print(f"{label}: {a.frame_count} + {b.frame_count} frames, measure={measure}: "
                  f"best {times.min():.0f} ms, median {np.median(times):.0f} ms "
                  f"({'meets' if np.median(times) < 200 else 'misses'} the 200 ms target); "
                  f"CPU best {cpu.min():.0f} ms, median {np.median(cpu):.0f} ms; load average {os.getloadavg()[0]:.1f}")
        for measure in (False, True):
            times, cpu = (np.array(values) * 1000 for values in time_analysed_pair(a, b, repeats, measure))
            print(f"{label}: given both Analyses, measure={measure}: best {times.min():.0f} ms, median "
                  f"{np.median(times):.0f} ms ({'meets' if np.median(times) < 30 else 'misses'} the 30 ms "
                  f"preview target); CPU best {cpu.min():.0f} ms, median {np.median(cpu):.0f} ms; "
                  f"load average {os.getloadavg()[0]:.1f}")


def all_pairs() -> None:
    if not DATA.is_dir():
        print(f"no shared clips at {DATA}: skipping the all-pairs run")
        return
    walks = {p.name[:-8]: read_bvh(p) for p in sorted(DATA.glob("walk*.bvh"))}
    inputs = {}
    for name, motion in walks.items():
        try:
            inputs[name] = analyse(motion, require_cycle=True, what=name)
        except LocomotionError as error:
            print(f"cannot analyse {name}: {error}")
    failures, times, errors, skate_ratios, dropped, corrections, warp_errors = [], [], [], [], 0, [], []
    reordered = 0
    unmeasured = []
    for a, b in permutations(walks, 2):
        start = time.perf_counter()
        try:
            output, report = transfer(walks[a], [(walks[b], 1.0)], cycles=3)
        except LocomotionError as error:
            failures.append((a, b, str(error)))
            continue
        times.append(time.perf_counter() - start)
        if report["output_keytime_errors"] is None:
            unmeasured.append((a, b))   # key-time detection failed on the output (the report says so)
        errors.extend(e for e in report["output_keytime_errors"] or [] if e is not None)
        warp_errors.extend(e for e in report["global_keytime_errors"] or [] if e is not None)
        dropped += len(report["dropped_keytimes"]) > 0
        reordered += len(report["reordered_keytimes"]) > 0
        corrections.append(report["foot_lock"]["largest_correction"])
        analysis = inputs[a]
        reference = foot_skate(repeat(analysis.cycle, 3), analysis.rig, analysis.body)
        skate_ratios.append(foot_skate(output, analysis.rig, analysis.body) / max(reference, 1e-9))
    pairs = len(times) + len(failures)
    errors = np.abs(np.array(errors))
    skate = np.array(skate_ratios)
    print(f"all pairs of {len(walks)} shared walks: {pairs} pairs, {len(failures)} failed, "
          f"mean {np.mean(times) * 1000:.0f} ms per pair (with measuring, 3 cycles)")
    for a, b, message in failures[:6]:
        print(f"  failed {a} <- {b}: {message}")
    if len(failures) > 6:
        print(f"  ... {len(failures) - 6} more failures")
    if unmeasured:
        print(f"  {len(unmeasured)} pairs without output key times (detection failed on the output): "
              + ", ".join(f"{a} <- {b}" for a, b in unmeasured[:6]) + (" ..." if len(unmeasured) > 6 else ""))
    print(f"  output key times (final output) vs Eq. (1): {len(errors)} key times, within 1 frame {np.mean(errors <= 1.0001):.1%}, "
          f"within 2 frames {np.mean(errors <= 2.0001):.1%}, max {errors.max():.1f}")
    warp_errors = np.abs(np.array(warp_errors))
    print(f"  same before the foot lock (the time warp alone): within 1 frame {np.mean(warp_errors <= 1.0001):.1%}, "
          f"within 2 frames {np.mean(warp_errors <= 2.0001):.1%}, max {warp_errors.max():.1f}")
    print(f"  foot skate output / input cycle: median {np.median(skate):.3f}, max {skate.max():.3f}, "
          f"pairs above 1.10: {int(np.sum(skate > 1.10))}")
    print(f"  foot lock, largest ankle correction per pair (leg lengths): median {np.median(corrections):.3f}, "
          f"max {np.max(corrections):.3f}")
    print(f"  pairs that dropped key times (one cycle lacks them): {dropped}; pairs whose key-time orders differ "
          f"(those key times meet halfway): {reordered}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--skip-pairs", action="store_true")
    args = parser.parse_args()
    speed(args.repeats)
    if not args.skip_pairs:
        all_pairs()


if __name__ == "__main__":
    main()
