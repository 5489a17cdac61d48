"""Helpers of the end-to-end service tests: a real uvicorn process on 127.0.0.1 (random free port)."""
from __future__ import annotations

import os
import secrets
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx

ROOT = Path(__file__).resolve().parents[3]


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


class _Process:
    """A child process of a test, stopped with SIGTERM (then SIGKILL after `stop_timeout` s) or kill -9."""

    process: subprocess.Popen | None = None
    stop_timeout = 15.0

    def alive(self) -> bool:
        return self.process is not None and self.process.poll() is None

    def stop(self) -> None:
        stop_all([self])

    def _wait_stopped(self) -> None:
        try:
            self.process.wait(timeout=self.stop_timeout)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait()

    def kill9(self) -> None:
        assert self.process is not None
        os.kill(self.process.pid, signal.SIGKILL)
        self.process.wait()


def stop_all(processes: list[_Process]) -> None:
    """SIGTERM every process at once, then wait for each (a stop takes seconds; in turn they add up)."""
    live = [p for p in processes if p.alive()]
    for process in live:
        process.process.send_signal(signal.SIGTERM)
    for process in live:
        process._wait_stopped()


class Worker(_Process):
    """`locomotion worker` in a subprocess (distributed mode): runs the jobs of the queue in `env`."""

    stop_timeout = 20.0   # a worker finishes or hands back its job first

    def __init__(self, env: dict[str, str], log_path: Path, concurrency: int = 1):
        self.env = {**os.environ, **env}
        self.log_path = log_path
        self.concurrency = concurrency
        self.process: subprocess.Popen | None = None

    def start(self) -> "Worker":
        log = open(self.log_path, "ab")
        self.process = subprocess.Popen(
            [sys.executable, "-m", "locomotion.cli.main", "worker", "--concurrency", str(self.concurrency)],
            cwd=ROOT, env=self.env, stdout=log, stderr=subprocess.STDOUT)
        log.close()
        return self

    @property
    def pid(self) -> int:
        assert self.process is not None
        return self.process.pid

    def log(self) -> str:
        return self.log_path.read_text(errors="replace") if self.log_path.exists() else ""


class Server(_Process):
    """`python -m locomotion_service` in a subprocess, with its own data directory and LOCOMOTION_* settings.

    In distributed mode (`workers` given) the jobs run in those `locomotion worker` processes."""

    def __init__(self, data_dir: Path, env: dict[str, str] | None = None, log_path: Path | None = None,
                 workers: list[Worker] | None = None):
        self.data_dir = data_dir
        self.env = {**os.environ, **(env or {})}
        self.log_path = log_path or data_dir.with_suffix(".log")
        self.process: subprocess.Popen | None = None
        self.port = 0
        self.workers = workers or []

    @property
    def distributed(self) -> bool:
        return bool(self.workers)

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self, timeout: float = 90.0, attempts: int = 3) -> "Server":
        while not self._launch(timeout):
            # uvicorn binds after its start-up, so another test process may have taken the free port.
            attempts -= 1
            since_launch = self.log_path.read_bytes()[self._log_offset:].decode(errors="replace")
            if attempts == 0 or "address already in use" not in since_launch.lower():
                raise RuntimeError(f"server exited with {self.process.returncode}:\n{self.log()}")
        for worker in self.workers:
            if not worker.alive():
                worker.start()
        return self

    def _launch(self, timeout: float) -> bool:
        """Start the API process on a free port: True once it answers, False if it exited."""
        self.port = free_port()
        log = open(self.log_path, "ab")
        self._log_offset = log.tell()
        self.process = subprocess.Popen(
            [sys.executable, "-m", "locomotion_service", "--host", "127.0.0.1", "--port", str(self.port),
             "--data-dir", str(self.data_dir)], cwd=ROOT, env=self.env, stdout=log, stderr=subprocess.STDOUT)
        log.close()
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                return False
            try:
                if httpx.get(f"{self.url}/healthz", timeout=1.0).status_code == 200:
                    return True
            except httpx.HTTPError:
                pass
            time.sleep(0.1)
        raise RuntimeError(f"server did not come up in {timeout} s:\n{self.log()}")

    def close(self) -> None:
        """Stop the API process and its workers."""
        stop_all([self, *self.workers])

    def log(self) -> str:
        text = self.log_path.read_text(errors="replace") if self.log_path.exists() else ""
        return text + "".join(f"\n--- worker {i} ---\n{w.log()}" for i, w in enumerate(self.workers))

    def client(self, token: str | None = None, timeout: float = 30.0) -> httpx.Client:
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        return httpx.Client(base_url=self.url, headers=headers, timeout=timeout)


def new_session(server: Server, examples: bool = False) -> tuple[str, httpx.Client]:
    """A new session id and a client that sends its token."""
    answer = httpx.post(f"{server.url}/v1/sessions", params={"examples": str(examples).lower()}, timeout=30)
    assert answer.status_code == 201, answer.text
    body = answer.json()
    return body["id"], server.client(body["token"])


def wait_until(predicate, timeout: float = 60.0, what: str = "condition"):
    """The predicate's first true value, polled every 50 ms; an AssertionError naming `what` after `timeout` s."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"{what} not reached in {timeout} s")


def session_on(api: Server) -> tuple[str, str]:
    """A new session (without examples) on one API process of an installation: its id and token."""
    answer = httpx.post(f"{api.url}/v1/sessions", params={"examples": "false"}, timeout=30)
    assert answer.status_code == 201, answer.text
    return answer.json()["id"], answer.json()["token"]


def submit(client: httpx.Client, session_id: str, **body) -> str:
    """Start a job (202) and give its id."""
    answer = client.post(f"/v1/sessions/{session_id}/jobs", json=body)
    assert answer.status_code == 202, answer.text
    return answer.json()["id"]


def upload(client: httpx.Client, session_id: str, path: Path, name: str | None = None) -> dict:
    answer = client.post(f"/v1/sessions/{session_id}/clips", files={"file": (path.name, path.read_bytes())},
                         params={"name": name} if name else None)
    assert answer.status_code == 201, answer.text
    return answer.json()


def wait_job(client: httpx.Client, session_id: str, job_id: str, timeout: float = 60.0,
             until: tuple[str, ...] = ("succeeded", "failed", "cancelled")) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = client.get(f"/v1/sessions/{session_id}/jobs/{job_id}").json()
        if job["status"] in until:
            return job
        time.sleep(0.05)
    raise AssertionError(f"job {job_id} still {job['status']} after {timeout} s")


def assert_problem(answer: httpx.Response, status: int) -> dict:
    """The answer is an RFC 9457 problem document with this status (and no traceback)."""
    assert answer.status_code == status, answer.text
    assert answer.headers["content-type"].startswith("application/problem+json"), answer.headers
    body = answer.json()
    assert body["status"] == status
    assert {"type", "title", "detail"} <= set(body)
    assert "Traceback" not in answer.text
    return body


class Namespaces:
    """PostgreSQL schemas and Redis prefixes made by this test run, removed at its end."""

    def __init__(self, database_url: str, broker_url: str):
        self.database_url, self.broker_url = database_url, broker_url
        self.run = secrets.token_hex(3)
        self.by_data_dir: dict[Path, tuple[str, str]] = {}

    def for_data_dir(self, data_dir: Path) -> tuple[str, str]:
        """(schema, queue name) of a data directory: the same on a restart of its server."""
        if data_dir not in self.by_data_dir:
            n = len(self.by_data_dir)
            self.by_data_dir[data_dir] = (f"locomotion_test_{self.run}_{n}", f"locomotion-test-{self.run}-{n}")
        return self.by_data_dir[data_dir]

    def drop(self) -> None:
        if not self.by_data_dir:
            return
        import psycopg
        import redis
        with psycopg.connect(self.database_url, autocommit=True) as connection:
            for schema, _ in self.by_data_dir.values():
                connection.execute(f'DROP SCHEMA IF EXISTS "{schema}" CASCADE')
        client = redis.Redis.from_url(self.broker_url)
        for _, queue in self.by_data_dir.values():
            keys = list(client.scan_iter(match=f"{queue}:*", count=1000))
            if keys:
                client.delete(*keys)


def distributed_env(namespaces: Namespaces, data_dir: Path) -> dict[str, str]:
    schema, queue = namespaces.for_data_dir(data_dir)
    return {"LOCOMOTION_DATABASE_URL": namespaces.database_url, "LOCOMOTION_DATABASE_SCHEMA": schema,
            "LOCOMOTION_BROKER_URL": namespaces.broker_url, "LOCOMOTION_QUEUE_NAME": queue,
            "LOCOMOTION_DATA_DIR": str(data_dir), "LOCOMOTION_JOB_LEASE_SECONDS": "8",
            "LOCOMOTION_QUEUE_VISIBILITY_SECONDS": "30"}
