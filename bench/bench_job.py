"""Transfer-job latency: submit to done, on two clips analysed at upload (10 s at 120 fps each).

    .venv/bin/python bench/bench_job.py [--jobs 9] [--json out.json]

Starts the embedded service on 127.0.0.1 (SQLite in a temp folder, one job worker), uploads two
shared walks resampled to 120 fps and cut or looped to 10 s (walk_not-confident and walk_sad, as
bench_transfer does), waits until both are analysed, then submits `--jobs` transfer jobs one after
the other and times each from the POST to the job document saying "succeeded" (polled every 5 ms).
The first job is a warm-up and not counted. Issue 19's target: at most 0.6x the time the code
before it took (run this file from both checkouts on an idle machine and compare the medians).

The script runs against older checkouts too (the test helpers and library modules have moved).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))
for helpers, module in (("tests/service/e2e", "e2e_support"), ("tests/e2e", "service_support")):
    if (ROOT / helpers / f"{module}.py").is_file():
        sys.path.insert(0, str(ROOT / helpers))
        break

from bench_transfer import ten_seconds  # noqa: E402
try:
    from e2e_support import Server, new_session, submit, upload  # noqa: E402
except ImportError:   # a checkout from before the service tests moved
    from service_support import Server, new_session, submit, upload  # noqa: E402

from locomotion import read_bvh, write_bvh  # noqa: E402

DATA = ROOT.parent / "shared" / "data" / "bandai"
CLIPS = ("walk_not-confident_001", "walk_sad_001")


def timed_job(client, session_id: str, body: dict, timeout: float = 60.0) -> float:
    start = time.perf_counter()
    job_id = submit(client, session_id, **body)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        status = client.get(f"/v1/sessions/{session_id}/jobs/{job_id}").json()["status"]
        if status == "succeeded":
            return time.perf_counter() - start
        if status in ("failed", "cancelled"):
            raise SystemExit(f"job {job_id} {status}")
        time.sleep(0.005)
    raise SystemExit(f"job {job_id} not done after {timeout} s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=9)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        paths = []
        for name in CLIPS:
            path = folder / f"{name}_120fps_10s.bvh"
            path.write_text(write_bvh(ten_seconds(read_bvh(DATA / f"{name}.bvh"))))
            paths.append(path)
        server = Server(folder / "data", env={"LOCOMOTION_WORKERS": "1", "LOCOMOTION_EXAMPLES": "false"}).start()
        try:
            session_id, client = new_session(server)
            clip_ids = [upload(client, session_id, path)["id"] for path in paths]
            for clip_id in clip_ids:   # the upload's analysis is done when the clip document has it
                deadline = time.monotonic() + 60
                while client.get(f"/v1/sessions/{session_id}/clips/{clip_id}").json().get("analysis") is None:
                    if time.monotonic() > deadline:
                        raise SystemExit(f"clip {clip_id} not analysed after 60 s")
                    time.sleep(0.05)
            body = {"kind": "transfer", "input": clip_ids[0], "timing": clip_ids[1]}
            times = [timed_job(client, session_id, body) for _ in range(args.jobs)][1:]
        finally:
            server.close()
    ms = np.array(times) * 1000
    figures = {"jobs": len(times), "median_ms": float(np.median(ms)), "best_ms": float(ms.min()),
               "worst_ms": float(ms.max()), "load_average": os.getloadavg()[0]}
    print(f"transfer job on two clips analysed at upload (10 s, 120 fps): median {figures['median_ms']:.0f} ms, "
          f"best {figures['best_ms']:.0f} ms, worst {figures['worst_ms']:.0f} ms over {len(times)} jobs; "
          f"load average {figures['load_average']:.1f}")
    if args.json:
        args.json.write_text(json.dumps(figures, indent=1))


if __name__ == "__main__":
    main()
