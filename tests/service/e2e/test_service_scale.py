"""Several machines on loopback: two API processes, two `locomotion worker` processes, PostgreSQL
and Redis; the API processes share nothing but the database, the queue and the data volume."""
from __future__ import annotations

import re

import pytest

from locomotion_service.config import Settings
from locomotion_service.storage.store import Store
from e2e_support import (Server, Worker, assert_problem, distributed_env, session_on, upload, wait_job,
                             wait_until)
from e2e_support import submit as start

LONG_CYCLE = 1000  # repeats: a cycle job that runs for a few seconds


@pytest.fixture
def cluster(services, namespaces, tmp_path, examples_dir):
    """Two API processes and two workers (one job at a time each) on one installation."""
    data_dir = tmp_path / "data"
    env = {**distributed_env(namespaces, data_dir), "LOCOMOTION_WORKERS": "1", "LOCOMOTION_EXAMPLES": "false",
           "LOCOMOTION_EXAMPLES_DIR": str(examples_dir)}
    apis = [Server(data_dir, env, log_path=tmp_path / f"api{i}.log") for i in range(2)]
    workers = [Worker(env, tmp_path / f"worker{i}.log") for i in range(2)]
    settings = Settings.from_env(data_dir=data_dir, database_url=env["LOCOMOTION_DATABASE_URL"],
                                 database_schema=env["LOCOMOTION_DATABASE_SCHEMA"])
    store = None
    try:
        for api in apis:
            api.start()
        for worker in workers:
            worker.start()
        store = Store(settings, pool_size=1)
        yield apis, workers, store
    finally:
        for process in apis + workers:
            process.stop()
        if store is not None:
            store.close()
        for i, process in enumerate(apis + workers):
            if "Traceback" in process.log():
                print(f"--- log of process {i} ---\n{process.log()[-4000:]}")




def main_pid(store: Store, job_id: str) -> int:
    """The `locomotion worker` process whose pool ran the job's last attempt."""
    return int(re.match(r".*:(\d+)/\d+$", store.get_job_any(job_id)["worker"]).group(1))


def test_two_apis_and_two_workers_share_one_installation(cluster, shared_data, tmp_path):
    (a, b), workers, store = cluster
    walk = shared_data / "bandai" / "walk_normal_001.bvh"
    session_id, token = session_on(a)
    via_a, via_b = a.client(token), b.client(token)

    # A clip uploaded through one API is read through the other.
    clip = upload(via_a, session_id, walk)
    assert via_b.get(f"/v1/sessions/{session_id}/clips/{clip['id']}").json() == clip
    assert via_b.get(f"/v1/sessions/{session_id}/clips/{clip['id']}/bvh").content == walk.read_bytes()

    # 20 jobs through both APIs (over three sessions: 8 in flight per session at most) all succeed,
    # and each worker ran some of them.
    sessions = [(session_id, token, clip["id"])]
    for api in (b, a):
        other_id, other_token = session_on(api)
        sessions.append((other_id, other_token, upload(api.client(other_token), other_id, walk)["id"]))
    submitted = []
    for n in range(20):
        sid, tok, cid = sessions[n % 3]
        api = (a, b)[n % 2]
        submitted.append((api.client(tok), sid, start(api.client(tok), sid, kind="cycle", input=cid, repeat=2)))
    done = [wait_job(client, sid, jid, timeout=120) for client, sid, jid in submitted]
    assert [job["status"] for job in done] == ["succeeded"] * 20, [job["error"] for job in done]
    ran_on = {main_pid(store, jid) for _, _, jid in submitted}
    assert ran_on == {workers[0].pid, workers[1].pid}

    # Limits hold across both APIs: with 8 jobs in flight the 9th gets 429 whichever API it reaches.
    long_ids = [start((a, b)[n % 2].client(token), session_id, kind="cycle", input=clip["id"], repeat=LONG_CYCLE)
                for n in range(8)]
    for api in (a, b):
        body = assert_problem(api.client(token).post(f"/v1/sessions/{session_id}/jobs",
                                                     json={"kind": "cycle", "input": clip["id"]}), 429)
        assert body["type"] == "/problems/too-many-jobs"
    for n, job_id in enumerate(long_ids):
        answer = (b, a)[n % 2].client(token).delete(f"/v1/sessions/{session_id}/jobs/{job_id}")
        assert answer.status_code == 200 and answer.json()["status"] == "cancelled", answer.text
    wait_until(lambda: store.count_running() == 0, what="cancelled jobs stopping")

    # kill -9 of the worker running a job: the job still succeeds, on the other worker, with one result.
    job_id = start(via_a, session_id, kind="cycle", input=clip["id"], repeat=LONG_CYCLE)
    wait_job(via_a, session_id, job_id, until=("running", "succeeded"))
    victim = next(w for w in workers if w.pid == main_pid(store, job_id))
    survivor = next(w for w in workers if w is not victim)
    victim.kill9()
    job = wait_job(via_b, session_id, job_id, timeout=120)
    assert job["status"] == "succeeded", job
    assert main_pid(store, job_id) == survivor.pid and store.get_job_any(job_id)["attempt"] == 2
    results = sorted(p.name for p in (a.data_dir / "sessions" / session_id / "results").iterdir())
    assert results.count(f"{job_id}.bvh") == 1 and not [name for name in results if ".tmp" in name]
    result = via_b.get(f"/v1/sessions/{session_id}/jobs/{job_id}/result")
    assert result.status_code == 200 and result.content.count(b"HIERARCHY") == 1
    victim.start()

    # kill -9 of one API process: the other keeps answering and nothing is lost.
    before = via_b.get(f"/v1/sessions/{session_id}/jobs", params={"limit": 1000}).json()["items"]
    a.kill9()
    assert via_b.get(f"/v1/sessions/{session_id}/jobs", params={"limit": 1000}).json()["items"] == before
    after_kill = start(via_b, session_id, kind="cycle", input=clip["id"], repeat=1)
    assert wait_job(via_b, session_id, after_kill)["status"] == "succeeded"

    # A restart of everything keeps sessions, clips, finished jobs and results.
    kept = via_b.get(f"/v1/sessions/{session_id}/jobs/{job_id}/result").content
    jobs_before = via_b.get(f"/v1/sessions/{session_id}/jobs", params={"limit": 1000}).json()["items"]
    for process in (b, *workers):
        process.stop()
    a.start()
    b.start()
    for worker in workers:
        worker.start()
    for api in (a, b):
        client = api.client(token)
        assert client.get(f"/v1/sessions/{session_id}/clips/{clip['id']}").json() == clip
        assert client.get(f"/v1/sessions/{session_id}/jobs", params={"limit": 1000}).json()["items"] == jobs_before
        assert client.get(f"/v1/sessions/{session_id}/jobs/{job_id}/result").content == kept
    for sid, tok, cid in sessions[1:]:
        assert b.client(tok).get(f"/v1/sessions/{sid}/clips/{cid}").status_code == 200
    again = start(b.client(token), session_id, kind="cycle", input=clip["id"], repeat=1)
    assert wait_job(a.client(token), session_id, again)["status"] == "succeeded"
