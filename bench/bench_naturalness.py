"""Naturalness and style benchmark (issue 9) over all ordered pairs of the shared walk styles.

    .venv/bin/python bench/bench_naturalness.py [--methods natural paper] [--json out.json] [--limit N]

For every ordered pair (input, timing source) of the 15 shared Bandai-Namco walks, and for
pairs of synthetic walks, the transfer output (3 cycles) is judged against the input's and
the source's own loop cycles (each repeated 3 times) with bench/naturalness_measures.py,
a measurement of its own (forward kinematics, roles, contact rule):
- pop: the output's largest frame change over its median <= 1.5x the larger of input's and source's;
- arms: where input and source both have arm-leg correlation >= 0.7, the output's >= 0.7;
- head: the output's head-orientation range <= the larger of input's and source's + 3 degrees;
- hinges: no elbow or knee bent backwards (more frames than input or source show);
- style carried: the output's timing features (each foot's stance share, double-support share,
  pelvis-speed CV, each wrist's lag behind the opposite ankle; no cadence), standardised by
  their spread over all real cycles, are closer to the source's than to the input's.
Methods: "natural" = the defaults (the source's phase shares, the paced warp, succession
natural); "paper" = the paper's equations read literally (Eq. 1 phase ratios, argmax peak
shifts, δ scaling, piecewise-linear warp); "natural-ratio" takes Eq. (1) for the phase lengths,
"-unpaced" the smooth warp without pacing, "natural-arclength" the arc-length baseline. For real pairs it also lists foot skate over the input cycle's and the
time warp's key-time errors against its targets (frames at 30 fps). About 2 minutes per method.
"""
from __future__ import annotations

import os

for _name in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from itertools import permutations  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from naturalness_measures import FEATURES, hinge_reversals, measure  # noqa: E402

from locomotion.io.bvh import read_bvh  # noqa: E402
from locomotion.gait.cycle import repeat  # noqa: E402
from locomotion.quality.skate import foot_skate  # noqa: E402
from locomotion.samples.synth import synth_walk  # noqa: E402
from locomotion.errors import CycleError, LocomotionError
from locomotion.gait.analysis import analyse  # noqa: E402
from locomotion.timing.transfer import transfer  # noqa: E402

DATA = ROOT.parent / "shared" / "data" / "bandai"
METHODS = {"natural": {"succession": "natural", "warp": "paced", "method": "rhythm"},
           "natural-one-warp": {"succession": "natural", "warp": "paced", "method": "rhythm", "leg_timing": False},
           "natural-shares": {"succession": "natural", "warp": "paced", "method": "shares"},
           "natural-ratio": {"succession": "natural", "warp": "paced", "method": "ratio"},
           "natural-unpaced": {"succession": "natural", "warp": "smooth", "method": "shares"},
           "natural-ratio-unpaced": {"succession": "natural", "warp": "smooth", "method": "ratio"},
           "natural-arclength": {"succession": "natural", "method": "arclength"},
           "paper": {"succession": "paper", "warp": "linear", "method": "ratio"}}
SYNTHETIC = ("basic", "female", "bouncy", "confident", "sneaky", "energetic", "tired")
COPIES = 3


def wrapped(difference: np.ndarray) -> np.ndarray:
    """Feature differences with the lag entries (cycle fractions) wrapped into [-0.5, 0.5)."""
    out = np.array(difference, dtype=float)
    out[4:] = (out[4:] + 0.5) % 1.0 - 0.5
    return out


def load_clips() -> dict:
    clips = {}
    if DATA.is_dir():
        clips.update({p.name[:-8]: read_bvh(p) for p in sorted(DATA.glob("walk_*.bvh"))})
    for name in SYNTHETIC:
        clips[f"synth_{name}"] = synth_walk(name, cycles=4, fps=30, noise=0.0).motion
    return clips


def judge(pair, out_m, in_m, src_m, axes) -> dict:
    a_in, a_src, a_out = in_m.arm_leg, src_m.arm_leg, out_m.arm_leg
    arms_checked = [s for s in ("left", "right") if a_in[s] >= 0.7 and a_src[s] >= 0.7]
    hinge_out = hinge_reversals(out_m, axes)
    hinge_allowed = max(hinge_reversals(in_m, axes)[0], hinge_reversals(src_m, src_m.hinge_axes)[0])
    return {"pop": out_m.pop <= 1.5 * max(in_m.pop, src_m.pop),
            "arms": all(a_out[s] >= 0.7 for s in arms_checked),
            "head": out_m.head_range <= max(in_m.head_range, src_m.head_range) + 3.0,
            "hinge": hinge_out[0] <= hinge_allowed,
            "pop_ratio": out_m.pop / max(in_m.pop, src_m.pop), "arm_leg": a_out,
            "arms_checked": arms_checked, "head_excess": out_m.head_range - max(in_m.head_range, src_m.head_range),
            "hinge_frames": hinge_out[0], "hinge_worst_deg": hinge_out[1],
            "reach_ratio": out_m.reach / max(in_m.reach, src_m.reach), "step_ratio": out_m.step / max(in_m.step, src_m.step)}


def run(methods: list[str], limit: int | None, json_path: str | None) -> None:
    clips = load_clips()
    real = [k for k in clips if not k.startswith("synth_")]
    synth = [k for k in clips if k.startswith("synth_")]
    start = time.perf_counter()
    analyses, measured, as_source = {}, {}, {}
    for name, motion in clips.items():
        analyses[name] = analyse(motion, require_cycle=True, what=name)
        measured[name] = measure(repeat(analyses[name].cycle, COPIES), COPIES)

    def source_measures(name: str, foot: str):
        """The source judged on the loop cycle the transfer takes from it (on the input's cycle foot if it can)."""
        if (name, foot) not in as_source:
            try:
                cycle = analyse(analyses[name], foot=foot, require_cycle=True, what=name).cycle
            except CycleError:
                cycle = analyses[name].cycle
            as_source[name, foot] = measure(repeat(cycle, COPIES), COPIES)
        return as_source[name, foot]

    spread = np.std([measured[k].features for k in real or synth], axis=0)
    spread = np.where(spread > 1e-9, spread, 1.0)
    print(f"analysed and measured {len(clips)} clips in {time.perf_counter() - start:.1f} s; feature spread over "
          f"{len(real or synth)} real cycles: " + ", ".join(f"{f} {s:.3f}" for f, s in zip(FEATURES, spread)))
    groups = {"real": list(permutations(real, 2)), "synthetic": list(permutations(synth, 2))}
    if limit:
        groups = {k: v[:limit] for k, v in groups.items()}
    rows = []
    for method in methods:
        for group, pairs in groups.items():
            results, skate, key_errors, failures = [], [], [], []
            t0 = time.perf_counter()
            for a, b in pairs:
                try:
                    output, report = transfer(analyses[a], [(analyses[b], 1.0)], cycles=COPIES, **METHODS[method])
                except LocomotionError as error:
                    failures.append((a, b, str(error)))
                    continue
                out_m = measure(output, COPIES)
                src_m = source_measures(b, analyses[a].cycle.foot)
                row = judge((a, b), out_m, measured[a], src_m, measured[a].hinge_axes)
                d_src = np.linalg.norm(wrapped(out_m.features - src_m.features) / spread)
                d_in = np.linalg.norm(wrapped(out_m.features - measured[a].features) / spread)
                row.update({"input": a, "source": b, "method": method, "group": group, "style": bool(d_src < d_in),
                            "d_source": float(d_src), "d_input": float(d_in),
                            "features": {"output": out_m.features.tolist(), "input": measured[a].features.tolist(),
                                         "source": src_m.features.tolist(), "spread": spread.tolist()},
                            "quality_warnings": report["quality"]["warnings"]})
                results.append(row)
                if group == "real":
                    analysis = analyses[a]
                    reference = foot_skate(repeat(analysis.cycle, COPIES), analysis.rig, analysis.body)
                    skate.append(foot_skate(output, analysis.rig, analysis.body) / max(reference, 1e-9))
                    key_errors.extend(abs(e) for e in report["global_keytime_errors"] or [] if e is not None)
            rows.extend(results)
            elapsed = time.perf_counter() - t0
            summarise(method, group, results, failures, elapsed, skate, key_errors)
    if json_path:
        Path(json_path).write_text(json.dumps(rows, indent=1, default=float))


def summarise(method, group, results, failures, elapsed, skate, key_errors) -> None:
    n = len(results)
    if not n:
        print(f"{method} / {group}: no pairs ({len(failures)} failed)")
        return

    def share(key):
        return np.mean([r[key] for r in results])

    all_four = np.mean([r["pop"] and r["arms"] and r["head"] and r["hinge"] for r in results])
    pops = np.array([r["pop_ratio"] for r in results])
    arm = np.array([min(r["arm_leg"][s] for s in r["arms_checked"]) for r in results if r["arms_checked"]])
    print(f"{method} / {group}: {n} pairs ({len(failures)} failed) in {elapsed:.1f} s")
    print(f"  pass: pop {share('pop'):.1%}, arms {share('arms'):.1%}, head {share('head'):.1%}, "
          f"hinge {share('hinge'):.1%}, all four {all_four:.1%}; style carried {share('style'):.1%}")
    print(f"  pop ratio over max(input, source): median {np.median(pops):.2f}, max {pops.max():.2f}; "
          f"checked arm-leg correlation: min {arm.min() if arm.size else float('nan'):.2f}, "
          f"median {np.median(arm) if arm.size else float('nan'):.2f}; head excess max "
          f"{max(r['head_excess'] for r in results):.1f} deg; hinge frames max {max(r['hinge_frames'] for r in results)}"
          f" (worst {max(r['hinge_worst_deg'] for r in results):.1f} deg)")
    reach = np.array([r["reach_ratio"] for r in results])
    step = np.array([r["step_ratio"] for r in results])
    print(f"  ankle reach from the pelvis over max(input, source): max {reach.max():.3f}, above 1.1: "
          f"{int(np.sum(reach > 1.1))}; longest step: max {step.max():.3f}, above 1.1: {int(np.sum(step > 1.1))}")
    if skate:
        skate = np.array(skate)
        errors = np.array(key_errors)
        print(f"  foot skate output / input cycle: median {np.median(skate):.3f}, max {skate.max():.3f}, "
              f"above 1.10: {int(np.sum(skate > 1.10))}; warp key times vs targets: within 1 frame "
              f"{np.mean(errors <= 1.0001):.1%}, within 2 {np.mean(errors <= 2.0001):.1%}, max {errors.max():.1f}")
    for a, b, message in failures[:4]:
        print(f"  failed {a} <- {b}: {message}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--methods", nargs="+", default=["natural", "paper"], choices=list(METHODS),
                        help="natural-shares and natural-arclength are the global methods tried against the default")
    parser.add_argument("--limit", type=int, help="only the first N pairs of each group (a quick look)")
    parser.add_argument("--json", help="write every pair's figures to this file")
    args = parser.parse_args()
    run(args.methods, args.limit, args.json)


if __name__ == "__main__":
    main()
