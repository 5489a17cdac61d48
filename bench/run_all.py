"""Run every benchmark in bench/ in turn (what `make bench` calls).

    .venv/bin/python bench/run_all.py [--only keytimes,path]

Each bench/bench_*.py runs as its own subprocess with this interpreter (the venv's python
under `make bench`), one after the other (they time things, so never in parallel), with its
output passed straight through, with its default arguments (run a script alone for its
options). Exits 1 when any of them failed, after running the rest.
"""
from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

BENCH = Path(__file__).resolve().parent
ROOT = BENCH.parent
# The cheap ones first, so a broken set-up shows up before the long runs.
ORDER = ("bench_keytimes", "bench_path", "bench_transfer", "bench_bvh", "bench_service")


def benchmarks(only: list[str] | None = None) -> list[Path]:
    """The bench_*.py scripts in ORDER (any others after them, by name), optionally filtered."""
    found = {path.stem: path for path in BENCH.glob("bench_*.py")}
    names = [name for name in ORDER if name in found] + sorted(set(found) - set(ORDER))
    if only:
        wanted = {name if name.startswith("bench_") else f"bench_{name}" for name in only}
        unknown = wanted - set(found)
        if unknown:
            raise SystemExit(f"run_all: no such benchmark: {', '.join(sorted(unknown))} "
                             f"(have: {', '.join(names)})")
        names = [name for name in names if name in wanted]
    return [found[name] for name in names]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", default="", help="comma-separated benchmarks to run (e.g. bvh,path)")
    args = parser.parse_args(argv)
    scripts = benchmarks([name.strip() for name in args.only.split(",") if name.strip()])
    results = []
    for script in scripts:
        print(f"\n===== {script.name} =====", flush=True)
        started = time.perf_counter()
        code = subprocess.call([sys.executable, str(script)], cwd=ROOT)
        elapsed = time.perf_counter() - started
        results.append((script.name, code, elapsed))
        print(f"===== {script.name}: {'ok' if code == 0 else f'FAILED (exit {code})'} in {elapsed:.1f} s =====",
              flush=True)
    print("\nsummary:")
    for name, code, elapsed in results:
        print(f"  {name:<20} {'ok' if code == 0 else f'FAILED (exit {code})':<16} {elapsed:7.1f} s")
    failed = [name for name, code, _ in results if code != 0]
    if failed:
        print(f"run_all: {len(failed)} of {len(results)} benchmarks failed: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
