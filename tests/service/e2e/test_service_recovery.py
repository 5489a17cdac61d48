"""Distributed mode when things go wrong between processes: a cancelled job stuck in a long computation,
a job row whose message was never sent, bytes no row stands for. Real API and `locomotion worker`
processes on loopback with PostgreSQL and Redis (and the embedded server where the same promise holds)."""
from __future__ import annotations

import contextlib
import re
import time
from pathlib import Path

import pytest
from sqlalchemy import update

from locomotion_service.config import Settings
from locomotion_service.storage.db import sessions
from locomotion_service.jobs.queue import make_celery, send_job
from locomotion_service.storage.store import Store
from e2e_support import (Server, Worker, distributed_env, free_port, session_on, stop_all, upload, wait_job,
                             wait_until)
from e2e_support import submit as start

# 100 cycles at 1000 fps: ~107k output frames, whose 130 MB of BVH text take seconds to write with no progress report
STUCK = {"kind": "transfer", "cycles": 100, "fps": 1000}
GRACE = 0.5          # LOCOMOTION_CANCEL_GRACE_SECONDS of these servers


class Installation:
    """API processes and `locomotion worker`s (one pool process each) of one installation; none: embedded."""

    def __init__(self, tmp_path: Path, namespaces, examples_dir: Path, apis: int = 1, workers: int = 1,
                 **settings):
        self.data_dir = tmp_path / "data"
        env = {"LOCOMOTION_WORKERS": "1", "LOCOMOTION_EXAMPLES": "false", "LOCOMOTION_EXAMPLES_DIR": str(examples_dir),
               "LOCOMOTION_CANCEL_GRACE_SECONDS": str(GRACE)}
        if workers:
            env.update(distributed_env(namespaces, self.data_dir))
        env.update({f"LOCOMOTION_{k.upper()}": str(v) for k, v in settings.items()})
        self.env = env
        self.apis = [Server(self.data_dir, env, log_path=tmp_path / f"api{i}.log") for i in range(apis)]
        self.workers = [Worker(env, tmp_path / f"worker{i}.log") for i in range(workers)]
        self.store: Store | None = None

    def __enter__(self) -> "Installation":
        for api in self.apis:
            api.start()
        for worker in self.workers:
            worker.start()
        deadline = time.monotonic() + 60
        while not all("ready." in w.log() for w in self.workers) and time.monotonic() < deadline:
            time.sleep(0.1)
        self.store = Store(Settings.from_env(data_dir=self.data_dir, **{
            k: self.env[f"LOCOMOTION_{k.upper()}"] for k in ("database_url", "database_schema", "storage")
            if f"LOCOMOTION_{k.upper()}" in self.env}), pool_size=1)
        return self

    def __exit__(self, *_) -> None:
        stop_all(self.apis + self.workers)
        if self.store is not None:
            self.store.close()
        for i, process in enumerate(self.apis + self.workers):
            if "Traceback" in process.log():
                print(f"--- log of process {i} ---\n{process.log()[-4000:]}")

    def session(self, api: int = 0) -> tuple[str, str]:
        return session_on(self.apis[api])


def pool_pid(store: Store, job_id: str) -> int:
    """The process that ran the job's last attempt ("host:pid" embedded, "host:worker/pool" distributed)."""
    return int(re.search(r"(\d+)$", store.get_job_any(job_id)["worker"]).group(1))


def gone(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return True
    return state in ("Z", "X")  # killed, not yet reaped


# Settings every test here needs: sweeps every second, bytes no row stands for swept once a second old.
SWEEPING = {"queue_sweep_seconds": 1, "cleanup_interval_seconds": 1, "orphan_min_age_seconds": 1}


@pytest.fixture(scope="module")
def clusters(tmp_path_factory, examples_dir):
    """Factory: the installation of a storage ("files" or "database": two API processes and one worker
    with one pool process; "embedded": one server), started once for the module."""
    made: dict[str, Installation] = {}
    with contextlib.ExitStack() as stack:
        def cluster(kind: str, namespaces=None) -> Installation:
            if kind not in made:
                distributed = kind != "embedded"
                made[kind] = stack.enter_context(Installation(
                    tmp_path_factory.mktemp(f"recovery-{kind}"), namespaces, examples_dir,
                    apis=2 if distributed else 1, workers=1 if distributed else 0,
                    **({**SWEEPING, "storage": kind} if distributed else {})))
            return made[kind]

        yield cluster


@pytest.fixture
def files_cluster(clusters, services, namespaces) -> Installation:
    return clusters("files", namespaces)


@pytest.fixture
def database_cluster(clusters, services, namespaces) -> Installation:
    return clusters("database", namespaces)


@pytest.fixture(params=["embedded", "distributed"])
def stuck_setup(request, clusters):
    """Embedded, and distributed with database storage (the killed job was writing its result into a
    PostgreSQL transaction there; files storage is the embedded one's)."""
    if request.param == "embedded":
        return clusters("embedded")
    return request.getfixturevalue("database_cluster")


def test_a_cancelled_job_stuck_in_a_long_computation_is_killed_after_the_grace_time(stuck_setup, shared_data):
    """Its job process is killed (it would have gone on writing for seconds), the job ends cancelled with
    nothing of its result left, and the worker goes on taking jobs in a fresh process."""
    store, apis = stuck_setup.store, stuck_setup.apis
    session_id, token = stuck_setup.session()
    submit, cancel = apis[0].client(token), apis[-1].client(token)   # distributed: two API processes
    clip = upload(submit, session_id, shared_data / "bandai" / "walk_normal_001.bvh")
    job_id = start(submit, session_id, input=clip["id"], timing=clip["id"], **STUCK)
    # Progress 1.0: the cycle is made and its BVH text is being written, a long call with no progress report.
    wait_until(lambda: (lambda job: job["status"] == "succeeded" or (job["status"] == "running"
                                                                    and job["progress"] >= 1.0))(
        submit.get(f"/v1/sessions/{session_id}/jobs/{job_id}").json()), what="the job writing its result")
    stuck = pool_pid(store, job_id)
    # (A job process runs numpy on one thread: a BLAS pool per process would contend with the other jobs.)
    assert b"OPENBLAS_NUM_THREADS=1\0" in Path(f"/proc/{stuck}/environ").read_bytes()
    answer = cancel.delete(f"/v1/sessions/{session_id}/jobs/{job_id}")
    assert answer.status_code == 200 and answer.json()["status"] == "cancelled", answer.text

    # Without the forced stop the process would live on (a pool process outlives its job).
    wait_until(lambda: gone(stuck), timeout=30, what="the stuck job process being killed")
    job = cancel.get(f"/v1/sessions/{session_id}/jobs/{job_id}").json()
    assert job["status"] == "cancelled" and job["result"] is None, job
    assert store.get_job_any(job_id)["attempt"] == 1
    wait_until(lambda: not [key for key in store.blobs.older_keys(f"sessions/{session_id}/results/", float("inf"))
                            if job_id in key], timeout=10, what="the partial result being removed")

    # The worker (or the embedded pool) takes the next job, in a fresh process.
    after = start(submit, session_id, kind="cycle", input=clip["id"], repeat=2)
    assert wait_job(submit, session_id, after)["status"] == "succeeded"
    assert pool_pid(store, after) != stuck
    assert all(worker.alive() for worker in stuck_setup.workers)
    if stuck_setup.workers:
        assert "killing it" in stuck_setup.workers[0].log()


def test_a_job_row_whose_message_was_never_sent_is_sent_by_a_sweep_and_runs_once(files_cluster, tmp_path,
                                                                                  shared_data):
    """Two API processes and a worker sweep at once; each lost job is sent by one of them, and a message
    delivered twice (a sweep racing a slow API, Redis handing one back) changes nothing."""
    cluster = files_cluster
    store = cluster.store
    # A third API process whose broker is away: its jobs get their row, not their message.
    cut_off = Server(cluster.data_dir, {**cluster.env, "LOCOMOTION_BROKER_URL": f"redis://127.0.0.1:{free_port()}/0"},
                     log_path=tmp_path / "cut-off.log").start()
    try:
        session_id, token = cluster.session()
        client = cluster.apis[0].client(token)
        clip = upload(client, session_id, shared_data / "bandai" / "walk_normal_001.bvh")
        lost = start(cut_off.client(token), session_id, kind="cycle", input=clip["id"], repeat=2)
    finally:
        cut_off.stop()
    assert "could not send job" in cut_off.log()
    # The row an API process leaves when it is killed between its commit and its message.
    orphan = "j_" + "0" * 15 + "1"
    store.add_job(8, job_id=orphan, session_id=session_id, kind="cycle", result_name="walk_cycle",
                  params={"request": {"kind": "cycle", "input": clip["id"], "repeat": 2},
                          "run": {"input": clip["id"], "options": {"repeat": 2}, "layout": "source"}})
    for job_id in (lost, orphan):
        job = wait_job(client, session_id, job_id, timeout=60)
        assert job["status"] == "succeeded", job
        row = store.get_job_any(job_id)
        assert row["attempt"] == 1 and row["sent_at"] is not None
    log = cluster.workers[0].log()
    assert all(log.count(f"run_job[{job_id}] received") == 1 for job_id in (lost, orphan)), log[-3000:]

    # Double delivery: the messages of a finished job and of a running one, sent again.
    result = client.get(f"/v1/sessions/{session_id}/jobs/{lost}/result").content
    running = start(client, session_id, kind="cycle", input=clip["id"], repeat=300)
    wait_job(client, session_id, running, until=("running", "succeeded"))
    celery = make_celery(Settings.from_env(broker_url=cluster.env["LOCOMOTION_BROKER_URL"],
                                           queue_name=cluster.env["LOCOMOTION_QUEUE_NAME"]))
    for job_id in (lost, running):
        send_job(celery, job_id)
    assert wait_job(client, session_id, running)["status"] == "succeeded"
    wait_until(lambda: all(f"job {job_id}: skipped" in cluster.workers[0].log() for job_id in (lost, running)),
               timeout=30, what="both duplicates taken")
    assert store.get_job_any(lost)["attempt"] == 1 and store.get_job_any(running)["attempt"] == 1
    assert client.get(f"/v1/sessions/{session_id}/jobs/{lost}/result").content == result
    results = sorted(p.name for p in (cluster.data_dir / "sessions" / session_id / "results").iterdir())
    assert results == sorted(f"{job_id}.bvh" for job_id in (lost, orphan, running))
    celery.pool.force_close_all()


@pytest.mark.parametrize("storage", ["files", "database"])
def test_leftover_bytes_are_swept_in_distributed_mode(request, shared_data, storage):
    """Two API processes sweep (one at a time): expired sessions with their bytes and this machine's folders,
    blobs of failed uploads, results of jobs that did not succeed or are gone, killed writes; what a row
    stands for stays."""
    cluster = request.getfixturevalue(f"{storage}_cluster")
    store, (a, b) = cluster.store, cluster.apis
    walk = shared_data / "bandai" / "walk_normal_001.bvh"
    session_id, token = cluster.session()
    client = a.client(token)
    clip = upload(client, session_id, walk)
    done = start(client, session_id, kind="cycle", input=clip["id"], repeat=2)
    assert wait_job(client, session_id, done)["status"] == "succeeded"
    result = client.get(f"/v1/sessions/{session_id}/jobs/{done}/result").content
    cancelled = start(client, session_id, kind="cycle", input=clip["id"], repeat=1000)
    assert client.delete(f"/v1/sessions/{session_id}/jobs/{cancelled}").json()["status"] == "cancelled"
    wait_until(lambda: store.count_running() == 0, what="the cancelled job stopping")
    # A session that expired, with a clip and a derived layout on this machine.
    expired_id, expired_token = cluster.session(api=1)
    expired_clip = upload(b.client(expired_token), expired_id, walk)
    assert b.client(expired_token).get(f"/v1/sessions/{expired_id}/clips/{expired_clip['id']}/bvh",
                                       params={"layout": "rotations"}).status_code == 200
    assert (cluster.data_dir / "sessions" / expired_id).is_dir()
    # Bytes no row stands for, as crashes leave them.
    leftovers = [store.clip_key(session_id, "c_upload_failed"), store.result_key(session_id, cancelled),
                 store.result_key(session_id, "j_deleted_job")]
    for key in leftovers:
        store.blobs.put(key, b"HIERARCHY")
    half = None
    if storage == "files":
        half = cluster.data_dir / store.result_key(session_id, "j_killed")
        half = half.with_name(half.name + ".tmp-0a1b2c3d")
        half.write_bytes(b"HIER")
    store.run(update(sessions).where(sessions.c.id == expired_id).values(expires_at=time.time() - 1))

    def swept() -> bool:
        remaining = store.blobs.older_keys("sessions/", float("inf"))
        return (store.get_session(expired_id) is None and not any(k in remaining for k in leftovers)
                and not [k for k in remaining if k.startswith(f"sessions/{expired_id}/")]
                and not (half is not None and half.exists())
                and not (cluster.data_dir / "sessions" / expired_id).exists()
                and not (cluster.data_dir / "blob-cache" / "sessions" / expired_id).exists())

    wait_until(swept, timeout=30, what="the leftovers being swept")
    # What rows stand for is untouched, through either API.
    for api in (a, b):
        via = api.client(token)
        assert via.get(f"/v1/sessions/{session_id}/clips/{clip['id']}/bvh").content == walk.read_bytes()
        assert via.get(f"/v1/sessions/{session_id}/jobs/{done}/result").content == result
    assert sorted(store.blobs.older_keys(f"sessions/{session_id}/", float("inf"))) == sorted(
        [store.clip_key(session_id, clip["id"]), store.analysis_key(session_id, clip["id"]),
         store.result_key(session_id, done)])
    logs = a.log() + b.log()
    assert "stored files no row stands for" in logs and f"session {expired_id} expired" in logs
