"""Key-time accuracy on synthetic walks with known ground truth, and analysis speed.

Run: .venv/bin/python bench/bench_keytimes.py
For every profile at 30, 60 and 120 fps with capture-like noise (0.5% of leg length), it
matches detected stances to true ones and reports SS/ES/MS errors in frames, the share of
stances within the issue's tolerance, missed and invented stances; then it times the
analysis (key times + loop cycle) of a 10-second 120 fps clip.
"""
from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from locomotion.keytimes import detect_keytimes  # noqa: E402
from locomotion.pipeline import analyse  # noqa: E402
from locomotion.synth import PROFILES, synth_walk  # noqa: E402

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


def analysis_speed(repeats: int = 7) -> float:
    walk = synth_walk("basic", cycles=10 / PROFILES["basic"].cycle, fps=120, noise=0.005)
    motion = walk.motion
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        analyse(motion)
        times.append(time.perf_counter() - start)
    print(f"analysis of {motion.frame_count} frames ({motion.duration:.1f} s at 120 fps, "
          f"{motion.skeleton.joint_count} joints): median {np.median(times) * 1e3:.1f} ms")
    return float(np.median(times))


if __name__ == "__main__":
    for fps, row in accuracy().items():
        edge, mid = TOLERANCE[fps]
        print(f"{fps:>3} fps: {row['stances']} stances, missed {row['missed']}, invented {row['invented']}; "
              f"SS within {edge}: {row['ss_within']:.0%} (max {row['ss_max']}), ES within {edge}: "
              f"{row['es_within']:.0%} (max {row['es_max']}), MS within {mid}: {row['ms_within']:.0%} "
              f"(max {row['ms_max']}); FF mean err {row['ff_mean']:.1f}, HO mean err {row['ho_mean']:.1f}")
    analysis_speed()
