"""REST service benchmark against a real server on 127.0.0.1 (started here, stopped at the end).

    .venv/bin/python bench/bench_service.py [--clients 16] [--seconds 10] [--uploads 20] [--load transfer]

1. Reads under load: `--clients` concurrent clients read clips (metadata with analysis, and the
   BVH) for `--seconds` while two jobs run all the time (transfer jobs by default, kept topped up
   with two more queued; `--load cycle` uses long cycle jobs instead). Each client sends `--rate` requests per second on a fixed
   schedule, and latency counts from the scheduled send time (so a server that falls behind
   is charged for the wait: no coordinated omission). Target: p99 latency < 50 ms.
   `--rate 0` makes the clients send back to back instead (saturation: latency is then
   clients / throughput by construction, so only the throughput figure says something).
2. Upload and analysis of a ~1 MB clip (a synthetic 120 fps walk), one after the other on an
   idle server. Target: p50 < 300 ms.

The load is bounded: a fixed duration and request counts, loopback only. Figures go to stdout
(and to --json FILE).
"""
from __future__ import annotations

import argparse
import asyncio
import json
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests" / "service" / "e2e"))

from locomotion.io.bvh import write_bvh  # noqa: E402
from locomotion.samples.synth import synth_walk  # noqa: E402
from e2e_support import Server, new_session, upload  # noqa: E402

SHARED = ROOT.parent / "shared" / "data" / "bandai"
IN_FLIGHT = 4  # two running (one per worker) and two queued, so no worker waits for the next poll
READ_CLIPS = ["walk_normal_001.bvh", "walk_tired_001.bvh", "walk_happy_001.bvh", "walk_proud_001.bvh"]


def percentiles(values: list[float]) -> dict:
    data = np.asarray(values) * 1000.0
    return {"count": int(data.size), "p50_ms": round(float(np.percentile(data, 50)), 2),
            "p95_ms": round(float(np.percentile(data, 95)), 2), "p99_ms": round(float(np.percentile(data, 99)), 2),
            "max_ms": round(float(data.max()), 2)}


def load_job(kind: str, clips: list[dict]) -> dict:
    if kind == "cycle-small":
        return {"kind": "cycle", "input": clips[0]["id"], "repeat": 50}
    if kind == "transfer":
        return {"kind": "transfer", "input": clips[0]["id"], "timing": clips[1]["id"], "cycles": 8}
    return {"kind": "cycle", "input": clips[0]["id"], "repeat": 1000}


async def reads_under_load(server: Server, session_id: str, token: str, clips: list[dict], clients: int,
                           seconds: float, kind: str, rate: float) -> dict:
    headers = {"Authorization": f"Bearer {token}"}
    base = f"/v1/sessions/{session_id}/clips"
    urls = [(f"{base}/{c['id']}", "metadata") for c in clips] + [(f"{base}/{c['id']}/bvh", "bvh") for c in clips]
    latencies: dict[str, list[float]] = {"metadata": [], "bvh": []}
    running_samples: list[int] = []
    finished_jobs: list[str] = []
    limits = httpx.Limits(max_connections=clients + 4, max_keepalive_connections=clients + 4)
    async with httpx.AsyncClient(base_url=server.url, headers=headers, limits=limits, timeout=30) as client:
        jobs: list[str] = []

        async def top_up() -> None:
            states = []
            for job_id in list(jobs):
                job = (await client.get(f"/v1/sessions/{session_id}/jobs/{job_id}")).json()
                if job["status"] in ("succeeded", "failed", "cancelled"):
                    jobs.remove(job_id)
                    finished_jobs.append(job["status"] if job["status"] != "failed" else f"failed: {job['error']}")
                else:
                    states.append(job["status"])
            while len(jobs) < IN_FLIGHT:
                answer = await client.post(f"/v1/sessions/{session_id}/jobs", json=load_job(kind, clips))
                answer.raise_for_status()
                jobs.append(answer.json()["id"])
                states.append("queued")
            running_samples.append(states.count("running"))

        if kind != "none":
            await top_up()
            while running_samples[-1] < 2:  # measure only once both jobs really run
                await asyncio.sleep(0.1)
                await top_up()
        running_samples.clear()
        stop_at = time.perf_counter() + seconds

        async def keep_two_jobs() -> None:
            while kind != "none" and time.perf_counter() < stop_at:
                await top_up()
                await asyncio.sleep(0.1)

        async def reader(offset: int) -> None:
            k = offset
            scheduled = time.perf_counter() + (offset / clients / rate if rate else 0.0)
            while scheduled < stop_at:
                if rate:
                    await asyncio.sleep(max(0.0, scheduled - time.perf_counter()))
                else:
                    scheduled = time.perf_counter()
                url, what = urls[k % len(urls)]
                k += 1
                answer = await client.get(url)
                answer.raise_for_status()
                latencies[what].append(time.perf_counter() - scheduled)
                scheduled += 1.0 / rate if rate else 0.0

        await asyncio.gather(keep_two_jobs(), *(reader(i) for i in range(clients)))
        for job_id in jobs:
            await client.delete(f"/v1/sessions/{session_id}/jobs/{job_id}")
    every = latencies["metadata"] + latencies["bvh"]
    return {"clients": clients, "rate_per_client": rate, "seconds": seconds, "load": kind, "all": percentiles(every),
            "metadata": percentiles(latencies["metadata"]), "bvh": percentiles(latencies["bvh"]),
            "requests_per_second": round(len(every) / seconds, 1),
            "two_jobs_running_fraction": round(float(np.mean(np.asarray(running_samples) >= 2)), 3)
            if running_samples else 0.0,
            "jobs_finished": finished_jobs}


def uploads(server: Server, count: int, workdir: Path) -> dict:
    walk = synth_walk("basic", cycles=10, fps=120)
    path = workdir / "walk_1mb.bvh"
    path.write_text(write_bvh(walk.motion))
    session_id, client = new_session(server)
    times = []
    with client:
        upload(client, session_id, path)  # warm
        for _ in range(count):
            start = time.perf_counter()
            answer = client.post(f"/v1/sessions/{session_id}/clips", files={"file": (path.name, path.read_bytes())})
            times.append(time.perf_counter() - start)
            answer.raise_for_status()
            assert answer.json()["analysis"]["stances"], "the 1 MB walk should have stances"
            client.delete(f"/v1/sessions/{session_id}/clips/{answer.json()['id']}")
    return {"bytes": path.stat().st_size, "frames": walk.motion.frame_count, **percentiles(times)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clients", type=int, default=16)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--rate", type=float, default=10.0, help="requests per second per client (0: back to back)")
    parser.add_argument("--uploads", type=int, default=20)
    parser.add_argument("--load", choices=["transfer", "cycle", "cycle-small", "none"], default="transfer")
    parser.add_argument("--json", help="also write the figures here")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-service-") as tmp:
        workdir = Path(tmp)
        server = Server(workdir / "data", {"LOCOMOTION_MAX_JOBS_IN_FLIGHT": "8"}, log_path=workdir / "server.log")
        server.start()
        try:
            session_id, client = new_session(server, examples=False)
            with client:
                clips = [upload(client, session_id, SHARED / name) for name in READ_CLIPS]
            token = client.headers["authorization"].split(" ", 1)[1]
            figures = {"upload_1mb": uploads(server, args.uploads, workdir),
                       "reads_under_load": asyncio.run(reads_under_load(server, session_id, token, clips,
                                                                        args.clients, args.seconds, args.load,
                                                                        args.rate))}
        finally:
            server.stop()
    reads, up = figures["reads_under_load"], figures["upload_1mb"]
    figures["targets"] = {"reads_p99_under_50ms": reads["all"]["p99_ms"] < 50,
                          "upload_p50_under_300ms": up["p50_ms"] < 300}
    print(json.dumps(figures, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
