"""BVH read/write and forward-kinematics benchmark on a ~50 MB file of real MOTION rows.

    .venv/bin/python bench/bench_bvh.py [--size-mb 50] [--clip PATH] [--skip-packages]

Builds the file in a temporary folder (never in the repo) by repeating the MOTION rows of a
shared clip, then times side by side in one run: numpy.fromstring on the MOTION text, our
read_bvh, and the PyPI packages `bvh` and `bvhio` (the `bench` extra), each parsing to a
usable frames array. Peak memory of read_bvh is measured in a fresh subprocess.
"""
from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from locomotion import read_bvh, write_bvh  # noqa: E402
from locomotion.core.kinematics import forward_kinematics, global_pose  # noqa: E402

DEFAULT_CLIP = ROOT.parent / "shared" / "data" / "bandai" / "walk_not-confident_001.bvh"

# Runs in a fresh interpreter: peak RSS above the post-import baseline, and numpy's peak
# allocation as tracemalloc sees it (numpy reports its buffers to tracemalloc).
_MEMORY_PROBE = r"""
import json, resource, sys, tracemalloc
import numpy as np
from locomotion import read_bvh
def rss_kb():
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmHWM:"):
                return int(line.split()[1])
base = rss_kb()
tracemalloc.start()
motion = read_bvh(sys.argv[1])
traced_peak = tracemalloc.get_traced_memory()[1]
tracemalloc.stop()
print(json.dumps({"rss_before": base * 1024, "rss_peak": rss_kb() * 1024, "traced_peak": traced_peak,
                  "frames": motion.frame_count}))
"""


def build_file(clip: Path, target_bytes: int, folder: Path) -> tuple[Path, int]:
    """Repeat the clip's MOTION rows until the file reaches target_bytes; returns path and frames."""
    text = clip.read_text()
    header, motion = text.split("MOTION", 1)
    lines = motion.strip().splitlines()
    frame_time_line = next(line for line in lines if line.lower().startswith("frame time"))
    rows = [line.strip() for line in lines[lines.index(frame_time_line) + 1:] if line.strip()]
    row_bytes = sum(len(r) + 1 for r in rows) / len(rows)
    frames = int(target_bytes / row_bytes)
    repeats = -(-frames // len(rows))
    body = "\n".join((rows * repeats)[:frames]) + "\n"
    path = folder / "bench.bvh"
    path.write_text(f"{header}MOTION\nFrames: {frames}\n{frame_time_line}\n{body}")
    return path, frames


def timed(function, repeats: int = 1):
    """Best wall time of `repeats` calls, and the last result."""
    best, result = float("inf"), None
    for _ in range(repeats):
        start = time.perf_counter()
        result = function()
        best = min(best, time.perf_counter() - start)
    return best, result


def read_with_bvh_package(path: Path) -> np.ndarray:
    from bvh import Bvh
    mocap = Bvh(path.read_text())
    return np.array(mocap.frames, dtype=np.float64)


def read_with_bvhio(path: Path) -> list:
    import bvhio
    container = bvhio.readAsBvh(str(path))
    # bvhio's usable result is one list of Pose keyframes per joint.
    return [joint.Keyframes for joint, _, _ in container.Root.layout()]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--size-mb", type=float, default=50.0)
    parser.add_argument("--clip", type=Path, default=DEFAULT_CLIP)
    parser.add_argument("--repeats", type=int, default=3, help="repeats of the fast readers (best time kept)")
    parser.add_argument("--skip-packages", action="store_true", help="leave out the slow bvh/bvhio packages")
    parser.add_argument("--json", type=Path, help="also write the figures to this JSON file")
    args = parser.parse_args()
    if not args.clip.is_file():
        print(f"clip not found: {args.clip}", file=sys.stderr)
        return 1

    with tempfile.TemporaryDirectory() as folder:
        path, frames = build_file(args.clip, int(args.size_mb * 1e6), Path(folder))
        data = path.read_bytes()
        size = len(data)
        # The same text numpy.fromstring gets: everything after the Frame Time line.
        time_at = data.index(b"Frame Time")
        motion_text = data[data.index(b"\n", time_at) + 1:]
        del data
        figures: dict = {"file_bytes": size, "frames": frames, "clip": args.clip.name}

        t_numpy, values = timed(lambda: np.fromstring(motion_text, dtype=np.float64, sep=" "), args.repeats)
        t_ours, motion = timed(lambda: read_bvh(path), args.repeats)
        assert motion.channels.size == values.size and np.array_equal(motion.channels.ravel(), values)
        del values, motion_text
        figures.update(numpy_fromstring_s=t_numpy, read_bvh_s=t_ours)
        if not args.skip_packages:
            t_bvh, frames_bvh = timed(lambda: read_with_bvh_package(path))
            assert frames_bvh.shape == motion.channels.shape
            del frames_bvh
            t_bvhio, keyframes = timed(lambda: read_with_bvhio(path))
            assert len(keyframes[0]) == frames
            del keyframes
            figures.update(bvh_package_s=t_bvh, bvhio_s=t_bvhio)

        probe = subprocess.run([sys.executable, "-c", _MEMORY_PROBE, str(path)], capture_output=True,
                               text=True, check=True, cwd=ROOT)
        memory = json.loads(probe.stdout)
        figures.update(peak_rss_increase_bytes=memory["rss_peak"] - memory["rss_before"],
                       peak_rss_bytes=memory["rss_peak"], tracemalloc_peak_bytes=memory["traced_peak"])

        sk = motion.skeleton
        joint_frames = motion.frame_count * sk.joint_count
        rotations, translations = motion.rotations, motion.translations
        # FK is cheap and the machine is shared: more repeats make its best time steadier.
        t_fk, _ = timed(lambda: forward_kinematics(sk, rotations, translations), max(5, args.repeats))
        fresh = lambda: motion.with_channels(motion.channels)  # noqa: E731  (no cached rotations)
        t_pose, _ = timed(lambda: global_pose(fresh()), max(5, args.repeats))
        t_write, text = timed(lambda: write_bvh(motion), 1)
        figures.update(joint_frames=joint_frames, fk_s=t_fk, global_pose_s=t_pose, write_bvh_s=t_write,
                       written_bytes=len(text))

    mb = size / 1e6
    print(f"file: {mb:.1f} MB, {frames} frames x {sk.channel_count} channels ({sk.joint_count} joints), "
          f"rows of {args.clip.name}")
    print(f"{'reader':<28}{'seconds':>10}{'MB/s':>10}{'vs fromstring':>16}{'read_bvh faster by':>21}")
    rows = [("numpy.fromstring", t_numpy), ("locomotion.read_bvh", t_ours)]
    if not args.skip_packages:
        rows += [("bvh 0.3 (Bvh + np.array)", figures["bvh_package_s"]), ("bvhio (readAsBvh)", figures["bvhio_s"])]
    for label, seconds in rows:
        print(f"{label:<28}{seconds:>10.3f}{mb / seconds:>10.1f}{seconds / t_numpy:>15.2f}x"
              f"{seconds / t_ours:>20.1f}x")
    rss = figures["peak_rss_increase_bytes"]
    print(f"read_bvh peak memory: RSS +{rss / 1e6:.0f} MB ({rss / size:.2f}x file), "
          f"tracemalloc peak {figures['tracemalloc_peak_bytes'] / 1e6:.0f} MB "
          f"({figures['tracemalloc_peak_bytes'] / size:.2f}x file)")
    print(f"forward_kinematics (quaternions given): {t_fk:.3f} s, {joint_frames / t_fk / 1e6:.1f} M joint-frames/s")
    print(f"global_pose (Euler channels -> global): {t_pose:.3f} s, {joint_frames / t_pose / 1e6:.1f} M joint-frames/s")
    print(f"write_bvh: {t_write:.3f} s, {len(text) / 1e6 / t_write:.1f} MB/s")
    verdicts = [("read_bvh <= 1.5x numpy.fromstring", t_ours <= 1.5 * t_numpy),
                ("read_bvh peak RSS increase < 4x file", rss < 4 * size),
                ("forward kinematics >= 5 M joint-frames/s", joint_frames / t_fk >= 5e6)]
    if not args.skip_packages:
        verdicts += [("read_bvh >= 5x faster than bvh", figures["bvh_package_s"] >= 5 * t_ours),
                     ("read_bvh >= 5x faster than bvhio", figures["bvhio_s"] >= 5 * t_ours)]
    for label, ok in verdicts:
        print(f"  [{'met' if ok else 'MISSED'}] {label}")
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
