"""Key-time accuracy on synthetic walks with known ground truth, and analysis speed.

Run: .venv/bin/python bench/bench_keytimes.py
For every profile at 30, 60 and 120 fps with capture-like noise (0.5% of leg length), it
matches detected stances to true ones and reports SS/ES/MS errors in frames, the share of
stances within the issue's tolerance, missed and invented stances; then it times the
analysis (key times + loop cycle: `locomotion.pipeline.analyse`) of 10-second 120 fps clips with
31 joints (the issue's target: under 100 ms on one core): a synthetic walk and a shared walk
resampled to 120 fps and looped to 10 s, each with 9 zero-motion finger/jaw joints added.
"""
from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")   # one core, as the target says

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from locomotion.io.bvh import read_bvh  # noqa: E402
from locomotion.gait.keytimes import detect_keytimes  # noqa: E402
from locomotion.core.ops import resample, sample  # noqa: E402
from locomotion.pipeline import analyse  # noqa: E402
from locomotion.core.skeleton import Motion, Skeleton  # noqa: E402
from locomotion.samples.synth import PROFILES, synth_walk  # noqa: E402

DATA = Path(__file__).resolve().parents[2] / "shared" / "data" / "bandai"
# Extra joints that carry no motion, as capture skeletons with fingers have: (name, parent name).
EXTRA_JOINTS = ([(f"{finger}1_{side}", f"Hand_{side}") for side in "LR" for finger in ("Thumb", "Index", "Middle", "Ring")]
                + [("Jaw", "Head")])

TOLERANCE = {30: (1, 2), 60: (1, 3), 120: (2, 4)}  # (SS/ES, MS) frames


def match(detected, truth):
    """Pairs (true, detected) by foot and nearest SS; plus missed and invented counts."""
    pairs, used = [], set()
    for t in truth:
        options = [(abs(d.ss - t.ss), k) for k, d in enumerate(detected) if d.foot == t.foot and k not in used]
        if options:
            gap, k = min(options)
            if gap <= max(3, 0.25 * (t.es - t.ss)):
                used.add(k)
                pairs.append((t, detected[k]))
    missed = len(truth) - len(pairs)
    invented = len(detected) - len(used)
    return pairs, missed, invented


def accuracy(fps_list=(30, 60, 120), noise=0.005, seeds=(0, 1)) -> dict:
    rows = {}
    for fps in fps_list:
        errors = {"ss": [], "es": [], "ms": [], "ff": [], "ho": []}
        missed = invented = 0
        for name in PROFILES:
            for seed in seeds:
                walk = synth_walk(name, cycles=4, fps=fps, noise=noise, seed=seed)
                found = detect_keytimes(walk.motion).stances
                pairs, m, i = match(found, walk.stances)
                missed += m
                invented += i
                for t, d in pairs:
                    for key in errors:
                        errors[key].append(abs(getattr(d, key) - getattr(t, key)))
        edge, mid = TOLERANCE[fps]
        ss, es, ms = (np.array(errors[k]) for k in ("ss", "es", "ms"))
        rows[fps] = {"stances": len(ss), "missed": missed, "invented": invented,
                     "ss_within": float(np.mean(ss <= edge)), "es_within": float(np.mean(es <= edge)),
                     "ms_within": float(np.mean(ms <= mid)),
                     "ss_max": int(ss.max()), "es_max": int(es.max()), "ms_max": int(ms.max()),
                     "ff_mean": float(np.mean(errors["ff"])), "ho_mean": float(np.mean(errors["ho"]))}
    return rows


def with_extra_joints(motion: Motion, extra=EXTRA_JOINTS) -> Motion:
    """The motion with zero-motion child joints (3 rotation channels each) inserted after their parents."""
    sk = motion.skeleton
    children: dict[int, list[str]] = {}
    for name, parent in extra:
        children.setdefault(sk.index(parent), []).append(name)
    # Depth-first order: a new child goes right after its parent's whole subtree.
    subtree_end = list(range(sk.joint_count))
    for j in reversed(range(sk.joint_count)):
        if sk.parents[j] >= 0:
            subtree_end[sk.parents[j]] = max(subtree_end[sk.parents[j]], subtree_end[j])
    names, parents, offsets, channels, columns = [], [], [], [], []
    old_to_new: dict[int, int] = {}
    pending: dict[int, list[tuple[str, int]]] = {}
    for j in range(sk.joint_count):
        old_to_new[j] = len(names)
        names.append(sk.names[j])
        parents.append(old_to_new[int(sk.parents[j])] if sk.parents[j] >= 0 else -1)
        offsets.append(sk.offsets[j])
        channels.append(sk.channels[j])
        start, stop = sk.channel_starts[j], sk.channel_starts[j + 1]
        columns.extend(range(start, stop))
        if j in children:
            pending.setdefault(subtree_end[j], []).extend((name, j) for name in children[j])
        for name, parent in pending.pop(j, []):
            names.append(name)
            parents.append(old_to_new[parent])
            offsets.append(np.array([1.0, 0.0, 0.0]))
            channels.append(("Zrotation", "Xrotation", "Yrotation"))
            columns.extend([-1, -1, -1])
    end_sites = tuple((old_to_new[j], offset) for j, offset in sk.end_sites)
    skeleton = Skeleton(tuple(names), np.array(parents), np.array(offsets), tuple(channels), end_sites)
    source = np.asarray(columns)
    values = np.where(source >= 0, motion.channels[:, np.maximum(source, 0)], 0.0)
    return Motion(skeleton, motion.frame_time, values, name=motion.name, meta=dict(motion.meta))


def ten_seconds(motion: Motion, fps: float = 120.0) -> Motion:
    """The clip at `fps`, cut to (or looped up to) 10 s."""
    motion = resample(motion, fps)
    frames = int(round(10 * fps))
    if motion.frame_count >= frames:
        return motion.with_channels(motion.channels[:frames])
    return sample(motion, (np.arange(frames) % motion.frame_count).astype(float))


def speed_clips() -> dict[str, Motion]:
    """10-second 120 fps clips with 31 joints: synthetic, and (when the data is there) a shared walk."""
    walk = synth_walk("basic", cycles=10.5 / PROFILES["basic"].cycle, fps=120, noise=0.005).motion
    clips = {"synthetic basic": with_extra_joints(walk.with_channels(walk.channels[:1200]))}
    if DATA.is_dir():
        clips["shared not-confident (looped)"] = with_extra_joints(
            ten_seconds(read_bvh(DATA / "walk_not-confident_001.bvh")))
    return clips


def analysis_speed(repeats: int = 9) -> dict[str, float]:
    medians = {}
    for label, motion in speed_clips().items():
        analyse(motion)   # warm-up: imports, caches
        times, cpu = [], []
        for _ in range(repeats):
            start, start_cpu = time.perf_counter(), time.process_time()
            analyse(motion)
            times.append(time.perf_counter() - start)
            cpu.append(time.process_time() - start_cpu)
        medians[label] = float(np.median(times))
        # CPU time as well: on a machine shared with other jobs the wall clock also counts their work.
        print(f"analysis of {label}: {motion.frame_count} frames ({motion.duration:.1f} s at {motion.fps:.0f} fps, "
              f"{motion.skeleton.joint_count} joints): median {medians[label] * 1e3:.1f} ms, best "
              f"{min(times) * 1e3:.1f} ms of {repeats} ({'meets' if medians[label] < 0.1 else 'misses'} the 100 ms target); "
              f"CPU median {np.median(cpu) * 1e3:.1f} ms")
    return medians


if __name__ == "__main__":
    for fps, row in accuracy().items():
        edge, mid = TOLERANCE[fps]
        print(f"{fps:>3} fps: {row['stances']} stances, missed {row['missed']}, invented {row['invented']}; "
              f"SS within {edge}: {row['ss_within']:.0%} (max {row['ss_max']}), ES within {edge}: "
              f"{row['es_within']:.0%} (max {row['es_max']}), MS within {mid}: {row['ms_within']:.0%} "
              f"(max {row['ms_max']}); FF mean err {row['ff_mean']:.1f}, HO mean err {row['ho_mean']:.1f}")
    analysis_speed()
