"""Mixed-load benchmark of the REST service (issue 10): a real server on 127.0.0.1, started here.

    .venv/bin/python bench/bench_load.py [--clients 32] [--seconds 60] [--rate 2] [--json OUT]

`--clients` clients, each with its own session, send `--rate` requests per second on a fixed
schedule for `--seconds` seconds: reads (a clip's metadata with its analysis, its BVH, the clip
list, a job's status; 70 %), uploads of the real clips in ../shared/data/bandai (20 %) and jobs
(cycle or transfer on the client's clips; 10 %). Latency counts from each request's scheduled
send time, so a server that falls behind is charged for the wait.

Targets: 0 errors other than 429 and 503; reads p99 < 50 ms; uploads p99 < 1 s; afterwards
every acknowledged clip reads back byte for byte, and every succeeded job's result reads back
the same as when it was first downloaded (and parses as BVH). Figures go to stdout (and --json).
"""
from __future__ import annotations

import argparse
import asyncio
import hashlib
import json
import os
import random
import re
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests" / "service" / "e2e"))

from locomotion.io.bvh import read_bvh  # noqa: E402
from e2e_support import Server  # noqa: E402

SHARED = ROOT.parent / "shared" / "data" / "bandai"
OK = {200, 201, 202, 204}
BUSY = {429, 503}


def percentiles(values: list[float]) -> dict:
    if not values:
        return {"count": 0}
    data = np.asarray(values) * 1000.0
    return {"count": int(data.size), "p50_ms": round(float(np.percentile(data, 50)), 1),
            "p95_ms": round(float(np.percentile(data, 95)), 1), "p99_ms": round(float(np.percentile(data, 99)), 1),
            "max_ms": round(float(data.max()), 1)}


def cpu_seconds(pid: int, children: bool = False) -> float:
    """CPU time of a process (with `children`: of its live child processes instead), in seconds."""
    ticks = os.sysconf("SC_CLK_TCK")
    pids = [pid]
    if children:
        pids = [int(p.name) for p in Path("/proc").iterdir() if p.name.isdigit() and _field(int(p.name), 1) == pid]
    return sum((_field(p, 11) or 0) + (_field(p, 12) or 0) for p in pids) / ticks


def _field(pid: int, index: int) -> int | None:
    try:
        return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[index])
    except (OSError, ValueError, IndexError):
        return None


def rss_mb(pid: int, field: str = "VmHWM") -> float:
    status = Path(f"/proc/{pid}/status").read_text()
    return int(re.search(rf"{field}:\s+(\d+) kB", status).group(1)) / 1024


class Client:
    """One simulated user: a session, its clips and jobs, and what the server acknowledged."""

    def __init__(self, http: httpx.AsyncClient, session_id: str, clips: dict[str, bytes], seed: int):
        self.http, self.session_id, self.files = http, session_id, clips
        self.random = random.Random(seed)
        self.clips: dict[str, str] = {}   # clip id -> sha256 of the bytes sent
        self.cyclic: list[str] = []       # the clips with a loop cycle (what a job needs)
        self.jobs: list[str] = []
        self.results: dict[str, str] = {}  # job id -> sha256 of the result when first read

    @property
    def base(self) -> str:
        return f"/v1/sessions/{self.session_id}"

    async def upload(self) -> httpx.Response:
        name = self.random.choice(sorted(self.files))
        data = self.files[name]  # read once up front: a disk read here would stall every client
        answer = await self.http.post(f"{self.base}/clips", files={"file": (name, data)})
        if answer.status_code == 201:
            clip = answer.json()
            self.clips[clip["id"]] = hashlib.sha256(data).hexdigest()
            if clip["analysis"]["cycle"] is not None:
                self.cyclic.append(clip["id"])
        return answer

    async def job(self) -> httpx.Response | None:
        if len(self.cyclic) < 2:
            return None
        first, second = self.random.sample(self.cyclic, 2)
        body = ({"kind": "cycle", "input": first, "repeat": 3} if self.random.random() < 0.5 else
                {"kind": "transfer", "input": first, "timing": second, "cycles": 2})
        answer = await self.http.post(f"{self.base}/jobs", json=body)
        if answer.status_code == 202:
            self.jobs.append(answer.json()["id"])
        return answer

    async def read(self) -> httpx.Response | None:
        choice = self.random.random()
        if self.jobs and choice < 0.25:
            job_id = self.random.choice(self.jobs)
            answer = await self.http.get(f"{self.base}/jobs/{job_id}")
            if answer.status_code == 200 and answer.json()["status"] == "succeeded" and job_id not in self.results:
                result = await self.http.get(f"{self.base}/jobs/{job_id}/result")
                if result.status_code == 200:
                    self.results[job_id] = hashlib.sha256(result.content).hexdigest()
            return answer
        if not self.clips:
            return await self.http.get(f"{self.base}/clips")
        clip_id = self.random.choice(list(self.clips))
        if choice < 0.55:
            return await self.http.get(f"{self.base}/clips/{clip_id}")
        if choice < 0.85:
            return await self.http.get(f"{self.base}/clips/{clip_id}/bvh")
        return await self.http.get(f"{self.base}/clips")


async def drive(client: Client, seconds: float, rate: float, record) -> None:
    start = time.monotonic() + client.random.random() / rate  # spread the clients' schedules
    step = 0
    while True:
        scheduled = start + step / rate
        step += 1
        if scheduled - start >= seconds:
            return
        delay = scheduled - time.monotonic()
        if delay > 0:
            await asyncio.sleep(delay)
        pick = client.random.random()
        kind = "upload" if pick < 0.2 or not client.clips else "job" if pick < 0.3 else "read"
        try:
            answer = await (client.upload() if kind == "upload" else client.job() if kind == "job" else client.read())
        except httpx.HTTPError as error:
            record(kind, None, time.monotonic() - scheduled, repr(error))
            continue
        if answer is not None:
            record(kind, answer.status_code, time.monotonic() - scheduled, answer.text[:200])


async def verify(clients: list[Client], url: str, headers_of) -> dict:
    """Every acknowledged clip and succeeded result, read back after the run."""
    clips_ok = clips_bad = results_ok = results_bad = 0
    pending_deadline = time.monotonic() + 120
    async with httpx.AsyncClient(base_url=url, timeout=60) as http:
        for client in clients:
            headers = headers_of(client)
            for clip_id, digest in client.clips.items():
                answer = await http.get(f"{client.base}/clips/{clip_id}/bvh", headers=headers)
                same = answer.status_code == 200 and hashlib.sha256(answer.content).hexdigest() == digest
                clips_ok, clips_bad = clips_ok + same, clips_bad + (not same)
            for job_id in client.jobs:  # let the queued ones finish, then read every success
                while time.monotonic() < pending_deadline:
                    job = (await http.get(f"{client.base}/jobs/{job_id}", headers=headers)).json()
                    if job["status"] not in ("queued", "running"):
                        break
                    await asyncio.sleep(0.2)
                if job["status"] != "succeeded":
                    continue
                answer = await http.get(f"{client.base}/jobs/{job_id}/result", headers=headers)
                digest = hashlib.sha256(answer.content).hexdigest()
                same = answer.status_code == 200 and client.results.get(job_id, digest) == digest
                try:
                    read_bvh(answer.content)
                except ValueError:
                    same = False
                results_ok, results_bad = results_ok + same, results_bad + (not same)
    return {"clips_read_back": clips_ok, "clips_differing": clips_bad, "results_read_back": results_ok,
            "results_differing": results_bad}


async def run(args) -> dict:
    files = {path.name: path.read_bytes() for path in sorted(SHARED.glob("*.bvh"))}
    if not files:
        raise SystemExit(f"bench_load: no clips in {SHARED}")
    data_dir = Path(tempfile.mkdtemp(prefix="bench_load_"))
    server = Server(data_dir / "data", {"LOCOMOTION_EXAMPLES": "false", "LOCOMOTION_SESSION_BURST": "1000",
                                        "LOCOMOTION_WORKERS": str(args.workers)}).start()
    try:
        samples: dict[str, list[float]] = {"read": [], "upload": [], "job": []}
        statuses: dict[str, dict[str, int]] = {"read": {}, "upload": {}, "job": {}}
        errors: list[str] = []

        def record(kind: str, status: int | None, latency: float, text: str) -> None:
            statuses[kind][str(status)] = statuses[kind].get(str(status), 0) + 1
            if status in OK:
                samples[kind].append(latency)
            elif status not in BUSY:
                errors.append(f"{kind} {status}: {text}")

        tokens: dict[str, str] = {}
        limits = httpx.Limits(max_connections=args.clients * 2, max_keepalive_connections=args.clients * 2)
        clients: list[Client] = []
        https: list[httpx.AsyncClient] = []
        for k in range(args.clients):
            answer = httpx.post(f"{server.url}/v1/sessions", params={"examples": "false"}, timeout=30).json()
            tokens[answer["id"]] = answer["token"]
            http = httpx.AsyncClient(base_url=server.url, headers={"Authorization": f"Bearer {answer['token']}"},
                                     limits=limits, timeout=60)
            https.append(http)
            clients.append(Client(http, answer["id"], files, seed=k))
        cpu_before = os.times()
        api_before = cpu_seconds(server.process.pid)
        workers_before = cpu_seconds(server.process.pid, children=True)
        load_before = os.getloadavg()
        started = time.monotonic()
        await asyncio.gather(*(drive(client, args.seconds, args.rate, record) for client in clients))
        elapsed = time.monotonic() - started
        load_after = os.getloadavg()
        api_cpu = cpu_seconds(server.process.pid) - api_before
        workers_cpu = cpu_seconds(server.process.pid, children=True) - workers_before
        for http in https:
            await http.aclose()
        checked = await verify(clients, server.url, lambda c: {"Authorization": f"Bearer {tokens[c.session_id]}"})
        requests = sum(sum(v.values()) for v in statuses.values())
        return {
            "clients": args.clients, "seconds": args.seconds, "rate_per_client": args.rate, "workers": args.workers,
            "requests": requests, "requests_per_second": round(requests / elapsed, 1),
            "read": percentiles(samples["read"]), "upload": percentiles(samples["upload"]),
            "job_submit": percentiles(samples["job"]), "statuses": statuses,
            "errors": len(errors), "first_errors": errors[:5], **checked,
            "api_peak_rss_mb": round(rss_mb(server.process.pid), 1),
            "load_average_before": [round(x, 2) for x in load_before],
            "load_average_after": [round(x, 2) for x in load_after],
            "elapsed_seconds": round(elapsed, 1), "api_cpu_seconds": round(api_cpu, 1),
            "worker_cpu_seconds": round(workers_cpu, 1),
            "bench_cpu_seconds": round(sum(os.times()[:2]) - sum(cpu_before[:2]), 1),
            "cores": len(os.sched_getaffinity(0)),
        }
    finally:
        server.stop()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clients", type=int, default=32)
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--rate", type=float, default=2.0, help="requests per second per client")
    parser.add_argument("--workers", type=int, default=2, help="job worker processes")
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    figures = asyncio.run(run(args))
    print(json.dumps(figures, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2) + "\n")
    targets = (figures["errors"] == 0 and figures["read"].get("p99_ms", 1e9) < 50
               and figures["upload"].get("p99_ms", 1e9) < 1000 and figures["clips_differing"] == 0
               and figures["results_differing"] == 0)
    print("targets met" if targets else "targets NOT met")


if __name__ == "__main__":
    main()
