"""Naturalness and style benchmark (issue 9, and the checks after it) over ordered pairs of walks.

    .venv/bin/python bench/bench_naturalness.py [--methods natural paper] [--set bandai|bandai2|both]
        [--pairs K] [--options '{"leg_timing": false}'] [--json out.json] [--limit N] [--worst N]

Pairs (input, timing source): all 210 ordered pairs of the 15 Bandai-Namco walks (set "bandai",
`../shared/data/bandai`), K pairs (default 2) for each of the 42 ordered style pairs of the 7 styles
of `../shared/data/bandai2` (set "bandai2": input and source are other takes, input take 1 with
source take 2, 3 with 4, then 2 with 1, 4 with 3, ...), and the 42 pairs of 7 synthetic walks.
The transfer output (3 cycles) is judged against the input's and the source's own loop cycles
(each repeated 3 times) with bench/naturalness_measures.py, a measurement of its own (forward
kinematics, roles, contact rule; nothing from the library's measures). Checks, each on every pair
(L = leg length; "theirs" = the larger of input's and source's unless said):
- pop: the output's largest frame change over its median <= 1.5x theirs;
- arms: where input and source both have arm-leg correlation >= 0.7, the output's >= 0.7;
- head: the output's head-orientation range <= theirs + 3 degrees;
- hinges: no elbow or knee bent backwards (more frames than input or source show);
- surge: the pelvis ground speed's peak (L/s, between consecutive frames, loop seams included)
  <= 1.2x theirs and its variation over the cycle (std/mean, FEATURES' pelvis_speed_cv) <= theirs + 0.1;
- snap: the largest angular acceleration of a knee or elbow (second difference of its flexion x fps^2,
  over the whole repeat, so the loop seams are inside) <= 1.5x theirs;
- knees: each knee at its straightest while its foot is down (smallest flexion over its stance) <= theirs
  + 6 degrees;
- limp: |stance share L - stance share R| <= theirs + 0.06;
- arm coordination: each arm that swings in the output (wrist range relative to the pelvis >= 5 % L)
  has an arm-leg correlation >= the smaller of input's and source's - 0.2;
- arm swing: where input or source barely swings an arm (< 5 % L), the output's swing of it <= theirs
  + 1 % L;
and two diagnostics (counted, not checks): hesitation (a swing of the output's foot with more speed
maxima than any of the input's or source's swings) and head bob (the head's height range over the
cycle > theirs + 1 % L, or more maxima of it per cycle than both show).
Style carried: the output's timing features (each foot's stance share, double-support share,
pelvis-speed CV, each wrist's lag behind the opposite ankle; no cadence), standardised by their
spread over the set's real cycles (synthetic pairs: bandai's, else bandai2's), are closer to the
source's than to the input's.
Methods: "natural" = the defaults (the source's phase shares, the paced warp, succession
natural); "paper" = the paper's equations read literally (Eq. 1 phase ratios, argmax peak
shifts, δ scaling, piecewise-linear warp); "natural-ratio" takes Eq. (1) for the phase lengths,
"-unpaced" the smooth warp without pacing, "natural-arclength" the arc-length baseline;
`--options` adds TransferOptions fields (JSON) over the method's. For real pairs it also lists
foot skate over the input cycle's and the time warp's key-time errors against its targets
(frames at 30 fps). About 60-70 s per method for both sets (336 pairs), load average 6 on 2 cores.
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
from locomotion.errors import CycleError, LocomotionError  # noqa: E402
from locomotion.gait.analysis import analyse  # noqa: E402
from locomotion.timing.options import TransferOptions  # noqa: E402
from locomotion.timing.transfer import transfer  # noqa: E402

SHARED = ROOT.parent / "shared" / "data"
DATA = SHARED / "bandai"
DATA2 = SHARED / "bandai2"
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
# bandai2: (input take, source take) of the k-th pair of a style pair; never the same take number
TAKE_PAIRS = ((1, 2), (3, 4), (2, 1), (4, 3), (1, 3), (2, 4), (3, 1), (4, 2), (1, 4), (2, 3), (3, 2), (4, 1))
# the thresholds every pair must meet (the wording)
SWINGS = 0.05           # an arm swings when its wrist's forward range relative to the pelvis is at least this, L
SWING_SLACK = 0.01      # arm swing where one clip barely swings: output <= theirs + this, L
COORDINATION = 0.2      # arm-leg correlation at most this much below the smaller of input's and source's
SURGE_PEAK, SURGE_CV = 1.2, 0.1
SNAP = 1.5
KNEE_DEG = 6.0
LIMP = 0.06
BOB_SLACK = 0.01        # head bob diagnostic: height range over theirs + this, L
CHECKS = ("pop", "arms", "head", "hinge", "surge", "snap", "knees", "limp", "coordination", "arm_swing")
DIAGNOSTICS = ("hesitation", "head_bob")
SIDES = (("left", "l"), ("right", "r"))


def wrapped(difference: np.ndarray) -> np.ndarray:
    """Feature differences with the lag entries (cycle fractions) wrapped into [-0.5, 0.5)."""
    out = np.array(difference, dtype=float)
    out[4:] = (out[4:] + 0.5) % 1.0 - 0.5
    return out


def take_pairs(names: list[str], per_style_pair: int) -> list[tuple[str, str]]:
    """bandai2 pairs: `per_style_pair` (input, source) takes of every ordered pair of styles, input and
    source never the same take number (TAKE_PAIRS in turn); takes that are missing are skipped."""
    styles: dict[str, dict[int, str]] = {}
    for name in names:
        stem = name.split("/")[-1]                      # bandai2/walk_<style>_00N
        style, take = stem[len("walk_"):].rsplit("_", 1)
        styles.setdefault(style, {})[int(take)] = name
    pairs = []
    for a, b in permutations(sorted(styles), 2):
        chosen = [(styles[a][i], styles[b][j]) for i, j in TAKE_PAIRS if i in styles[a] and j in styles[b]]
        pairs.extend(chosen[:per_style_pair])
    return pairs


def load_clips(sets: list[str]) -> dict[str, dict]:
    """Set -> {clip name: Motion}: "bandai" (walk_<style>), "bandai2" (bandai2/walk_<style>_00N), "synthetic"."""
    clips: dict[str, dict] = {}
    if "bandai" in sets and DATA.is_dir():
        clips["bandai"] = {p.name[:-8]: read_bvh(p) for p in sorted(DATA.glob("walk_*.bvh"))}
    if "bandai2" in sets and DATA2.is_dir():
        clips["bandai2"] = {f"bandai2/{p.stem}": read_bvh(p) for p in sorted(DATA2.glob("walk_*_0*.bvh"))}
    clips["synthetic"] = {f"synth_{name}": synth_walk(name, cycles=4, fps=30, noise=0.0).motion for name in SYNTHETIC}
    return clips


def _most(values) -> float:
    return max(float(v) for v in values)


def judge(pair, out_m, in_m, src_m, axes) -> dict:
    """Every check and diagnostic of one pair: pass flags, the figures behind them and a badness per check
    (how far past its limit; > 0 fails) to rank the worst pairs."""
    a_in, a_src, a_out = in_m.arm_leg, src_m.arm_leg, out_m.arm_leg
    arms_checked = [s for s in ("left", "right") if a_in[s] >= 0.7 and a_src[s] >= 0.7]
    hinge_out = hinge_reversals(out_m, axes)
    hinge_allowed = max(hinge_reversals(in_m, axes)[0], hinge_reversals(src_m, src_m.hinge_axes)[0])
    head_allowed = max(in_m.head_range, src_m.head_range)
    pop_allowed = max(in_m.pop, src_m.pop)
    row = {"pop": out_m.pop <= 1.5 * pop_allowed,
           "arms": all(a_out[s] >= 0.7 for s in arms_checked),
           "head": out_m.head_range <= head_allowed + 3.0,
           "hinge": hinge_out[0] <= hinge_allowed,
           "pop_ratio": out_m.pop / pop_allowed, "arm_leg": a_out,
           "arms_checked": arms_checked, "head_excess": out_m.head_range - head_allowed,
           "hinge_frames": hinge_out[0], "hinge_worst_deg": hinge_out[1],
           "reach_ratio": out_m.reach / max(in_m.reach, src_m.reach), "step_ratio": out_m.step / max(in_m.step, src_m.step)}
    badness = {"pop": out_m.pop / (1.5 * pop_allowed) - 1.0,
               "arms": max([0.7 - a_out[s] for s in arms_checked], default=-1.0),
               "head": row["head_excess"] - 3.0,
               "hinge": float(hinge_out[0] - hinge_allowed)}

    # surge: pelvis ground speed, L/s
    peak_allowed = max(in_m.pelvis_peak, src_m.pelvis_peak)
    cv_allowed = max(in_m.pelvis_cv, src_m.pelvis_cv)
    row["surge"] = out_m.pelvis_peak <= SURGE_PEAK * peak_allowed and out_m.pelvis_cv <= cv_allowed + SURGE_CV
    row["pelvis"] = {"peak": [out_m.pelvis_peak, in_m.pelvis_peak, src_m.pelvis_peak],
                     "cv": [out_m.pelvis_cv, in_m.pelvis_cv, src_m.pelvis_cv]}
    badness["surge"] = max(out_m.pelvis_peak / (SURGE_PEAK * peak_allowed) - 1.0,
                           out_m.pelvis_cv / (cv_allowed + SURGE_CV) - 1.0)

    # snap: largest knee or elbow angular acceleration, deg/s^2
    snap_allowed = max(in_m.snap, src_m.snap)
    row["snap"] = out_m.snap <= SNAP * snap_allowed
    row["snap_figures"] = {"output": out_m.snap, "input": in_m.snap, "source": src_m.snap,
                           "ratio": out_m.snap / max(snap_allowed, 1e-9), "at": list(out_m.snap_at)}
    badness["snap"] = out_m.snap / (SNAP * max(snap_allowed, 1e-9)) - 1.0

    # knees at their straightest, degrees of flexion
    knees = {s: [out_m.knee_straightest[s], in_m.knee_straightest[s], src_m.knee_straightest[s]] for s in "lr"}
    excess = {s: v[0] - max(v[1], v[2]) for s, v in knees.items()}
    row["knees"] = all(e <= KNEE_DEG for e in excess.values())
    row["knee_straightest"] = knees
    badness["knees"] = max(excess.values()) - KNEE_DEG

    # limp: stance shares of the two feet
    limp_allowed = max(in_m.limp, src_m.limp)
    row["limp"] = out_m.limp <= limp_allowed + LIMP
    row["limp_figures"] = {"output": out_m.limp, "input": in_m.limp, "source": src_m.limp,
                           "stance_output": [float(out_m.features[0]), float(out_m.features[1])]}
    badness["limp"] = out_m.limp - limp_allowed - LIMP

    # arm coordination (each arm that swings in the output) and arm swing (where a clip barely swings)
    swing = {s: [out_m.arm_swing[s], in_m.arm_swing[s], src_m.arm_swing[s]] for s, _ in SIDES}
    coordination = {s: [a_out[s], a_in[s], a_src[s]] for s, _ in SIDES}
    coordinated = [s for s, _ in SIDES if swing[s][0] >= SWINGS]
    shortfall = {s: min(a_in[s], a_src[s]) - a_out[s] for s in coordinated}
    row["coordination"] = all(v <= COORDINATION for v in shortfall.values())
    row["coordination_figures"] = {"arm_leg": coordination, "swing": swing, "checked": coordinated}
    badness["coordination"] = max([v - COORDINATION for v in shortfall.values()], default=-1.0)
    barely = [s for s, _ in SIDES if min(swing[s][1], swing[s][2]) < SWINGS]
    over = {s: swing[s][0] - max(swing[s][1], swing[s][2]) for s in barely}
    row["arm_swing"] = all(v <= SWING_SLACK for v in over.values())
    row["arm_swing_checked"] = barely
    badness["arm_swing"] = max([v - SWING_SLACK for v in over.values()], default=-1.0)

    # diagnostics: swing-foot hesitation and head bob
    humps = {s: [max(m.swing_humps[s], default=0) for m in (out_m, in_m, src_m)] for s in "lr"}
    hesitating = [s for s, v in humps.items() if v[0] > max(v[1], v[2])]
    row["hesitation"] = bool(hesitating)
    row["swing_humps"] = {s: {"output": out_m.swing_humps[s], "input": in_m.swing_humps[s],
                              "source": src_m.swing_humps[s]} for s in "lr"}
    badness["hesitation"] = max([humps[s][0] - max(humps[s][1], humps[s][2]) for s in "lr"])
    bob_allowed = max(in_m.head_bob, src_m.head_bob)
    row["head_bob"] = (out_m.head_bob > bob_allowed + BOB_SLACK
                       or out_m.head_humps > max(in_m.head_humps, src_m.head_humps))
    row["head_bob_figures"] = {"range": [out_m.head_bob, in_m.head_bob, src_m.head_bob],
                               "humps": [out_m.head_humps, in_m.head_humps, src_m.head_humps]}
    badness["head_bob"] = max(out_m.head_bob - bob_allowed - BOB_SLACK,
                              float(out_m.head_humps - max(in_m.head_humps, src_m.head_humps)) * 0.01)
    for key in CHECKS + DIAGNOSTICS:
        row[key] = bool(row[key])
    row["all_checks"] = all(row[c] for c in CHECKS)
    row["badness"] = {k: float(v) for k, v in badness.items()}
    return row


def describe(check: str, r: dict) -> str:
    """The figures behind one check of one pair (output / input / source)."""
    if check == "pop":
        return f"pop {r['pop_ratio']:.2f}x theirs"
    if check == "arms":
        return "arm-leg " + ", ".join(f"{s} {r['arm_leg'][s]:.2f}" for s in r["arms_checked"])
    if check == "head":
        return f"head range {r['head_excess']:+.1f} deg over theirs"
    if check == "hinge":
        return f"{r['hinge_frames']} frames bent backwards (worst {r['hinge_worst_deg']:.1f} deg)"
    if check == "surge":
        p, c = r["pelvis"]["peak"], r["pelvis"]["cv"]
        return f"peak {p[0]:.2f} L/s (in {p[1]:.2f}, src {p[2]:.2f}), cv {c[0]:.2f} ({c[1]:.2f}, {c[2]:.2f})"
    if check == "snap":
        s = r["snap_figures"]
        hinge, frame, n = s["at"]
        return (f"{s['output'] / 1000:.1f}k deg/s^2 = {s['ratio']:.2f}x theirs (in {s['input'] / 1000:.1f}k, "
                f"src {s['source'] / 1000:.1f}k) at {hinge} frame {frame}/{n}")
    if check == "knees":
        k = r["knee_straightest"]
        return ", ".join(f"{s} knee {v[0]:.1f} deg (in {v[1]:.1f}, src {v[2]:.1f})" for s, v in k.items())
    if check == "limp":
        f = r["limp_figures"]
        return (f"|L-R| {f['output']:.3f} (stance {f['stance_output'][0]:.2f} / {f['stance_output'][1]:.2f}; "
                f"in {f['input']:.3f}, src {f['source']:.3f})")
    if check == "coordination":
        f = r["coordination_figures"]
        return ", ".join(f"{s} {f['arm_leg'][s][0]:+.2f} (in {f['arm_leg'][s][1]:+.2f}, src {f['arm_leg'][s][2]:+.2f};"
                         f" swing {f['swing'][s][0]:.2f} L)" for s in f["checked"])
    if check == "arm_swing":
        f = r["coordination_figures"]["swing"]
        return ", ".join(f"{s} swing {f[s][0]:.3f} L (in {f[s][1]:.3f}, src {f[s][2]:.3f})"
                         for s in r["arm_swing_checked"])
    if check == "hesitation":
        h = r["swing_humps"]
        return "; ".join(f"{s} swing maxima {v['output']} (in {v['input']}, src {v['source']})" for s, v in h.items())
    if check == "head_bob":
        f = r["head_bob_figures"]
        return (f"head height range {f['range'][0]:.3f} L (in {f['range'][1]:.3f}, src {f['range'][2]:.3f}), "
                f"maxima per cycle {f['humps'][0]} ({f['humps'][1]}, {f['humps'][2]})")
    raise KeyError(check)


def transfer_options(method: str, extra: dict) -> dict:
    """The method's keywords with `extra` over them, validated by TransferOptions."""
    merged = {**METHODS[method], **extra}
    try:
        TransferOptions(**merged)
    except TypeError as error:
        raise SystemExit(f"--options: {error}")
    except LocomotionError as error:
        raise SystemExit(f"--options: {error}")
    return merged


def run(methods: list[str], limit: int | None, json_path: str | None, sets: list[str] | None = None,
        per_style_pair: int = 2, extra: dict | None = None, worst: int = 3) -> list[dict]:
    sets = sets or ["bandai", "bandai2"]
    extra = extra or {}
    options = {method: transfer_options(method, extra) for method in methods}
    clips_by_set = load_clips(sets)
    start = time.perf_counter()
    analyses, measured, as_source, unusable = {}, {}, {}, {}
    for group, clips in clips_by_set.items():
        for name, motion in clips.items():
            try:
                analyses[name] = analyse(motion, require_cycle=True, what=name)
            except LocomotionError as error:
                unusable[name] = str(error)
                continue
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

    spreads = {}
    for group in ("bandai", "bandai2"):
        cycles = [measured[k].features for k in clips_by_set.get(group, {}) if k in measured]
        if cycles:
            spread = np.std(cycles, axis=0)
            spreads[group] = np.where(spread > 1e-9, spread, 1.0)
    synth_cycles = [measured[k].features for k in clips_by_set["synthetic"] if k in measured]
    spreads["synthetic"] = spreads.get("bandai", spreads.get("bandai2"))
    if spreads["synthetic"] is None:
        spread = np.std(synth_cycles, axis=0)
        spreads["synthetic"] = np.where(spread > 1e-9, spread, 1.0)
    print(f"analysed and measured {sum(len(c) for c in clips_by_set.values())} clips in "
          f"{time.perf_counter() - start:.1f} s" + "".join(f"; {k} unusable: {v}" for k, v in unusable.items()))
    for group in ("bandai", "bandai2"):
        if group in spreads:
            print(f"  feature spread over {len(clips_by_set[group])} {group} cycles: "
                  + ", ".join(f"{f} {s:.3f}" for f, s in zip(FEATURES, spreads[group])))
    groups = {}
    if "bandai" in clips_by_set:
        groups["bandai"] = list(permutations(clips_by_set["bandai"], 2))
    if "bandai2" in clips_by_set:
        groups["bandai2"] = take_pairs(list(clips_by_set["bandai2"]), per_style_pair)
    groups["synthetic"] = list(permutations(clips_by_set["synthetic"], 2))
    missing = [s for s in sets if s not in clips_by_set]
    if missing:
        print(f"  no clips for set(s) {', '.join(missing)} (looked in {SHARED})")
    if limit:
        groups = {k: v[:limit] for k, v in groups.items()}
    rows, tables = [], {}
    for method in methods:
        if extra:
            print(f"{method}: options {json.dumps(options[method], sort_keys=True)}")
        method_start = time.perf_counter()
        for group, pairs in groups.items():
            results, skate, key_errors, failures = [], [], [], []
            t0 = time.perf_counter()
            spread = spreads[group]
            for a, b in pairs:
                if a in unusable or b in unusable:
                    failures.append((a, b, unusable.get(a) or unusable.get(b)))
                    continue
                try:
                    output, report = transfer(analyses[a], [(analyses[b], 1.0)], cycles=COPIES, **options[method])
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
                if extra:
                    row["options"] = options[method]
                results.append(row)
                if group != "synthetic":
                    analysis = analyses[a]
                    reference = foot_skate(repeat(analysis.cycle, COPIES), analysis.rig, analysis.body)
                    skate.append(foot_skate(output, analysis.rig, analysis.body) / max(reference, 1e-9))
                    key_errors.extend(abs(e) for e in report["global_keytime_errors"] or [] if e is not None)
            rows.extend(results)
            elapsed = time.perf_counter() - t0
            summarise(method, group, results, failures, elapsed, skate, key_errors, worst)
            tables[method, group] = (results, len(failures))
        print(f"{method}: {time.perf_counter() - method_start:.1f} s for {sum(len(p) for p in groups.values())} pairs")
        table(method, {g: tables[method, g] for g in groups})
    if json_path:
        Path(json_path).write_text(json.dumps(rows, indent=1, default=_plain))
    return rows


def _plain(value):
    """json.dumps default: numpy scalars and arrays as Python numbers and lists."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def _short(name: str) -> str:
    return name.split("/")[-1].replace("walk_", "")


def summarise(method, group, results, failures, elapsed, skate, key_errors, worst: int = 3) -> None:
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
    failing = {c: [r for r in results if not r[c]] for c in CHECKS}
    flagged = {d: [r for r in results if r[d]] for d in DIAGNOSTICS}
    every = sum(r["all_checks"] for r in results)
    print("  failing: " + ", ".join(f"{c} {len(v)} ({len(v) / n:.1%})" for c, v in failing.items())
          + f"; all {len(CHECKS)} checks pass {every} ({every / n:.1%})")
    print("  diagnostics: " + ", ".join(f"{d} {len(v)} ({len(v) / n:.1%})" for d, v in flagged.items()))
    _figures(results)
    for check, bad in list(failing.items()) + list(flagged.items()):
        if not bad or not worst:
            continue
        bad = sorted(bad, key=lambda r: -r["badness"][check])[:worst]
        print(f"  worst {check}: " + "; ".join(f"{_short(r['input'])} <- {_short(r['source'])}: {describe(check, r)}"
                                            for r in bad))
    for a, b, message in failures[:4]:
        print(f"  failed {a} <- {b}: {message}")


def _figures(results) -> None:
    """The spread of each new measure over the pairs (output over what it may reach)."""
    peak = np.array([r["pelvis"]["peak"][0] / max(r["pelvis"]["peak"][1:]) for r in results])
    cv = np.array([r["pelvis"]["cv"][0] - max(r["pelvis"]["cv"][1:]) for r in results])
    snap = np.array([r["snap_figures"]["ratio"] for r in results])
    knee = np.array([max(v[0] - max(v[1:]) for v in r["knee_straightest"].values()) for r in results])
    limp = np.array([r["limp_figures"]["output"] - max(r["limp_figures"]["input"], r["limp_figures"]["source"])
                     for r in results])
    short = [min(f["arm_leg"][s][1:]) - f["arm_leg"][s][0] for r in results
             for f in [r["coordination_figures"]] for s in f["checked"]]
    seam = sum(1 for r in results if r["snap_figures"]["at"][1] in (0, r["snap_figures"]["at"][2] - 1))
    print(f"  pelvis peak over theirs: median {np.median(peak):.2f}, max {peak.max():.2f}; cv over theirs: median "
          f"{np.median(cv):+.2f}, max {cv.max():+.2f}; snap over theirs: median {np.median(snap):.2f}, max "
          f"{snap.max():.2f} (largest at the loop seam in {seam}); straightest knee over theirs: median "
          f"{np.median(knee):+.1f}, max {knee.max():+.1f} deg; limp over theirs: median {np.median(limp):+.3f}, "
          f"max {limp.max():+.3f}; arm-leg below the smaller of theirs: max {max(short, default=float('nan')):+.2f}")


def table(method: str, by_group: dict) -> None:
    """Failing count and share per check and set."""
    groups = [g for g, (results, _) in by_group.items() if results]
    if not groups:
        return
    head = f"{'check (' + method + ')':<26}" + "".join(f"{g + ' (' + str(len(by_group[g][0])) + ')':>20}"
                                                     for g in groups)
    print(head)
    for check in CHECKS + ("all_checks",) + DIAGNOSTICS:
        cells = []
        for g in groups:
            results = by_group[g][0]
            if check == "all_checks":
                count = sum(not r["all_checks"] for r in results)
            elif check in DIAGNOSTICS:
                count = sum(r[check] for r in results)
            else:
                count = sum(not r[check] for r in results)
            cells.append(f"{count} ({count / len(results):.1%})")
        label = {"all_checks": "any check fails", "hesitation": "hesitation (diag.)",
                 "head_bob": "head bob (diag.)"}.get(check, check)
        print(f"{label:<26}" + "".join(f"{c:>20}" for c in cells))
    print(f"{'style carried':<26}" + "".join(
        f"{np.mean([r['style'] for r in by_group[g][0]]):>20.1%}" for g in groups))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--methods", nargs="+", default=["natural", "paper"], choices=list(METHODS),
                        help="natural-shares and natural-arclength are the global methods tried against the default")
    parser.add_argument("--set", dest="sets", choices=("bandai", "bandai2", "both"), default="both",
                        help="which real walks: the 15 Bandai styles (210 pairs), the 7 bandai2 styles' takes, or both")
    parser.add_argument("--pairs", type=int, default=2,
                        help="bandai2: pairs of takes per ordered style pair (1-12; the input's take never the "
                             "source's take number)")
    parser.add_argument("--options", default="{}",
                        help='TransferOptions fields as JSON over the method\'s, e.g. \'{"leg_timing": false}\'')
    parser.add_argument("--limit", type=int, help="only the first N pairs of each group (a quick look)")
    parser.add_argument("--worst", type=int, default=3, help="worst pairs listed per failing check")
    parser.add_argument("--json", help="write every pair's figures to this file")
    args = parser.parse_args()
    try:
        extra = json.loads(args.options)
    except json.JSONDecodeError as error:
        parser.error(f"--options is not JSON: {error}")
    if not isinstance(extra, dict):
        parser.error("--options must be a JSON object")
    if not 1 <= args.pairs <= len(TAKE_PAIRS):
        parser.error(f"--pairs must be 1-{len(TAKE_PAIRS)}")
    sets = ["bandai", "bandai2"] if args.sets == "both" else [args.sets]
    run(args.methods, args.limit, args.json, sets, args.pairs, extra, args.worst)


if __name__ == "__main__":
    main()
