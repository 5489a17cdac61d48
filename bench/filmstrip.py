"""Filmstrips of transfers, to look at: input, timing source and output side by side, frame by frame.

    .venv/bin/python bench/filmstrip.py INPUT.bvh SOURCE.bvh [-o out.png] [--options '{"pelvis": false}']
    .venv/bin/python bench/filmstrip.py --pairs bandai2 -o folder/   # one sheet for each of eight pairs

Each sheet has, per clip (input loop cycle, source loop cycle, output loop cycle), a row of side-view stick
figures (walking direction to the right, each figure at its own pelvis so the strip shows posture, not
travel; left limbs blue, right red, planted feet marked), evenly spaced over one cycle with the seam frame
drawn twice (first and last), then the curves an animator checks: each knee's bend, the pelvis's ground speed
in leg lengths per second, the pelvis height (bob) and lateral offset (sway), and the wrists' forward swing,
all over one cycle (output time normalised), so input, source and output can be compared phase by phase.
"""
from __future__ import annotations

import argparse
import json
from dataclasses import replace
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from locomotion.gait.analysis import analyse  # noqa: E402
from locomotion.gait.contact import contact_mask  # noqa: E402
from locomotion.gait.cycle import looped_track  # noqa: E402
from locomotion.gait.joints import find_hinges, signed_bend, walking_direction  # noqa: E402
from locomotion.io.bvh import read_bvh  # noqa: E402
from locomotion.timing.transfer import transfer  # noqa: E402

DATA = ROOT.parent / "shared" / "data"
FRAMES = 12
PAIRS = [("active", "exhausted"), ("exhausted", "active"), ("feminine", "masculine"), ("masculine", "elderly"),
         ("normal", "youthful"), ("youthful", "elderly"), ("elderly", "feminine"), ("normal", "exhausted")]
CHAINS = [("pelvis", "spine", "chest", "neck", "head")] + [
    tuple(f"{s}_{r}" for r in ("hip", "knee", "ankle", "toe")) for s in ("left", "right")] + [
    ("chest",) + tuple(f"{s}_{r}" for r in ("shoulder", "upper_arm", "forearm", "hand")) for s in ("left", "right")]


def _side_view(analysis, cycle):
    """(N, J, 2) positions in a side view: forward to the right, up, each frame about its own pelvis."""
    body, rig = analysis.body, analysis.rig
    positions = cycle.pose.positions
    forward = walking_direction(cycle, body)
    up = body.up
    relative = positions - positions[:, rig["pelvis"]][:, None]
    return np.stack([relative @ forward, relative @ up], axis=-1) / body.leg_length


def _curves(analysis, cycle) -> dict[str, np.ndarray]:
    body, rig = analysis.body, analysis.rig
    motion = cycle.motion
    hinges = {h.name: h for h in find_hinges(analysis.cycle.motion, rig)}
    rotations, translations = np.array(motion.rotations), np.array(motion.translations)
    out = {f"{s} knee (deg)": signed_bend(rotations, translations, hinges[f"{s}_knee"])
           for s in ("left", "right") if f"{s}_knee" in hinges}
    pelvis = looped_track(cycle.pose.positions[:, rig["pelvis"]], cycle.transform, wrap=True)
    steps = np.linalg.norm(np.diff(body.horizontal(pelvis), axis=0), axis=1)
    out["pelvis speed (L/s)"] = steps * motion.fps / body.leg_length
    forward = walking_direction(cycle, body)
    lateral = np.cross(body.up, forward)
    height = body.height(pelvis[:-1]) / body.leg_length
    out["pelvis bob (L)"] = height - height.mean()
    side = (pelvis[:-1] - pelvis[0]) @ lateral / body.leg_length
    out["pelvis sway (L)"] = side - np.linspace(0, (pelvis[-1] - pelvis[0]) @ lateral / body.leg_length, side.size)
    for s in ("left", "right"):
        hand = rig.joints.get(f"{s}_hand")
        if hand is not None:
            out[f"{s} wrist swing (L)"] = ((cycle.pose.positions[:, hand] - cycle.pose.positions[:, rig["pelvis"]])
                                           @ forward) / body.leg_length
    return out


def _planted(analysis, cycle) -> dict[str, np.ndarray]:
    rig, body = analysis.rig, analysis.body
    positions = cycle.pose.positions
    return {s: contact_mask(positions[:, rig[f"{s}_ankle"]], positions[:, rig.joints.get(f"{s}_toe", rig[f"{s}_ankle"])],
                            body, cycle.motion.fps) for s in ("left", "right")}


def sheet(input_path: Path, source_path: Path, out: Path, options: dict | None = None) -> dict:
    """Draw one sheet; returns the transfer's quality warnings."""
    clip, source = read_bvh(input_path), read_bvh(source_path)
    a, b = analyse(clip), analyse(source)
    output, report = transfer(a, [(b, 1.0)], **(options or {}))
    # The output is one loop cycle with the input cycle's ground transform (the transfer keeps it).
    out_cycle = replace(a.cycle, motion=output)
    rows = [("input " + input_path.stem, a, a.cycle), ("source " + source_path.stem, b, b.cycle),
            ("output", a, out_cycle)]
    figure = plt.figure(figsize=(22, 17))
    grid = figure.add_gridspec(len(rows) + 3, FRAMES + 1, height_ratios=[1.3] * len(rows) + [1, 1, 1])
    for r, (name, analysis, cycle) in enumerate(rows):
        view = _side_view(analysis, cycle)
        planted = _planted(analysis, cycle)
        n = cycle.frames
        picks = np.linspace(0, n, FRAMES + 1).round().astype(int) % n
        joints = analysis.rig.joints
        for k, frame in enumerate(picks):
            axes = figure.add_subplot(grid[r, k])
            for chain in CHAINS:
                idx = [joints[x] for x in chain if x in joints]
                colour = "#1f77b4" if chain[1].startswith("left") else "#d62728" if chain[1].startswith("right") else "#333"
                axes.plot(view[frame, idx, 0], view[frame, idx, 1], "-o", color=colour, markersize=2, linewidth=1.5)
            for s in ("left", "right"):
                if planted[s][frame]:
                    foot = view[frame, joints[f"{s}_ankle"]]
                    axes.plot(foot[0], foot[1] - 0.05, "^", color="#1f77b4" if s == "left" else "#d62728",
                              markersize=7)
            axes.set_xlim(-0.9, 0.9)
            axes.set_ylim(-1.25, 1.05)
            axes.set_aspect("equal")
            axes.set_xticks([])
            axes.set_yticks([])
            axes.set_title(f"{frame}/{n}", fontsize=7)
            if k == 0:
                axes.set_ylabel(name, fontsize=8)
    curves = [(_curves(an, cy), name) for name, an, cy in rows]
    keys = list(curves[0][0])
    panels = [keys[i::3] for i in range(3)]
    colours = ["#7f7f7f", "#ff7f0e", "#2ca02c"]
    for r, group in enumerate(panels):
        for g, key in enumerate(group):
            axes = figure.add_subplot(grid[len(rows) + r, g * 4:(g + 1) * 4 + (1 if g == 2 else 0)])
            for (values, name), colour in zip(curves, colours):
                if key in values:
                    v = values[key]
                    axes.plot(np.arange(v.size) / v.size, v, color=colour, label=name, linewidth=1.6)
            axes.set_title(key, fontsize=9)
            axes.tick_params(labelsize=7)
            if r == 0 and g == 0:
                axes.legend(fontsize=7)
    warnings = (report.get("quality") or {}).get("warnings", [])
    figure.suptitle(f"{input_path.stem} re-timed by {source_path.stem}\n" + "\n".join(warnings[:6]), fontsize=10)
    out.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(out, dpi=70)
    plt.close(figure)
    return {"warnings": warnings, "pelvis": report.get("pelvis")}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("clips", nargs="*", type=Path)
    parser.add_argument("-o", "--out", type=Path, default=Path("filmstrip.png"))
    parser.add_argument("--pairs", choices=["bandai2"], help="eight pairs of different styles (takes 1 and 2)")
    parser.add_argument("--options", default="{}", help="JSON transfer options")
    args = parser.parse_args(argv)
    options = json.loads(args.options)
    if args.pairs:
        for a, b in PAIRS:
            path = args.out / f"{a}_by_{b}.png"
            info = sheet(DATA / "bandai2" / f"walk_{a}_001.bvh", DATA / "bandai2" / f"walk_{b}_002.bvh", path, options)
            print(path, info["warnings"])
        return 0
    if len(args.clips) != 2:
        parser.error("give INPUT.bvh SOURCE.bvh, or --pairs")
    info = sheet(args.clips[0], args.clips[1], args.out, options)
    print(args.out, info["warnings"])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
