"""End-to-end: per-job limits and failure isolation in the job workers, stopping the server, and
start-up recovery, against real servers (small limits through LOCOMOTION_* settings)."""
from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import sqlite3
import threading
import time
from pathlib import Path

import httpx
import pytest

from e2e_support import Server, new_session, upload, wait_job, wait_until

LONG_CYCLE = 1000  # repeats: a cycle job of a few seconds and a few hundred MB


def _stat(pid: int) -> list[str] | None:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return None


def children(pid: int) -> list[int]:
    """The live child processes of `pid` (the server's workers)."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            fields = _stat(int(entry.name))
            if fields and int(fields[1]) == pid and fields[0] != "Z":
                found.append(int(entry.name))
    return found


def state(pid: int) -> str | None:
    """The process state letter (R running, S sleeping, ...), None once it is gone (or a zombie)."""
    fields = _stat(pid)
    return None if fields is None or fields[0] == "Z" else fields[0]


def workers_of(server: Server, job_id: str) -> list[int]:
    """The worker processes the job was handed to, in order (from the server's log)."""
    return [int(pid) for pid in re.findall(rf"job {job_id} runs in worker process (\d+)", server.log())]


def worker_of(server: Server, job_id: str, attempt: int = 1, timeout: float = 30.0) -> int:
    """The worker process running the job's `attempt`-th run."""
    wait_until(lambda: len(workers_of(server, job_id)) >= attempt, timeout, f"job {job_id} starting run {attempt}")
    return workers_of(server, job_id)[attempt - 1]


def stopped_computing(pid: int) -> bool:
    """The process is gone, or asleep (waiting for its next job) over several samples."""
    for _ in range(3):
        if state(pid) not in (None, "S"):
            return False
        time.sleep(0.01)
    return True


def start_long(client, session_id: str, clip_id: str, repeat: int = LONG_CYCLE) -> str:
    answer = client.post(f"/v1/sessions/{session_id}/jobs", json={"kind": "cycle", "input": clip_id, "repeat": repeat})
    assert answer.status_code == 202, answer.text
    return answer.json()["id"]


def running(client, session_id: str, job_id: str) -> dict:
    return wait_job(client, session_id, job_id, until=("running", "succeeded", "failed", "cancelled"))


def long_clip(path: Path, size: int = 30 << 20) -> bytes:
    """The clip's frames repeated to about `size` bytes (a valid BVH whose analysis takes seconds)."""
    text = path.read_bytes()
    head, body = text.split(b"Frame Time:", 1)
    time_line, frames = body.split(b"\n", 1)
    lines = [line for line in frames.split(b"\n") if line.strip()]
    count = size // (len(frames) // len(lines) + 1)
    tiled = (lines * (count // len(lines) + 1))[:count]
    head = re.sub(rb"Frames:\s*\d+", b"Frames: %d" % count, head)
    return head + b"Frame Time:" + time_line + b"\n" + b"\n".join(tiled) + b"\n"


@pytest.fixture(scope="module")
def walk_path(shared_data) -> Path:
    return shared_data / "bandai" / "walk_normal_001.bvh"


def test_a_job_over_its_time_limit_fails_and_the_next_one_runs(start_server, walk_path):
    server = start_server(job_time_limit_seconds=1)
    session_id, client = new_session(server)
    clip = upload(client, session_id, walk_path)
    job = wait_job(client, session_id, start_long(client, session_id, clip["id"]), timeout=60)
    assert job["status"] == "failed" and job["error"] == "over the time limit (1 s)", job
    after = wait_job(client, session_id, start_long(client, session_id, clip["id"], repeat=1), timeout=60)
    assert after["status"] == "succeeded", after


def test_a_job_over_its_memory_limit_fails_and_the_next_one_runs(start_server, walk_path):
    server = start_server(job_memory_limit_mb=100)
    session_id, client = new_session(server)
    clip = upload(client, session_id, walk_path)
    job = wait_job(client, session_id, start_long(client, session_id, clip["id"]), timeout=60)
    assert job["status"] == "failed" and job["error"] == "over the memory limit (100 MB)", job
    after = wait_job(client, session_id, start_long(client, session_id, clip["id"], repeat=2), timeout=60)
    assert after["status"] == "succeeded", after
    log = server.log()  # the API's and, in distributed mode, the workers' logs
    assert "Traceback" not in log and "WorkerLostError" not in log, log[-3000:]


def embedded_only(service_mode: str) -> None:
    """These tests watch the API's own job processes; `locomotion worker`s are tested in test_service_scale.
    Called before a server is started: a distributed one would only be stopped again."""
    if service_mode == "distributed":
        pytest.skip("the in-process job pool only (distributed workers: tests/service/e2e/test_service_scale.py)")


@pytest.fixture(scope="module")
def pool(start_server, service_mode) -> Server:
    """A server with two job workers."""
    embedded_only(service_mode)
    return start_server(workers=2)


def test_cancel_stops_a_busy_job_within_a_second(pool, walk_path):
    session_id, client = new_session(pool)
    clip = upload(client, session_id, walk_path)
    job_id = start_long(client, session_id, clip["id"])
    assert running(client, session_id, job_id)["status"] == "running"
    worker = worker_of(pool, job_id)
    assert not stopped_computing(worker)
    cancelled_at = time.monotonic()
    answer = client.delete(f"/v1/sessions/{session_id}/jobs/{job_id}")
    assert answer.status_code == 200 and answer.json()["status"] == "cancelled"
    stopped = None
    while time.monotonic() - cancelled_at < 5:
        if stopped_computing(worker):
            stopped = time.monotonic() - cancelled_at
            break
    assert stopped is not None and stopped < 1.0, f"the worker computed on for {stopped} s"
    job = client.get(f"/v1/sessions/{session_id}/jobs/{job_id}").json()
    assert job["status"] == "cancelled" and job["result"] is None
    after = wait_job(client, session_id, start_long(client, session_id, clip["id"], repeat=1), timeout=60)
    assert after["status"] == "succeeded", after


def test_a_killed_worker_fails_only_its_own_job_which_runs_again(pool, walk_path):
    jobs = []
    for _ in range(2):  # two sessions, one long job each
        session_id, client = new_session(pool)
        clip = upload(client, session_id, walk_path)
        jobs.append((client, session_id, start_long(client, session_id, clip["id"])))
    for client, session_id, job_id in jobs:
        assert running(client, session_id, job_id)["status"] == "running"
    victim_job = jobs[0][2]
    os.kill(worker_of(pool, victim_job), signal.SIGKILL)
    finished = [wait_job(client, sid, jid, timeout=120) for client, sid, jid in jobs]
    assert [job["status"] for job in finished] == ["succeeded", "succeeded"], finished
    assert len(workers_of(pool, victim_job)) == 2, "the killed worker's job ran again, once"
    assert len(workers_of(pool, jobs[1][2])) == 1, "the other job ran on undisturbed"


def test_a_job_whose_worker_dies_twice_fails_with_the_reason(pool, walk_path):
    session_id, client = new_session(pool)
    clip = upload(client, session_id, walk_path)
    job_id = start_long(client, session_id, clip["id"])
    for attempt in (1, 2):
        worker = worker_of(pool, job_id, attempt)
        assert running(client, session_id, job_id)["status"] == "running"
        os.kill(worker, signal.SIGKILL)
    job = wait_job(client, session_id, job_id, timeout=30)
    assert job["status"] == "failed" and "died twice" in job["error"], job
    assert len(workers_of(pool, job_id)) == 2
    after = wait_job(client, session_id, start_long(client, session_id, clip["id"], repeat=1), timeout=60)
    assert after["status"] == "succeeded", after


def test_sigterm_with_a_job_running_then_orphan_files_are_removed_at_start(start_server, service_mode, walk_path):
    """SIGTERM stops the server within seconds though a job computes and an upload is being analysed
    (it is answered 503); files a killed server left without their row (planted here while it is
    down) are gone after the restart."""
    embedded_only(service_mode)
    server = start_server()
    session_id, client = new_session(server)
    clip = upload(client, session_id, walk_path)
    big = long_clip(walk_path)
    # Four long jobs for two workers: one of them is surely computing when SIGTERM comes.
    job_ids = [start_long(client, session_id, clip["id"], repeat=LONG_CYCLE) for _ in range(4)]
    assert running(client, session_id, job_ids[0])["status"] == "running"
    workers = children(server.process.pid)
    assert worker_of(server, job_ids[0]) in workers
    uploads: list[httpx.Response] = []
    sender = threading.Thread(target=lambda: uploads.append(client.post(
        f"/v1/sessions/{session_id}/clips", params={"name": "long"}, content=big, timeout=60)))
    sender.start()
    time.sleep(0.5)  # the 30 MB upload is being analysed (several seconds) when SIGTERM comes
    sent = time.monotonic()
    server.process.send_signal(signal.SIGTERM)
    server.process.wait(timeout=30)
    took = time.monotonic() - sent
    sender.join()
    assert took < 8, f"the server took {took:.1f} s to stop"
    assert uploads[0].status_code in (201, 503), uploads[0].text
    if uploads[0].status_code == 503:
        assert uploads[0].json()["type"] == "/problems/service-busy" and "stopping" in uploads[0].json()["detail"]
    # A child the server did not stop itself leaves at its parent watch's next look (every 0.5 s);
    # on a loaded machine that takes a moment longer. Computing on for nobody is what must not happen.
    wait_until(lambda: all(state(pid) is None for pid in workers), 3, "no worker outliving the server")
    # A job that was still running when the server stopped (one may finish during the graceful shutdown).
    with contextlib.closing(sqlite3.connect(server.data_dir / "locomotion.sqlite3")) as db:
        job_id = db.execute("SELECT id FROM jobs WHERE status = 'failed' ORDER BY created_at").fetchone()[0]
    assert job_id in job_ids
    folder = server.data_dir / "sessions" / session_id
    orphans = [folder / "clips" / "c_0123456789abcdef.bvh", folder / "clips" / f"{clip['id']}.tmp-1a2b3c4d",
               folder / "results" / "j_0123456789abcdef.bvh", folder / "results" / f"{job_id}.bvh"]
    for orphan in orphans:
        orphan.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(walk_path, orphan)
    again = Server(server.data_dir, server.env).start()
    try:
        assert [orphan for orphan in orphans if orphan.exists()] == []
        removed = re.search(r"removed (\d+) files with no row", again.log())
        assert removed is not None and int(removed.group(1)) >= len(orphans), again.log()
        with again.client(client.headers["authorization"].split()[1]) as fresh:
            job = fresh.get(f"/v1/sessions/{session_id}/jobs/{job_id}").json()
            assert job["status"] == "failed" and "server stopped" in job["error"], job
            assert fresh.get(f"/v1/sessions/{session_id}/clips/{clip['id']}/bvh").content == walk_path.read_bytes()
            kept = [clip["id"]] + ([uploads[0].json()["id"]] if uploads[0].status_code == 201 else [])
            assert [c["id"] for c in fresh.get(f"/v1/sessions/{session_id}/clips").json()["items"]] == kept
    finally:
        again.stop()
