"""Timing-only style recogniser benchmark: is a transfer's output recognised as the timing source's style?

    .venv/bin/python bench/bench_style.py [--method natural] [--options '{"leg_timing": false}']
                                          [--pairs 2] [--limit N] [--bandai data|reference|classes|none]
                                          [--shrinkage A] [--contact-speed 1.5] [--json out.json]

The recogniser (bench/style_features.py; nothing from the code it judges): per gait cycle, 20
timing features from its own forward kinematics and contact rule (cadence, each foot's stance
share, double support, the right strike's place in the left cycle, push-off share, the pelvis
forward-speed variation and phase, the pelvis bob and sway phases, each wrist's lag behind the
opposite ankle and each forearm's behind its upper arm, each ankle's swing phase, the head's nod,
bob and sway lags against the pelvis, the shoulder-line twist phase). Pose sizes are left out on
purpose: the transfer keeps the input's poses. Features encoded (circular ones as wrapped
differences from their training mean) and standardised, then a shrinkage LDA (pooled
within-class covariance shrunk toward its diagonal, equal priors), trained on the real cycles of
shared/data/bandai2 (28 takes, 7 styles: the classes). shared/data/bandai (15 walk styles, one
take each) joins by default as extra data (`--bandai data`): its cycles enter the standardisation
and the pooled within-class covariance, each take a group of its own, and its 15 take means are
real walks an output may be near ("like no real walk"), but no class of the decision: with one
take a style has no held-out ceiling, and its styles overlap bandai2's under other names and
performers. `reference`: only the latter; `classes`: 15 more classes; `none`: left out (the
ceiling is printed for all four). A take or an output is classified
by the mean log-posterior over its cycles. The shrinkage (default: chosen by leave-one-take-out,
best held-out log-posterior of the true style) is printed with the table it was chosen from.

Definitions:
- ceiling: each bandai2 take classified by a model trained without it (leave one take out);
  within group: the same, the choice restricted to its performer group's styles (bandai2
  README: {active, elderly, exhausted}, {feminine, youthful}, {masculine, normal} are one
  performer each, so a recogniser might tell performers, not styles).
- pairs: for each of the 42 ordered (input style, source style) pairs of bandai2, K pairs of
  takes with different take numbers, (1, 2), (3, 4), (2, 1), (4, 3), (1, 3), ... (`--pairs K`,
  default 2: 84 pairs). Every pair's model is trained without the input's and the source's take.
- output: the transfer of the input take with the source take's timing (`transfer(input,
  [(source, 1.0)], options)`), its loop cycle repeated 5 times; its cycles are found with the
  recogniser's own contact rule (3-4 whole cycles). Compared with the same treatment of: the
  input itself (the input's loop cycle, repeated), the source itself (the loop cycle the
  transfer takes from the source, on the input's cycle foot, repeated) and a plain time scaling
  (the input's repeated loop resampled uniformly in time, slerp, so that its cycle lasts as
  long as the source's loop cycle).
- as source / as input / other: the recognised style (argmax of the mean log-posterior over
  the 7 styles) is the source's, the input's, or another.
- source over input: the forced choice between the two: the source style's mean log-posterior
  is above the input style's.
- like no real walk: per cycle, the Mahalanobis distance (standardised features, the shrunk
  covariance) to the nearest style mean (the 7 styles, and with --bandai data/reference the 15
  bandai take means too); the threshold is the 99th percentile of the real
  bandai2 cycles' distance to their own style's mean, each measured with its own take left out
  of training (in-sample distances would be smaller); a clip is "like no real walk" when the
  median of its cycles' distances exceeds the threshold.
- per-feature diagnostics, over all pairs (clip values: the mean over its cycles, circular for
  phases; differences of phases wrapped): "nearer src" how often the output is nearer the
  source itself than the input itself; "carried" the median of (output - input) / (source -
  input) over the pairs where source and input differ by more than half the feature's
  within-take standard deviation (1 carried, 0 input kept, > 1 overshoot); "outside" how often
  the output lies outside the [min, max] range of every real take's cycles (bandai2 and bandai);
  "style R2" the share of the feature's variance over real bandai2 cycles that the 7 styles
  explain (how much the feature can say); "d2 share" the median over pairs of the feature's part
  of the output's squared distance to its nearest style mean (d_i (S^-1 d)_i over d^2: what
  makes an output like no real walk); "ts nearer", "ts carried" the same two figures for the
  plain time scaling. "median d" in the main table: the median over pairs of that distance.
- closure ("what would close it"): the outputs' cycles with feature groups set to the source
  itself's values, reclassified: each group alone, and groups added greedily (the one that
  raises "as source" most first). With every group set, the output is the source itself.
- time: wall clock of the whole run and per step; OMP/BLAS threads are 1.
Transfers are run with measure=False unless --measure (the output motion is the same; the
measurement only fills the report). --method takes bench_naturalness.METHODS; --options (JSON)
overrides single TransferOptions fields on top of it.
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

from bench_naturalness import METHODS  # noqa: E402
import style_features  # noqa: E402
from style_features import (FEATURES, GROUPS, PERIODS, StyleLDA, circular_mean, cycle_features,  # noqa: E402
                            encode, wrap)

from locomotion.core.ops import sample  # noqa: E402
from locomotion.errors import CycleError, LocomotionError  # noqa: E402
from locomotion.gait.analysis import analyse  # noqa: E402
from locomotion.gait.cycle import repeat  # noqa: E402
from locomotion.io.bvh import read_bvh  # noqa: E402
from locomotion.timing.options import TransferOptions  # noqa: E402
from locomotion.timing.transfer import transfer  # noqa: E402

DATA2 = ROOT.parent / "shared" / "data" / "bandai2"
DATA1 = ROOT.parent / "shared" / "data" / "bandai"
STYLES = ("active", "elderly", "exhausted", "feminine", "masculine", "normal", "youthful")
PERFORMER = {"active": "A", "elderly": "A", "exhausted": "A", "feminine": "B", "youthful": "B",
             "masculine": "C", "normal": "C"}
TAKE_PAIRS = ((1, 2), (3, 4), (2, 1), (4, 3), (1, 3), (2, 4), (3, 1), (4, 2), (1, 4), (2, 3), (3, 2), (4, 1))
COPIES = 5
SHRINKAGES = (0.02, 0.05, 0.1, 0.2, 0.3, 0.5, 0.8)
KINDS = ("output", "input", "source", "time scaling")
INDEX = {f: i for i, f in enumerate(FEATURES)}


# ------------------------------------------------------------------ real data

class Real:
    """The real takes' cycle features (cached), their labels, and model fitting with takes left out."""

    def __init__(self, bandai: str):
        self.bandai = bandai
        self.takes2 = {p.stem: read_bvh(p) for p in sorted(DATA2.glob("walk_*_00?.bvh"))}
        self.takes1 = {f"bandai1_{p.stem}": read_bvh(p) for p in sorted(DATA1.glob("walk_*.bvh"))} \
            if bandai != "none" else {}
        self.features = {name: cycle_features(m).features for name, m in {**self.takes2, **self.takes1}.items()}
        self.style = {name: name.split("_")[-2] for name in self.features}
        self.names2 = list(self.takes2)

    def model(self, shrinkage: float, leave_out=(), only_styles=None) -> StyleLDA:
        """The LDA trained on every bandai2 take but `leave_out` (bandai per --bandai)."""
        X, y, extra_X, extra_g = [], [], [], []
        for name in self.names2:
            if name in leave_out or (only_styles and self.style[name] not in only_styles):
                continue
            X.append(self.features[name])
            y += [self.style[name]] * len(self.features[name])
        for name in self.takes1:
            if self.bandai == "classes":
                X.append(self.features[name])
                y += [f"bandai:{self.style[name]}"] * len(self.features[name])
            elif self.bandai == "data":
                extra_X.append(self.features[name])
                extra_g += [name] * len(self.features[name])
        extra = (np.vstack(extra_X), extra_g) if extra_X else None
        model = StyleLDA(shrinkage).fit(np.vstack(X), np.array(y), extra=extra)
        if self.bandai in ("reference", "data"):
            model.add_references({name: self.features[name] for name in self.takes1})
        return model


def loto(real: Real, shrinkage: float) -> dict:
    """Leave-one-take-out over bandai2: take and cycle accuracy, within-group accuracy, held-out distances."""
    takes, cycles_right, cycles, log_true, own_distance, within, confusion = [], 0, 0, [], [], [], {}
    nearest_median = []
    for name in real.names2:
        model = real.model(shrinkage, leave_out=(name,))
        X, style = real.features[name], real.style[name]
        scores = model.take_scores(X)
        cls = list(model.classes)
        primary = [k for k, c in enumerate(cls) if c in STYLES]
        guess = cls[primary[int(np.argmax(scores[primary]))]]
        takes.append(guess == style)
        confusion[style, guess] = confusion.get((style, guess), 0) + 1
        lp = model.log_posterior(X)
        cycles_right += int(np.sum(np.array(cls)[primary][np.argmax(lp[:, primary], axis=1)] == style))
        cycles += len(X)
        log_true.extend(lp[:, cls.index(style)])
        d = model.distances(X)
        own_distance.extend(d[:, cls.index(style)])
        nearest_median.append(float(np.median(model.nearest(X))))
        group = [k for k, c in enumerate(cls) if c in STYLES and PERFORMER[c] == PERFORMER[style]]
        within.append(cls[group[int(np.argmax(scores[group]))]] == style)
    return {"shrinkage": shrinkage, "take_accuracy": float(np.mean(takes)), "cycle_accuracy": cycles_right / cycles,
            "within_group_accuracy": float(np.mean(within)), "mean_log_posterior": float(np.mean(log_true)),
            "own_distances": np.array(own_distance), "nearest_median": np.array(nearest_median),
            "confusion": confusion, "per_take": dict(zip(real.names2, map(bool, takes)))}


# ------------------------------------------------------------------ pairs

def make_pairs(k: int) -> list[tuple[str, str]]:
    pairs = []
    for take_in, take_src in TAKE_PAIRS[:k]:
        for a, b in permutations(STYLES, 2):
            pairs.append((f"walk_{a}_{take_in:03d}", f"walk_{b}_{take_src:03d}"))
    return pairs


def time_scaled(cycle, source_frames: int):
    """The input's loop cycle repeated, resampled uniformly in time so that a cycle lasts source_frames."""
    motion = repeat(cycle, COPIES)
    step = cycle.frames / source_frames
    times = np.arange(0.0, motion.frame_count - 1 + 1e-9, step)
    return sample(motion, times)


def clip_value(X: np.ndarray) -> np.ndarray:
    """One value per feature for a clip: the mean over its cycles (circular for phases)."""
    return circular_mean(X, PERIODS, axis=0)


def judged(model: StyleLDA, X: np.ndarray, style_in: str, style_src: str, threshold: float) -> dict:
    cls = list(model.classes)
    primary = [k for k, c in enumerate(cls) if c in STYLES]
    scores = model.take_scores(X)
    guess = cls[primary[int(np.argmax(scores[primary]))]] if np.isfinite(scores).all() else None
    nearest = float(np.median(model.nearest(X)))
    closest = cls[primary[int(np.argmin(model.distances(X)[:, primary].mean(axis=0)))]]
    parts = model.parts(X, closest).mean(axis=0)
    return {"recognised": guess, "as_source": guess == style_src, "as_input": guess == style_in,
            "source_over_input": bool(scores[cls.index(style_src)] > scores[cls.index(style_in)]),
            "distance": nearest, "like_no_real_walk": nearest > threshold, "cycles": len(X),
            "scores": {c: round(float(s), 4) for c, s in zip(cls, scores)}, "nearest_style": closest,
            "d2_share": [round(float(v), 4) for v in parts / max(parts.sum(), 1e-12)]}


def run(args) -> dict:
    start = time.perf_counter()
    options = dict(METHODS[args.method])
    options.update(json.loads(args.options) if args.options else {})
    options.setdefault("measure", bool(args.measure))
    topts = TransferOptions.from_mapping(options, public_only=False).with_(cycles=COPIES)
    print(f"method {args.method}; TransferOptions {json.dumps(topts.to_dict(public_only=False))}; contact rule "
          f"speed bound {style_features.CONTACT_SPEED} L/s")
    real = Real(args.bandai)
    counts = {n: len(real.features[n]) for n in real.features}
    t_load = time.perf_counter() - start
    print(f"real cycles: bandai2 {sum(counts[n] for n in real.names2)} in {len(real.names2)} takes "
          f"({min(counts[n] for n in real.names2)}-{max(counts[n] for n in real.names2)} per take); bandai "
          f"{sum(counts[n] for n in real.takes1)} in {len(real.takes1)} takes (--bandai {args.bandai}); "
          f"read and measured in {t_load:.1f} s")

    # Shrinkage by leave-one-take-out, then the ceiling.
    t0 = time.perf_counter()
    grid = {a: loto(real, a) for a in (SHRINKAGES if args.shrinkage is None else (args.shrinkage,))}
    print("\nshrinkage (leave one take out):  " + "   ".join(
        f"{a}: take {g['take_accuracy']:.0%} cycle {g['cycle_accuracy']:.0%} logp {g['mean_log_posterior']:.2f}"
        for a, g in grid.items()))
    shrink = max(grid, key=lambda a: grid[a]["mean_log_posterior"])
    ceiling = grid[shrink]
    threshold = float(np.percentile(ceiling["own_distances"], 99))
    held_out_unlike = float(np.mean(ceiling["nearest_median"] > threshold))
    print(f"chosen shrinkage {shrink}; like-no-real-walk threshold (99th percentile of held-out real cycles' "
          f"distance to their own style) {threshold:.2f}")
    print(f"\nCEILING on real walks (leave one take out, {len(real.names2)} takes): "
          f"take {ceiling['take_accuracy']:.1%}, "
          f"cycle {ceiling['cycle_accuracy']:.1%}; within performer group {ceiling['within_group_accuracy']:.1%}; "
          f"held-out takes like no real walk {held_out_unlike:.1%}")
    print("confusion (rows true, columns recognised):")
    print("  " + " " * 10 + " ".join(f"{s[:5]:>5}" for s in STYLES))
    for s in STYLES:
        print(f"  {s:10s}" + " ".join(f"{ceiling['confusion'].get((s, g), 0):5d}" for g in STYLES))
    wrong = [n for n, ok in ceiling["per_take"].items() if not ok]
    print(f"  takes missed: {', '.join(wrong) or 'none'}")
    modes = {}
    if real.takes1:
        chosen_mode = real.bandai
        for mode in ("none", "reference", "data", "classes"):
            real.bandai = mode
            g = ceiling if mode == chosen_mode else loto(real, shrink)
            modes[mode] = {"take_accuracy": g["take_accuracy"], "cycle_accuracy": g["cycle_accuracy"],
                           "within_group_accuracy": g["within_group_accuracy"]}
        real.bandai = chosen_mode
        print("  the same ceiling with shared/data/bandai used otherwise (--bandai): " + "; ".join(
            f"{m}: take {g['take_accuracy']:.0%}, cycle {g['cycle_accuracy']:.0%}, within group "
            f"{g['within_group_accuracy']:.0%}" for m, g in modes.items()))
    t_ceiling = time.perf_counter() - t0

    # Transfers and baselines.
    t0 = time.perf_counter()
    analyses = {n: analyse(m, require_cycle=True, what=n) for n, m in real.takes2.items()}
    source_cycles = {}

    def source_cycle(name, foot):
        if (name, foot) not in source_cycles:
            try:
                source_cycles[name, foot] = analyse(analyses[name], foot=foot, require_cycle=True, what=name).cycle
            except CycleError:
                source_cycles[name, foot] = analyses[name].cycle
        return source_cycles[name, foot]

    input_loops = {n: cycle_features(repeat(a.cycle, COPIES), real=False).features for n, a in analyses.items()}
    pairs = make_pairs(args.pairs)[: args.limit] if args.limit else make_pairs(args.pairs)
    t_analyse = time.perf_counter() - t0
    rows, failures, t_transfer = [], [], 0.0
    t0 = time.perf_counter()
    for a, b in pairs:
        style_in, style_src = real.style[a], real.style[b]
        foot = analyses[a].cycle.foot
        src_cycle = source_cycle(b, foot)
        t1 = time.perf_counter()
        try:
            output, _ = transfer(analyses[a], [(analyses[b], 1.0)], topts)
        except LocomotionError as error:
            failures.append((a, b, str(error)))
            continue
        t_transfer += time.perf_counter() - t1
        clips = {"output": cycle_features(output, real=False).features,
                 "input": input_loops[a],
                 "source": cycle_features(repeat(src_cycle, COPIES), real=False).features,
                 "time scaling": cycle_features(time_scaled(analyses[a].cycle, src_cycle.frames), real=False).features}
        if any(len(X) == 0 for X in clips.values()):
            failures.append((a, b, "no whole cycle found in " + ", ".join(k for k, X in clips.items() if not len(X))))
            continue
        model = real.model(shrink, leave_out=(a, b))
        row = {"input": a, "source": b, "input_style": style_in, "source_style": style_src,
               "within_group": PERFORMER[style_in] == PERFORMER[style_src],
               "input_cycle_frames": analyses[a].cycle.frames, "source_cycle_frames": src_cycle.frames,
               "output_frames": output.frame_count // COPIES}
        for kind, X in clips.items():
            row[kind] = judged(model, X, style_in, style_src, threshold)
            row[kind]["features"] = [round(float(v), 5) for v in clip_value(X)]
        row["closure"] = closure(model, clips["output"], clip_value(clips["source"]), style_in, style_src)
        rows.append(row)
    t_pairs = time.perf_counter() - t0

    figures = summary(rows, real, failures)
    elapsed = time.perf_counter() - start
    print(f"\ntime: {elapsed:.1f} s in all (reading and measuring real takes {t_load:.1f} s, shrinkage and ceiling "
          f"{t_ceiling:.1f} s, analyses {t_analyse:.1f} s, {len(pairs)} pairs {t_pairs:.1f} s of which transfers "
          f"{t_transfer:.1f} s); load average {os.getloadavg()[0]:.1f}")
    result = {"method": args.method, "options": topts.to_dict(public_only=False), "bandai": args.bandai,
              "contact_speed": style_features.CONTACT_SPEED,
              "shrinkage": shrink, "shrinkage_grid": {str(a): {k: v for k, v in g.items() if k in (
                  "take_accuracy", "cycle_accuracy", "within_group_accuracy", "mean_log_posterior")}
                  for a, g in grid.items()},
              "threshold": threshold, "ceiling": {"take_accuracy": ceiling["take_accuracy"],
                                                  "cycle_accuracy": ceiling["cycle_accuracy"],
                                                  "within_group_accuracy": ceiling["within_group_accuracy"],
                                                  "held_out_like_no_real_walk": held_out_unlike,
                                                  "per_take": ceiling["per_take"], "by_bandai_mode": modes,
                                                  "confusion": {f"{t}->{g}": n for (t, g), n
                                                                in ceiling["confusion"].items()}},
              "real_cycles": counts, "features": list(FEATURES), "groups": {k: list(v) for k, v in GROUPS.items()},
              **figures, "pairs": rows, "failures": failures, "elapsed_s": elapsed}
    if args.json:
        Path(args.json).write_text(json.dumps(result, indent=1, default=float))
    return result


def closure(model: StyleLDA, X: np.ndarray, source: np.ndarray, style_in: str, style_src: str) -> dict:
    """As-source and source-over-input after setting feature groups of the output's cycles to the source's values:
    each group alone, and every subset the greedy search visits (frozensets of group names as keys)."""
    cls = list(model.classes)
    primary = [k for k, c in enumerate(cls) if c in STYLES]

    def verdict(groups) -> tuple[bool, bool]:
        Y = X.copy()
        for g in groups:
            for f in GROUPS[g]:
                Y[:, INDEX[f]] = source[INDEX[f]]
        scores = model.take_scores(Y)
        return (cls[primary[int(np.argmax(scores[primary]))]] == style_src,
                bool(scores[cls.index(style_src)] > scores[cls.index(style_in)]))

    return {"alone": {g: verdict([g]) for g in GROUPS}, "verdict": verdict}


def summary(rows: list, real: Real, failures: list) -> dict:
    n = len(rows)
    print(f"\n{n} pairs ({len(failures)} failed)")
    for a, b, message in failures[:6]:
        print(f"  failed {a} <- {b}: {message}")
    if not n:
        return {}

    def rates(subset, kind):
        if not subset:
            return None
        r = [p[kind] for p in subset]
        return {"pairs": len(subset), "as_source": float(np.mean([x["as_source"] for x in r])),
                "as_input": float(np.mean([x["as_input"] for x in r])),
                "other": float(np.mean([not x["as_source"] and not x["as_input"] for x in r])),
                "source_over_input": float(np.mean([x["source_over_input"] for x in r])),
                "like_no_real_walk": float(np.mean([x["like_no_real_walk"] for x in r])),
                "median_distance": float(np.median([x["distance"] for x in r]))}

    subsets = {"all pairs": rows, "within performer group": [p for p in rows if p["within_group"]],
               "across groups": [p for p in rows if not p["within_group"]]}
    table = {name: {kind: rates(sub, kind) for kind in KINDS} for name, sub in subsets.items()}
    print("\n(targets for the output: as source >= 85 %, source over input >= 95 %, like no real walk <= 5 %)")
    header = (f"{'':24s}{'':14s}{'pairs':>6} {'as source':>10} {'as input':>9} {'other':>7} {'src>in':>7} "
              f"{'unlike real':>12} {'median d':>9}")
    print(header)
    for name, kinds in table.items():
        for kind, r in kinds.items():
            if r is None:
                continue
            print(f"{name if kind == 'output' else '':24s}{kind:14s}{r['pairs']:6d} {r['as_source']:10.1%} "
                  f"{r['as_input']:9.1%} {r['other']:7.1%} {r['source_over_input']:7.1%} "
                  f"{r['like_no_real_walk']:12.1%} {r['median_distance']:9.2f}")

    # Per (input style, source style) grid of the outputs' recognition.
    print("\noutputs recognised as source, by input style (rows) and source style (columns):")
    print("  " + " " * 10 + " ".join(f"{s[:5]:>5}" for s in STYLES))
    grid = {}
    for s in STYLES:
        cells = []
        for t in STYLES:
            sub = [p for p in rows if p["input_style"] == s and p["source_style"] == t]
            grid[f"{s}<-{t}"] = float(np.mean([p["output"]["as_source"] for p in sub])) if sub else None
            cells.append("    -" if s == t else (f"{grid[f'{s}<-{t}']:5.0%}" if sub else "     "))
        print(f"  {s:10s}" + " ".join(cells))
    recognised = {}
    for p in rows:
        recognised[p["output"]["recognised"]] = recognised.get(p["output"]["recognised"], 0) + 1
    print("  outputs recognised as: " + ", ".join(
        f"{k} {v}" for k, v in sorted(recognised.items(), key=lambda kv: -kv[1])))

    diagnostics = feature_diagnostics(rows, real)
    closing = closure_summary(rows)
    for p in rows:   # JSON-ready closure rows
        p["closure"] = {"alone": {g: list(v) for g, v in p["closure"]["alone"].items()},
                        "greedy": [(g, list(p["_greedy"][k])) for k, g in enumerate(closing["order"])]}
        del p["_greedy"]
    return {"table": table, "grid": grid, "recognised_as": recognised, "feature_diagnostics": diagnostics,
            "closure": {k: v for k, v in closing.items()}}


def feature_diagnostics(rows: list, real: Real) -> dict:
    X2 = np.vstack([real.features[n] for n in real.names2])
    y2 = np.concatenate([[real.style[n]] * len(real.features[n]) for n in real.names2])
    reference = circular_mean(X2, PERIODS)
    Z2 = encode(X2, reference)
    total = np.nanvar(Z2, axis=0)
    within_style = sum(np.nansum((Z2[y2 == s] - np.nanmean(Z2[y2 == s], axis=0)) ** 2, axis=0)
                       for s in STYLES) / len(Z2)
    r2 = 1 - within_style / np.where(total > 0, total, 1)
    takes = list(real.features)
    encoded_takes = {t: encode(real.features[t], reference) for t in takes}
    within_take = np.sqrt(sum(np.nansum((z - np.nanmean(z, axis=0)) ** 2, axis=0) for z in encoded_takes.values())
                          / sum(len(z) for z in encoded_takes.values()))
    ranges = np.array([[np.nanmin(z, axis=0), np.nanmax(z, axis=0)] for z in encoded_takes.values()])  # (T, 2, 20)
    out = {}
    print("\nper-feature diagnostics of the outputs over all pairs (src/in: the source and input themselves):")
    print(f"  {'feature':16s} {'style R2':>8} {'nearer src':>10} {'carried':>8} {'(pairs)':>7} {'outside':>8}"
          f" {'d2 share':>8} {'ts nearer':>9} {'ts carried':>10}")
    for i, f in enumerate(FEATURES):
        period = PERIODS[i]
        vals = {k: np.array([p[k]["features"][i] for p in rows]) for k in KINDS}
        d_src = np.abs(wrap(vals["output"] - vals["source"], period))
        d_in = np.abs(wrap(vals["output"] - vals["input"], period))
        gap = wrap(vals["source"] - vals["input"], period)
        moved = wrap(vals["output"] - vals["input"], period)
        use = np.abs(gap) > 0.5 * within_take[i]
        carried = float(np.median(moved[use] / gap[use])) if use.any() else float("nan")
        ts_moved = wrap(vals["time scaling"] - vals["input"], period)
        ts_carried = float(np.median(ts_moved[use] / gap[use])) if use.any() else float("nan")
        ts_nearer = float(np.mean(np.abs(wrap(vals["time scaling"] - vals["source"], period)) < np.abs(ts_moved)))
        encoded = encode(vals["output"], reference[i], period)
        inside = (encoded[:, None] >= ranges[None, :, 0, i]) & (encoded[:, None] <= ranges[None, :, 1, i])
        outside = float(np.mean(~inside.any(axis=1)))
        share = float(np.median([p["output"]["d2_share"][i] for p in rows]))
        out[f] = {"style_r2": float(r2[i]), "d2_share": share, "nearer_source": float(np.mean(d_src < d_in)),
                  "carried": carried,
                  "carried_pairs": int(use.sum()), "outside_every_take": outside,
                  "time_scaling_nearer_source": ts_nearer, "time_scaling_carried": ts_carried}
        print(f"  {f:16s} {r2[i]:8.2f} {out[f]['nearer_source']:10.0%} {carried:8.2f} {int(use.sum()):7d} "
              f"{outside:8.0%} {share:8.0%} {ts_nearer:9.0%} {ts_carried:10.2f}")
    return out


def closure_summary(rows: list) -> dict:
    """Each group alone, then groups added greedily, with the outputs' as-source and source-over-input rates."""
    names = list(GROUPS)
    alone = {g: (float(np.mean([p["closure"]["alone"][g][0] for p in rows])),
                 float(np.mean([p["closure"]["alone"][g][1] for p in rows]))) for g in names}
    base = (float(np.mean([p["output"]["as_source"] for p in rows])),
            float(np.mean([p["output"]["source_over_input"] for p in rows])))
    chosen, remaining, steps = [], list(names), []
    for p in rows:
        p["_greedy"] = []
    while remaining:
        best, best_rate, best_verdicts = None, None, None
        for g in remaining:
            verdicts = [p["closure"]["verdict"](chosen + [g]) for p in rows]
            rate = (float(np.mean([v[0] for v in verdicts])), float(np.mean([v[1] for v in verdicts])))
            if best_rate is None or rate > best_rate:
                best, best_rate, best_verdicts = g, rate, verdicts
        chosen.append(best)
        remaining.remove(best)
        steps.append((best, best_rate))
        for p, v in zip(rows, best_verdicts):
            p["_greedy"].append(v)
    print("\nclosure: the outputs' feature groups set to the source itself's values, then reclassified")
    print(f"  {'':34s}{'as source':>10} {'src>in':>8}")
    print(f"  {'the outputs as they are':34s}{base[0]:10.1%} {base[1]:8.1%}")
    print("  each group alone:")
    for g in sorted(names, key=lambda g: -alone[g][0]):
        print(f"    {g + ' (' + ', '.join(GROUPS[g]) + ')':60.60s} {alone[g][0]:8.1%} {alone[g][1]:8.1%}")
    print("  groups added greedily (cumulative):")
    for k, (g, rate) in enumerate(steps, 1):
        print(f"    {k}. + {g:30s}{rate[0]:8.1%} {rate[1]:8.1%}")
    return {"base": base, "alone": alone, "greedy": steps, "order": chosen}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--method", default="natural", choices=list(METHODS), help="bench_naturalness.METHODS")
    parser.add_argument("--options", help="JSON object of TransferOptions fields, over the method's")
    parser.add_argument("--pairs", type=int, default=2, help=f"take pairs per ordered style pair (1-{len(TAKE_PAIRS)})")
    parser.add_argument("--limit", type=int, help="only the first N pairs (a quick look)")
    parser.add_argument("--bandai", default="data", choices=("reference", "data", "classes", "none"),
                        help="shared/data/bandai as extra within-class data and real walks an output may be near "
                             "(data, the default), only as the latter (reference), as extra classes, or left out")
    parser.add_argument("--shrinkage", type=float, help="fixed shrinkage (default: chosen by leave one take out)")
    parser.add_argument("--contact-speed", type=float, default=style_features.CONTACT_SPEED,
                        help="the contact rule's speed bound, leg lengths per second (a robustness check)")
    parser.add_argument("--measure", action="store_true", help="transfer with measure=True (same output motion)")
    parser.add_argument("--json", help="write every figure and per-pair row to this file")
    args = parser.parse_args()
    if not 1 <= args.pairs <= len(TAKE_PAIRS):
        parser.error(f"--pairs must be within 1-{len(TAKE_PAIRS)}")
    if not DATA2.is_dir():
        print(f"no real walks at {DATA2}: nothing to measure (skipped)")
        return
    style_features.CONTACT_SPEED = args.contact_speed
    run(args)


if __name__ == "__main__":
    main()
