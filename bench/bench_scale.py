"""Scale-out benchmark: API processes and `locomotion worker`s on loopback, with PostgreSQL and Redis.

    .venv/bin/python bench/bench_scale.py [--jobs 12] [--repeat 60] [--rounds 3] [--clients 32] [--seconds 10]

Needs PostgreSQL and Redis (LOCOMOTION_TEST_DATABASE_URL, LOCOMOTION_TEST_BROKER_URL; defaults
127.0.0.1); every run uses its own schema and Redis prefix and drops them at the end.

0. The machine's own ceiling: two plain CPU-bound processes (no project code: a pure-Python loop, and
   a numpy loop on one thread) alone and side by side; ceiling = 2 x (time alone) / (time side by
   side), the most any two-process speed-up can reach here.
1. Throughput: `--jobs` cycle jobs (`--repeat` repeats of a real walk) submitted at once, timed from
   the first job row's created_at to the last one's finished_at, with the embedded pool (1 and 2
   processes) and with one and two workers of one job at a time each, all four up at once and run in
   turn for `--rounds` rounds, each round with the ceiling measured again; the speed-ups (medians of
   the rounds) are reported beside the ceiling and as a fraction of it, with the CPU seconds each
   process group used meanwhile (the API process (embedded: with its pool), worker main processes,
   pool processes, PostgreSQL, Redis, this client, everything else on the machine).
   Target: two workers >= 1.7x one worker.
2. Queue latency: submit to running (the job row's started_at - created_at) of single small jobs
   on an idle worker, one after another. Target: p50 < 50 ms.
3. Two API processes, `--clients` concurrent clients reading clips (metadata and BVH, 10 requests
   per second each on a fixed schedule, latency counted from the scheduled time) and uploading a
   clip every second or so, while two workers run jobs all the time. Target: p99 read < 50 ms, no errors.
"""
from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "tests" / "service" / "e2e"))
sys.path.insert(0, str(ROOT / "tests"))  # first: `conftest` is tests/conftest.py

from conftest import TEST_BROKER_URL, TEST_DATABASE_URL, services_unreachable  # noqa: E402
from e2e_support import Namespaces, Server, Worker, distributed_env, new_session, upload  # noqa: E402

from locomotion_service.config import Settings  # noqa: E402
from locomotion_service.storage.store import Store  # noqa: E402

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
        """The installation's store, read from this process (embedded: the SQLite file of its data directory)."""
        return Store(Settings.from_env(data_dir=self.data_dir, database_url=self.env.get("LOCOMOTION_DATABASE_URL", ""),
                                       database_schema=self.env.get("LOCOMOTION_DATABASE_SCHEMA", "")), pool_size=1)


def run_jobs(client: httpx.Client, session_id: str, bodies: list[dict], timeout: float = 600,
             poll: float = 0.02) -> tuple[float, list]:
    """Submit all, wait for all; (seconds from the first submit to the last end seen, the final documents).
    One list request per `poll` seconds (not one per job: 12 jobs polled every 20 ms kept the API process
    busy on a core the jobs needed)."""
    start = time.perf_counter()
    ids = []
    for body in bodies:
        answer = client.post(f"/v1/sessions/{session_id}/jobs", json=body)
        answer.raise_for_status()
        ids.append(answer.json()["id"])
    pending, final = set(ids), {}
    while pending and time.perf_counter() - start < timeout:
        listing = client.get(f"/v1/sessions/{session_id}/jobs", params={"limit": 1000}).json()["items"]
        for job in listing:
            if job["id"] in pending and job["status"] in DONE:
                final[job["id"]] = job
                pending.discard(job["id"])
        if pending:
            time.sleep(poll)
    return time.perf_counter() - start, [final.get(job_id) for job_id in ids]


# --- the machine's own two-process ceiling ---------------------------------------------------------
CEILING_LOOPS = {
    "python": "x = 0\nfor i in range({n}):\n    x += i * i % 7\n",
    "numpy": "import numpy as np\na = np.random.default_rng(0).random((200, 1000))\n"
             "for _ in range({n}):\n    a = np.sin(a) * 0.5 + np.cos(a.T).T * 0.5\n",
}
CEILING_SIZES = {"python": 12_000_000, "numpy": 300}
_TIMED = ("import time, sys\nt, c = time.perf_counter(), time.process_time()\n{body}"
          "print(time.perf_counter() - t, time.process_time() - c)\n")


def _timed_processes(kind: str, count: int) -> list[tuple[float, float]]:
    """Start `count` plain processes of the loop at once; each one's (wall, CPU) seconds."""
    code = _TIMED.format(body=CEILING_LOOPS[kind].format(n=CEILING_SIZES[kind]))
    env = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    processes = [subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, env=env)
                 for _ in range(count)]
    return [tuple(float(v) for v in process.communicate()[0].split()) for process in processes]


def machine_ceiling(rounds: int = 3) -> dict:
    """Two-process ceiling of this machine: 2 x median(alone) / median(side by side), per loop kind."""
    figures = {}
    for kind in CEILING_LOOPS:
        alone, pair, cpu_alone, cpu_pair = [], [], [], []
        for _ in range(rounds):
            (wall, cpu), = _timed_processes(kind, 1)
            alone.append(wall)
            cpu_alone.append(cpu)
            both = _timed_processes(kind, 2)
            pair.append(max(wall for wall, _ in both))
            cpu_pair.extend(cpu for _, cpu in both)
        figures[kind] = {"alone_s": round(float(np.median(alone)), 2), "side_by_side_s": round(float(np.median(pair)), 2),
                         "cpu_alone_s": round(float(np.median(cpu_alone)), 2),
                         "cpu_side_by_side_s": round(float(np.median(cpu_pair)), 2),
                         "ceiling": round(2 * float(np.median(alone)) / float(np.median(pair)), 2)}
    return figures


# --- CPU seconds per process group while the jobs run ----------------------------------------------
def _processes() -> dict[int, tuple[int, str, float]]:
    """pid -> (parent pid, command name, CPU seconds so far) of every process of the machine."""
    tick = os.sysconf("SC_CLK_TCK")
    out = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            raw = Path(f"/proc/{entry}/stat").read_text()
        except OSError:
            continue
        name = raw[raw.index("(") + 1:raw.rindex(")")]
        fields = raw[raw.rindex(")") + 2:].split()
        out[int(entry)] = (int(fields[1]), name, (int(fields[11]) + int(fields[12])) / tick)
    return out


def _machine_cpu() -> tuple[float, float]:
    """CPU seconds the whole machine spent busy so far (all cores), and the seconds the hypervisor kept
    its virtual CPUs from running ("steal": another guest had the physical core), from /proc/stat."""
    values = [int(v) for v in Path("/proc/stat").read_text().split("\n", 1)[0].split()[1:]]
    user, nice, system, _idle, _iowait, irq, softirq, steal = (values + [0] * 8)[:8]
    tick = os.sysconf("SC_CLK_TCK")
    return (user + nice + system + irq + softirq) / tick, steal / tick


class CpuUse:
    """CPU seconds of each process group of an installation between `start()` and `stop()`."""

    def __init__(self, installation: "Installation"):
        self.installation = installation

    def _groups(self, table: dict) -> dict[str, set[int]]:
        children: dict[int, set[int]] = {}
        for pid, (parent, _, _) in table.items():
            children.setdefault(parent, set()).add(pid)

        def tree(root: int) -> set[int]:
            found, todo = set(), [root]
            while todo:
                pid = todo.pop()
                found.add(pid)
                todo.extend(children.get(pid, ()))
            return found

        apis = set().union(*(tree(api.process.pid) for api in self.installation.apis))
        mains = {worker.process.pid for worker in self.installation.workers}
        pools = set().union(set(), *(tree(pid) - {pid} for pid in mains))
        groups = {"api_processes": apis, "worker_main_processes": mains, "worker_pool_processes": pools,
                  "postgresql": {p for p, (_, name, _) in table.items() if name.startswith("postgres")},
                  "redis": {p for p, (_, name, _) in table.items() if name.startswith("redis")},
                  "bench_client": {os.getpid()}}
        taken = set().union(*groups.values())
        groups["everything_else"] = set(table) - taken
        return groups

    def start(self) -> None:
        self.before, self.machine = _processes(), _machine_cpu()
        self.wall = time.perf_counter()

    def stop(self) -> dict:
        after = _processes()
        groups = self._groups(after)
        use = {name: round(sum(after[p][2] - self.before.get(p, (0, "", 0.0))[2] for p in pids if p in after), 2)
               for name, pids in groups.items()}
        busy, steal = _machine_cpu()
        use["machine_busy"] = round(busy - self.machine[0], 2)
        use["machine_steal"] = round(steal - self.machine[1], 2)
        # Busy time no process alive at the end accounts for: processes that came and went meanwhile.
        use["short_lived_processes"] = round(use["machine_busy"] - sum(use[name] for name in groups), 2)
        use["wall_s"] = round(time.perf_counter() - self.wall, 2)
        use["load_average_1min"] = round(os.getloadavg()[0], 2)
        return use


def pool_threads(installation: "Installation") -> dict:
    """Threads of each job process, and its numeric libraries' thread settings (they should say 1)."""
    table = _processes()
    roots = [w.process.pid for w in installation.workers] or [a.process.pid for a in installation.apis]
    out = {}
    for pid, (parent, name, _) in table.items():
        if parent in roots and (installation.workers or "python" in name):
            try:
                environ = Path(f"/proc/{pid}/environ").read_bytes().split(b"\0")
                threads = len(os.listdir(f"/proc/{pid}/task"))
            except OSError:
                continue
            blas = next((v.split(b"=", 1)[1].decode() for v in environ if v.startswith(b"OPENBLAS_NUM_THREADS=")), None)
            out[str(pid)] = {"threads": threads, "OPENBLAS_NUM_THREADS": blas}
    return out


def wait_workers_ready(installation: Installation, timeout: float = 60) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if all("ready." in worker.log() for worker in installation.workers):
            return
        time.sleep(0.1)
    raise RuntimeError("workers did not come up")


def _batch(installation: "Installation", session_id: str, client: httpx.Client, clip_id: str, jobs: int,
           repeat: int) -> dict:
    """One timed batch of `jobs` cycle jobs on an installation: jobs/s from the job rows' own times."""
    cpu = CpuUse(installation)
    cpu.start()
    seconds, done = run_jobs(client, session_id, [{"kind": "cycle", "input": clip_id, "repeat": repeat}] * jobs, poll=0.2)
    cpu_use = cpu.stop()
    assert all(job and job["status"] == "succeeded" for job in done), done
    store = installation.store()
    rows = [store.get_job_any(job["id"]) for job in done]
    store.close()
    # The database's own times: from the first job queued to the last one finished.
    span = max(r["finished_at"] for r in rows) - min(r["created_at"] for r in rows)
    figures = {"seconds": round(span, 2), "jobs_per_second": round(jobs / span, 3), "client_seconds": round(seconds, 2),
               "mean_job_seconds": round(float(np.mean([r["finished_at"] - r["started_at"] for r in rows])), 3),
               "cpu_seconds": cpu_use}
    if installation.workers:
        # "host:worker/pool": the jobs each `locomotion worker` ran, whichever of its pool processes ran them.
        figures["jobs_per_worker"] = sorted(Counter(row["worker"].rsplit("/", 1)[0] for row in rows).values())
    return figures


def throughput(workdir: Path, namespaces: Namespaces, jobs: int, repeat: int, rounds: int) -> dict:
    """Every round runs one batch on each set-up in turn, and measures the machine's ceiling right then:
    under a load that comes and goes (other work on the machine), the set-ups and the ceiling see the
    same machine. Medians over the rounds."""
    configs = [("embedded_pool_1", None, 0, 1), ("embedded_pool_2", None, 0, 2),
               ("one_worker", namespaces, 1, 1), ("two_workers", namespaces, 2, 1)]
    runs: dict[str, list[dict]] = {label: [] for label, *_ in configs}
    ceilings: list[dict] = []
    with contextlib.ExitStack() as stack:
        ready = {}
        for label, spaces, workers, pool in configs:
            installation = stack.enter_context(Installation(workdir, spaces, apis=1, workers=workers, pool=pool))
            if workers:
                wait_workers_ready(installation)
            session_id, client = new_session(installation.apis[0])
            stack.enter_context(client)
            clip = upload(client, session_id, SHARED / CLIPS[0])
            run_jobs(client, session_id, [{"kind": "cycle", "input": clip["id"], "repeat": 2}] * max(2, workers, pool))
            ready[label] = (installation, session_id, client, clip["id"])
        threads = {label: pool_threads(installation) for label, (installation, *_) in ready.items()}
        for _ in range(rounds):
            ceilings.append(machine_ceiling(rounds=1))
            for label, (installation, session_id, client, clip_id) in ready.items():
                runs[label].append(_batch(installation, session_id, client, clip_id, jobs, repeat))
    figures: dict = {"rounds": rounds, "jobs_per_batch": jobs, "repeat": repeat}
    for label, batches in runs.items():
        figures[label] = {"jobs_per_second_median": round(float(np.median([b["jobs_per_second"] for b in batches])), 3),
                          "batches": batches, "job_processes": threads[label]}
    figures["machine_ceiling"] = {kind: {"ceiling_median": round(float(np.median([c[kind]["ceiling"] for c in ceilings])), 2),
                                         "rounds": [c[kind] for c in ceilings]} for kind in CEILING_LOOPS}
    for name, one, two in (("two_workers_over_one", "one_worker", "two_workers"),
                           ("embedded_pool_2_over_1", "embedded_pool_1", "embedded_pool_2")):
        per_round = [b2["jobs_per_second"] / b1["jobs_per_second"] for b1, b2 in zip(runs[one], runs[two])]
        figures[f"speedup_{name}"] = round(float(np.median(per_round)), 2)
        figures[f"speedup_{name}_per_round"] = [round(v, 2) for v in per_round]
        for kind in CEILING_LOOPS:  # each round's speed-up against that round's ceiling
            fractions = [v / c[kind]["ceiling"] for v, c in zip(per_round, ceilings)]
            figures[f"speedup_{name}_fraction_of_{kind}_ceiling"] = round(float(np.median(fractions)), 2)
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
                    try:
                        answer = await api.get(urls[k % len(urls)])
                    except httpx.HTTPError as error:  # a connection the overloaded API dropped: an error, not a crash
                        errors.append(type(error).__name__)
                        k += 1
                        scheduled += 1.0 / rate
                        continue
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
    parser.add_argument("--rounds", type=int, default=3, help="throughput batches per set-up (medians)")
    parser.add_argument("--latency-jobs", type=int, default=20)
    parser.add_argument("--clients", type=int, default=32)
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--rate", type=float, default=10.0)
    parser.add_argument("--only", choices=["ceiling", "throughput", "latency", "reads"], action="append")
    parser.add_argument("--json", help="also write the figures here")
    args = parser.parse_args()
    reason = services_unreachable()
    if reason:
        print(f"bench_scale: {reason}", file=sys.stderr)
        return 1
    only = set(args.only or ["ceiling", "throughput", "latency", "reads"])
    namespaces = Namespaces(TEST_DATABASE_URL, TEST_BROKER_URL)
    figures: dict = {}
    try:
        with tempfile.TemporaryDirectory(prefix="bench-scale-") as tmp:
            workdir = Path(tmp)
            if "ceiling" in only:
                figures["machine_ceiling"] = machine_ceiling()
            if "throughput" in only:
                figures["throughput"] = throughput(workdir, namespaces, args.jobs, args.repeat, args.rounds)
                if args.json:  # kept should a later part fail
                    Path(args.json).write_text(json.dumps(figures, indent=2))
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
    figures["load_average_at_end"] = [round(v, 2) for v in os.getloadavg()]
    figures["targets"] = targets
    print(json.dumps(figures, indent=2))
    if args.json:
        Path(args.json).write_text(json.dumps(figures, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
