"""Scale-out benchmark: API processes and `locomotion worker`s on loopback, with PostgreSQL and Redis.

    .venv/bin/python bench/bench_scale.py [--jobs 12] [--repeat 60] [--clients 32] [--seconds 10]

Needs PostgreSQL and Redis (LOCOMOTION_TEST_DATABASE_URL, LOCOMOTION_TEST_BROKER_URL; defaults
127.0.0.1); every run uses its own schema and Redis prefix and drops them at the end.

1. Throughput: `--jobs` cycle jobs (`--repeat` repeats of a real walk) submitted at once, timed from
   the first submit to the last success, with the embedded pool (1 and 2 processes) and with one and
   two workers of one job at a time each. Target: two workers >= 1.7x one worker.
2. Queue latency: submit to running (the job row's started_at - created_at) of single small jobs
   on an idle worker, one after another. Target: p50 < 50 ms.
3. Two API processes, `--clients` concurrent clients reading clips (metadata and BVH, 10 requests
   per second each on a fixed schedule, latency counted from the scheduled time) and uploading a
   clip every second or so, while two workers run jobs all the time. Target: p99 read < 50 ms, no errors.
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
sys.path.insert(0, str(ROOT / "tests" / "e2e"))
sys.path.insert(0, str(ROOT / "tests"))  # first: `conftest` is tests/conftest.py

from conftest import TEST_BROKER_URL, TEST_DATABASE_URL, services_unreachable  # noqa: E402
from service_support import Namespaces, Server, Worker, distributed_env, new_session, upload  # noqa: E402

from service.config import Settings  # noqa: E402
from service.store import Store  # noqa: E402

SHARED = ROOT.parent / "shared" / "data" / "bandai"
CLIPS = ["walk_normal_001.bvh", "walk_tired_001.bvh", "walk_happy_001.bvh", "walk_proud_001.bvh"]
DONE = ("succeeded", "failed", "cancelled")


def percentiles(values: list[float]) -> dict:
    data = np.asarray(values) * 1000.0
    return {"count": int(data.size), "p50_ms": round(float(np.percentile(data, 50)), 2),
            "p95_ms": round(float(np.percentile(data, 95)), 2), "p99_ms": round(float(np.percentile(data, 99)), 2),
            "max_ms": round(float(data.max()), 2)}


class Installation:
    """API processes and workers of one installation (embedded when `workers` is 0)."""

    def __init__(self, workdir: Path, namespaces: Namespaces | None, apis: int, workers: int, pool: int = 1):
        self.data_dir = workdir / f"data-{apis}-{workers}-{pool}-{time.monotonic_ns()}"
        env = {"LOCOMOTION_EXAMPLES": "false", "LOCOMOTION_WORKERS": str(pool), "LOCOMOTION_MAX_JOBS_IN_FLIGHT": "64"}
        if namespaces is not None:
            env.update(distributed_env(namespaces, self.data_dir))
        self.env = env
        self.apis = [Server(self.data_dir, env, log_path=self.data_dir.with_suffix(f".api{i}.log")) for i in range(apis)]
        self.workers = [Worker(env, self.data_dir.with_suffix(f".worker{i}.log")) for i in range(workers)]

    def __enter__(self) -> "Installation":
        for api in self.apis:
            api.start()
        for worker in self.workers:
            worker.start()
        return self

    def __exit__(self, *_) -> None:
        for process in self.apis + self.workers:
            process.stop()

    def store(self) -> Store:
        return Store(Settings.from_env(data_dir=self.data_dir, database_url=self.env["LOCOMOTION_DATABASE_URL"],
                                       database_schema=self.env["LOCOMOTION_DATABASE_SCHEMA"]), pool_size=1)


def run_jobs(client: httpx.Client, session_id: str, bodies: list[dict], timeout: float = 600) -> tuple[float, list]:
    """Submit all, wait for all; (seconds from the first submit to the last end, the final documents)."""
    start = time.perf_counter()
    ids = []
    for body in bodies:
        answer = client.post(f"/v1/sessions/{session_id}/jobs", json=body)
        answer.raise_for_status()
        ids.append(answer.json()["id"])
    pending, final = set(ids), {}
    while pending and time.perf_counter() - start < timeout:
        for job_id in list(pending):
            job = client.get(f"/v1/sessions/{session_id}/jobs/{job_id}").json()
            if job["status"] in DONE:
                final[job_id] = job
                pending.discard(job_id)
        time.sleep(0.02)
    return time.perf_counter() - start, [final.get(job_id) for job_id in ids]


def wait_workers_ready(installation: Installation, timeout: float = 60) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if all("ready." in worker.log() for worker in installation.workers):
            return
        time.sleep(0.1)
    raise RuntimeError("workers did not come up")


def throughput(workdir: Path, namespaces: Namespaces, jobs: int, repeat: int) -> dict:
    figures = {}
    configs = [("embedded_pool_1", None, 0, 1), ("embedded_pool_2", None, 0, 2),
               ("one_worker", namespaces, 1, 1), ("two_workers", namespaces, 2, 1)]
    for label, spaces, workers, pool in configs:
        with Installation(workdir, spaces, apis=1, workers=workers, pool=pool) as installation:
            if workers:
                wait_workers_ready(installation)
            session_id, client = new_session(installation.apis[0])
            with client:
                clip = upload(client, session_id, SHARED / CLIPS[0])
                run_jobs(client, session_id, [{"kind": "cycle", "input": clip["id"], "repeat": 2}] * max(2, workers))
                seconds, done = run_jobs(client, session_id,
                                         [{"kind": "cycle", "input": clip["id"], "repeat": repeat}] * jobs)
            assert all(job and job["status"] == "succeeded" for job in done), done
            figures[label] = {"jobs": jobs, "seconds": round(seconds, 2), "jobs_per_second": round(jobs / seconds, 3)}
            if workers:
                store = installation.store()
                rows = [store.get_job_any(job["id"]) for job in done]
                store.close()
                by_worker: dict[str, int] = {}
                for row in rows:
                    by_worker[row["worker"].rsplit("/", 1)[0]] = by_worker.get(row["worker"].rsplit("/", 1)[0], 0) + 1
                figures[label]["jobs_per_worker"] = sorted(by_worker.values())
                figures[label]["mean_job_seconds"] = round(float(np.mean([r["finished_at"] - r["started_at"]
                                                                          for r in rows])), 2)
    figures["speedup_two_workers_over_one"] = round(figures["two_workers"]["jobs_per_second"]
                                                    / figures["one_worker"]["jobs_per_second"], 2)
    return figures


def queue_latency(workdir: Path, namespaces: Namespaces, count: int) -> dict:
    with Installation(workdir, namespaces, apis=1, workers=1) as installation:
        wait_workers_ready(installation)
        store = installation.store()
        session_id, client = new_session(installation.apis[0])
        with client:
            clip = upload(client, session_id, SHARED / CLIPS[0])
            run_jobs(client, session_id, [{"kind": "cycle", "input": clip["id"], "repeat": 1}])  # warm
            waits = []
            for _ in range(count):
                _, (job,) = run_jobs(client, session_id, [{"kind": "cycle", "input": clip["id"], "repeat": 1}])
                row = store.get_job_any(job["id"])
                waits.append(row["started_at"] - row["created_at"])
        store.close()
    return {"submit_to_running": percentiles(waits)}


async def reads_with_two_apis(installation: Installation, clients: int, seconds: float, rate: float) -> dict:
    a, b = installation.apis
    session_id, client = new_session(a)
    token = client.headers["authorization"].split(" ", 1)[1]
    with client:
        clips = [upload(client, session_id, SHARED / name) for name in CLIPS]
    base = f"/v1/sessions/{session_id}/clips"
    urls = [f"{base}/{c['id']}" for c in clips] + [f"{base}/{c['id']}/bvh" for c in clips]
    upload_bytes = (SHARED / CLIPS[1]).read_bytes()
    reads, writes, errors = [], [], []
    headers = {"Authorization": f"Bearer {token}"}
    limits = httpx.Limits(max_connections=clients + 8, max_keepalive_connections=clients + 8)
    async with httpx.AsyncClient(base_url=a.url, headers=headers, limits=limits, timeout=30) as via_a, \
            httpx.AsyncClient(base_url=b.url, headers=headers, limits=limits, timeout=30) as via_b:
        job_body = {"kind": "cycle", "input": clips[0]["id"], "repeat": 200}
        jobs: list[str] = []
        stop_at = time.perf_counter() + seconds

        async def keep_jobs_running() -> None:
            while time.perf_counter() < stop_at:
                for job_id in list(jobs):
                    if (await via_b.get(f"/v1/sessions/{session_id}/jobs/{job_id}")).json()["status"] in DONE:
                        jobs.remove(job_id)
                while len(jobs) < 4:
                    answer = await via_a.post(f"/v1/sessions/{session_id}/jobs", json=job_body)
                    if answer.status_code != 202:
                        errors.append(f"job {answer.status_code}")
                        break
                    jobs.append(answer.json()["id"])
                await asyncio.sleep(0.2)

        async def reader(index: int) -> None:
            api = (via_a, via_b)[index % 2]
            k, scheduled = index, time.perf_counter() + index / clients / rate
            while scheduled < stop_at:
                await asyncio.sleep(max(0.0, scheduled - time.perf_counter()))
                if k % 40 == 39:  # about one upload a second over all clients
                    answer = await api.post(base, params={"name": f"up{k}"}, content=upload_bytes,
                                            headers={"Content-Type": "application/octet-stream"})
                    (writes if answer.status_code == 201 else errors).append(
                        time.perf_counter() - scheduled if answer.status_code == 201 else answer.status_code)
                    if answer.status_code == 201:
                        await api.delete(f"{base}/{answer.json()['id']}")
                else:
                    answer = await api.get(urls[k % len(urls)])
                    if answer.status_code == 200:
                        reads.append(time.perf_counter() - scheduled)
                    else:
                        errors.append(answer.status_code)
                k += 1
                scheduled += 1.0 / rate

        await asyncio.gather(keep_jobs_running(), *(reader(i) for i in range(clients)))
        for job_id in jobs:
            await via_a.delete(f"/v1/sessions/{session_id}/jobs/{job_id}")
    return {"clients": clients, "rate_per_client": rate, "seconds": seconds, "reads": percentiles(reads),
            "uploads": percentiles(writes) if writes else None, "errors": errors}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=12)
    parser.add_argument("--repeat", type=int, default=60)
    parser.add_argument("--latency-jobs", type=int, default=20)
    parser.add_argument("--clients", type=int, default=32)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--rate", type=float, default=10.0)
    parser.add_argument("--only", choices=["throughput", "latency", "reads"], action="append")
    parser.add_argument("--json", help="also write the figures here")
    args = parser.parse_args()
    reason = services_unreachable()
    if reason:
        print(f"bench_scale: {reason}", file=sys.stderr)
        return 1
    only = set(args.only or ["throughput", "latency", "reads"])
    namespaces = Namespaces(TEST_DATABASE_URL, TEST_BROKER_URL)
    figures: dict = {}
    try:
        with tempfile.TemporaryDirectory(prefix="bench-scale-") as tmp:
            workdir = Path(tmp)
            if "throughput" in only:
                figures["throughput"] = throughput(workdir, namespaces, args.jobs, args.repeat)
            if "latency" in only:
                figures["queue_latency"] = queue_latency(workdir, namespaces, args.latency_jobs)
            if "reads" in only:
                with Installation(workdir, namespaces, apis=2, workers=2) as installation:
                    wait_workers_ready(installation)
                    figures["two_apis_reads"] = asyncio.run(reads_with_two_apis(installation, args.clients,
                                                                                args.seconds, args.rate))
    finally:
        namespaces.drop()
    targets = {}
    if "throughput" in figures:
        targets["two_workers_at_least_1.7x"] = figures["throughput"]["speedup_two_workers_over_one"] >= 1.7
    if "queue_latency" in figures:
        targets["queue_p50_under_50ms"] = figures["queue_latency"]["submit_to_running"]["p50_ms"] < 50
    if "two_apis_reads" in figures:
        reads = figures["two_apis_reads"]
        targets["reads_p99_under_50ms_no_errors"] = reads["reads"]["p99_ms"] < 50 and not reads["errors"]
    figures["targets"] = targets
    print(json.dumps(figures, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
