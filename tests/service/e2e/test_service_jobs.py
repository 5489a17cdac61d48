"""End-to-end: jobs (progress, results, reports, cancel, limits) and restarts, against a real server."""
from __future__ import annotations

import numpy as np
import pytest

from locomotion.io.bvh import read_bvh, write_bvh
from locomotion.core.skeleton import Motion
from e2e_support import assert_problem, new_session, upload, wait_job

LONG_CYCLE = 1000  # repeats: a cycle job that runs for a few seconds (about 40 MB of output)


def start_job(client, session_id: str, **body) -> str:
    answer = client.post(f"/v1/sessions/{session_id}/jobs", json=body)
    assert answer.status_code == 202, answer.text
    job_id = answer.json()["id"]
    assert answer.json()["status"] == "queued"
    assert answer.headers["location"] == f"/v1/sessions/{session_id}/jobs/{job_id}"
    return job_id


def test_cycle_job_gives_result_report_and_a_new_clip(server, shared_data):
    session_id, client = new_session(server)
    clip = upload(client, session_id, shared_data / "bandai" / "walk_normal_001.bvh")
    job_id = start_job(client, session_id, kind="cycle", input=clip["id"], repeat=3)
    job = wait_job(client, session_id, job_id)
    assert job["status"] == "succeeded", job
    assert job["progress"] == 1.0 and job["error"] is None and job["kind"] == "cycle"
    assert job["params"] == {"kind": "cycle", "input": clip["id"], "repeat": 3}
    assert job["started_at"] and job["finished_at"] >= job["started_at"]
    result = client.get(job["result"])
    assert result.status_code == 200
    assert 'filename="walk_normal_001_cycle.bvh"' in result.headers["content-disposition"]
    motion = read_bvh(result.content)
    report = client.get(job["report"]).json()
    cycle = clip["analysis"]["cycle"]
    assert report["repeat"] == 3
    assert (report["cycle"]["start"], report["cycle"]["end"]) == (cycle["start"], cycle["end"])
    assert motion.frame_count == report["output_frames"] == 3 * report["cycle"]["frames"]
    assert motion.skeleton.names == read_bvh(shared_data / "bandai" / "walk_normal_001.bvh").skeleton.names
    answer = client.post(f"/v1/sessions/{session_id}/clips", json={"from_job": job_id})
    assert answer.status_code == 201, answer.text
    made = answer.json()
    assert made["origin"] == "job" and made["source_job"] == job_id and made["name"] == "walk_normal_001_cycle"
    assert made["frames"] == motion.frame_count
    assert [j["id"] for j in client.get(f"/v1/sessions/{session_id}/jobs").json()["items"]] == [job_id]


def test_a_job_that_cannot_be_done_fails_with_the_reason(server, shared_data):
    session_id, client = new_session(server)
    walk = read_bvh(shared_data / "bandai" / "walk_normal_001.bvh")
    standing = Motion(walk.skeleton, walk.frame_time, np.repeat(walk.channels[:1], 60, axis=0))
    answer = client.post(f"/v1/sessions/{session_id}/clips", params={"name": "standing"},
                         content=write_bvh(standing).encode())
    assert answer.status_code == 201, answer.text
    clip = answer.json()
    assert clip["analysis"]["cycle"] is None and clip["analysis"]["cycle_error"]
    # A clip with no loop cycle cannot be cycled: that is known at submit (422), not after a 202.
    body = assert_problem(client.post(f"/v1/sessions/{session_id}/jobs", json={"kind": "cycle",
                                                                               "input": clip["id"]}), 422)
    assert "no loop cycle" in body["detail"] and body["errors"][0]["loc"] == ["body", "input"]
    # The last stance has no later stance of its foot: only the cycle search in the worker finds that out.
    walk_clip = upload(client, session_id, shared_data / "bandai" / "walk_normal_001.bvh")
    last = len(walk_clip["analysis"]["stances"]) - 1
    job = wait_job(client, session_id, start_job(client, session_id, kind="cycle", input=walk_clip["id"],
                                                 start_stance=last))
    assert job["status"] == "failed"
    assert job["error"] and "Traceback" not in job["error"] and job["result"] is None
    body = assert_problem(client.get(f"/v1/sessions/{session_id}/jobs/{job['id']}/result"), 409)
    assert "failed" in body["detail"]
    assert_problem(client.get(f"/v1/sessions/{session_id}/jobs/{job['id']}/report"), 409)
    assert_problem(client.post(f"/v1/sessions/{session_id}/clips", json={"from_job": job["id"]}), 409)


def test_job_requests_are_validated(server, shared_data):
    session_id, client = new_session(server)
    clip = upload(client, session_id, shared_data / "bandai" / "walk_normal_001.bvh")
    url = f"/v1/sessions/{session_id}/jobs"
    for bad in ({"kind": "dance", "input": clip["id"]}, {"kind": "cycle"}, {"kind": "cycle", "input": clip["id"],
                "repeat": 0}, {"kind": "cycle", "input": clip["id"], "colour": "red"},
                {"kind": "transfer", "input": clip["id"]}, {"kind": "transfer", "input": clip["id"],
                "timing": clip["id"], "method": "magic"}):
        assert_problem(client.post(url, json=bad), 422)
    assert_problem(client.post(url, content=b"{not json", headers={"Content-Type": "application/json"}), 422)
    body = assert_problem(client.post(url, json={"kind": "transfer", "input": clip["id"], "timing": "c_missing"}), 404)
    assert "c_missing" in body["detail"]
    assert client.get(url).json() == {"items": []}
    assert_problem(client.get(f"{url}/j_missing"), 404)
    other_id, other = new_session(server)
    assert_problem(other.post(f"/v1/sessions/{other_id}/jobs", json={"kind": "cycle", "input": clip["id"]}), 404)


def test_cancel_and_in_flight_limit(start_server, shared_data):
    single = start_server(workers=1, max_jobs_in_flight=2)
    session_id, client = new_session(single)
    clip = upload(client, session_id, shared_data / "bandai" / "walk_normal_001.bvh")
    long_id = start_job(client, session_id, kind="cycle", input=clip["id"], repeat=LONG_CYCLE)
    queued_id = start_job(client, session_id, kind="cycle", input=clip["id"])
    body = assert_problem(client.post(f"/v1/sessions/{session_id}/jobs", json={"kind": "cycle", "input": clip["id"]}),
                          429)
    assert body["type"] == "/problems/too-many-jobs"
    assert int(client.post(f"/v1/sessions/{session_id}/jobs",
                           json={"kind": "cycle", "input": clip["id"]}).headers["retry-after"]) > 0
    # The second job waits behind the first (one worker): cancel it while queued.
    cancelled = client.delete(f"/v1/sessions/{session_id}/jobs/{queued_id}")
    assert cancelled.status_code == 200 and cancelled.json()["status"] == "cancelled"
    assert client.delete(f"/v1/sessions/{session_id}/jobs/{queued_id}").json()["status"] == "cancelled"
    running = wait_job(client, session_id, long_id, until=("running", "succeeded"))
    assert running["status"] == "running", "the long job finished before it could be cancelled"
    body = assert_problem(client.get(f"/v1/sessions/{session_id}/jobs/{long_id}/result"), 409)
    assert "running" in body["detail"]
    assert client.delete(f"/v1/sessions/{session_id}/jobs/{long_id}").json()["status"] == "cancelled"
    # Room again; the worker drops the cancelled job and runs the next one.
    after_id = start_job(client, session_id, kind="cycle", input=clip["id"], repeat=2)
    after = wait_job(client, session_id, after_id)
    assert after["status"] == "succeeded"
    for job_id in (long_id, queued_id):
        job = client.get(f"/v1/sessions/{session_id}/jobs/{job_id}").json()
        assert job["status"] == "cancelled" and job["result"] is None
        assert_problem(client.get(f"/v1/sessions/{session_id}/jobs/{job_id}/result"), 409)
        assert not (single.data_dir / "sessions" / session_id / "results" / f"{job_id}.bvh").exists()
    body = assert_problem(client.delete(f"/v1/sessions/{session_id}/jobs/{after_id}"), 409)
    assert body["type"] == "/problems/job-finished"


@pytest.mark.parametrize("stop", ["kill -9", "SIGTERM"])
def test_restart_keeps_sessions_clips_and_finished_jobs(start_server, shared_data, tmp_path, stop):
    server = start_server(data_dir=tmp_path / "data", workers=1)
    session_id, client = new_session(server)
    clip = upload(client, session_id, shared_data / "bandai" / "walk_normal_001.bvh")
    done_id = start_job(client, session_id, kind="cycle", input=clip["id"], repeat=2)
    assert wait_job(client, session_id, done_id)["status"] == "succeeded"
    result_before = client.get(f"/v1/sessions/{session_id}/jobs/{done_id}/result").content
    long_id = start_job(client, session_id, kind="cycle", input=clip["id"], repeat=LONG_CYCLE)
    queued_id = start_job(client, session_id, kind="cycle", input=clip["id"], repeat=1)
    assert wait_job(client, session_id, long_id, until=("running", "succeeded"))["status"] == "running"
    if stop == "kill -9":
        server.kill9()
    else:
        server.stop()
    server.start()
    client = server.client(client.headers["authorization"].split(" ", 1)[1])
    assert client.get(f"/v1/sessions/{session_id}").json()["clips"] == 1
    assert client.get(f"/v1/sessions/{session_id}/clips/{clip['id']}").json() == clip
    assert client.get(f"/v1/sessions/{session_id}/jobs/{done_id}").json()["status"] == "succeeded"
    assert client.get(f"/v1/sessions/{session_id}/jobs/{done_id}/result").content == result_before
    if server.distributed:  # the job runs in a `locomotion worker`, which an API restart does not touch
        assert wait_job(client, session_id, long_id, timeout=120)["status"] == "succeeded"
    else:
        interrupted = client.get(f"/v1/sessions/{session_id}/jobs/{long_id}").json()
        assert interrupted["status"] == "failed" and "server stopped" in interrupted["error"]
    # A job that had not started yet is run after the restart.
    assert wait_job(client, session_id, queued_id)["status"] == "succeeded"
    assert client.get("/healthz").json()["jobs_running"] == 0


def test_transfer_job_retimes_the_input_with_the_source(server, shared_data):
    session_id, client = new_session(server)
    walk = upload(client, session_id, shared_data / "bandai" / "walk_normal_001.bvh")
    tired = upload(client, session_id, shared_data / "bandai" / "walk_tired_001.bvh")
    happy = upload(client, session_id, shared_data / "bandai" / "walk_happy_001.bvh")
    job_id = start_job(client, session_id, kind="transfer", input=walk["id"], timing=tired["id"], cycles=2)
    blend_id = start_job(client, session_id, kind="transfer", input=walk["id"], method="arclength", shift=False,
                         timing=[{"clip": tired["id"], "weight": 0.5}, {"clip": happy["id"], "weight": 0.5}])
    job = wait_job(client, session_id, job_id)
    assert job["status"] == "succeeded", job
    assert job["params"]["timing"] == tired["id"] and job["params"]["cycles"] == 2
    result = client.get(job["result"])
    assert 'filename="walk_normal_001_transfer.bvh"' in result.headers["content-disposition"]
    motion = read_bvh(result.content)
    report = client.get(job["report"]).json()
    assert report["method"] == "rhythm" and report["warp"]["kind"] == "paced"   # the defaults
    # Each output cycle lasts as long as the source's cycle (N_T frames); the skeleton is the input's.
    assert report["output_frames"] == report["source_frames"]
    assert motion.frame_count == 2 * report["output_frames"]
    assert motion.skeleton.names == read_bvh(shared_data / "bandai" / "walk_normal_001.bvh").skeleton.names
    assert report["upper_body"], "shift and scale are on by default"
    blend = wait_job(client, session_id, blend_id)
    assert blend["status"] == "succeeded", blend
    assert client.get(blend["report"]).json()["method"] == "arclength"
    assert set(report["quality"]) == {"input", "sources", "output", "phase_factors", "most_compressed",
                                      "most_stretched", "warnings"}


def test_transfer_job_message_names_what_failed(server, shared_data):
    # The paper's literal upper-body step bends walk_happy's elbows backwards when re-timed by walk_sad.
    session_id, client = new_session(server)
    happy = upload(client, session_id, shared_data / "bandai" / "walk_happy_001.bvh")
    sad = upload(client, session_id, shared_data / "bandai" / "walk_sad_001.bvh")
    job_id = start_job(client, session_id, kind="transfer", input=happy["id"], timing=sad["id"],
                       succession="paper", warp="linear")
    job = wait_job(client, session_id, job_id)
    assert job["status"] == "succeeded", job
    warnings = client.get(job["report"]).json()["quality"]["warnings"]
    assert any(w.startswith("hinges:") for w in warnings), warnings
    assert job["message"] == "; ".join(warnings)[:1000]


def test_transfer_job_that_cannot_match_fails_with_the_reason(server, shared_data):
    session_id, client = new_session(server)
    walk = upload(client, session_id, shared_data / "bandai" / "walk_normal_001.bvh")
    source = read_bvh(shared_data / "bandai" / "walk_normal_001.bvh")
    standing = Motion(source.skeleton, source.frame_time, np.repeat(source.channels[:1], 60, axis=0))
    still = client.post(f"/v1/sessions/{session_id}/clips", params={"name": "standing"},
                        content=write_bvh(standing).encode()).json()
    body = assert_problem(client.post(f"/v1/sessions/{session_id}/jobs", json={
        "kind": "transfer", "input": walk["id"], "timing": still["id"]}), 422)
    assert "no loop cycle" in body["detail"] and body["errors"][0]["loc"] == ["body", "timing", "0"]
    body = assert_problem(client.post(f"/v1/sessions/{session_id}/jobs",
                                      json={"kind": "transfer", "input": walk["id"]}), 422)
    assert "timing" in body["detail"]


def test_synthesize_job_walks_the_path_with_the_schedule(server, shared_data):
    session_id, client = new_session(server)
    walk = upload(client, session_id, shared_data / "bandai" / "walk_normal_001.bvh")
    tired = upload(client, session_id, shared_data / "bandai" / "walk_tired_001.bvh")
    path = {"points": [[0, 0], [8, 0], [12, 4]], "units": "leg"}
    schedule = [{"timing": walk["id"], "until": 0.5}, {"timing": tired["id"]}]
    job_id = start_job(client, session_id, kind="synthesize", input=walk["id"], path=path, schedule=schedule)
    job = wait_job(client, session_id, job_id)
    assert job["status"] == "succeeded", job
    motion = read_bvh(client.get(job["result"]).content)
    report = client.get(job["report"]).json()
    assert motion.frame_count == report["frames"]
    assert [segment["timing"] for segment in report["segments"]] == [walk["id"], tired["id"]]
    assert report["path_error"]["mean_legs"] < 0.5
    url = f"/v1/sessions/{session_id}/jobs"
    for bad in ([{"timing": walk["id"], "until": 2}], [], [{"timing": walk["id"], "pace": 3}]):
        body = assert_problem(client.post(url, json={"kind": "synthesize", "input": walk["id"], "path": path,
                                                     "schedule": bad}), 422)
        assert body["errors"][0]["loc"][:2] == ["body", "schedule"]
    body = assert_problem(client.post(url, json={"kind": "synthesize", "input": walk["id"], "path": path,
                                                 "schedule": [{"timing": "c_elsewhere"}]}), 404)
    assert "c_elsewhere" in body["detail"]
    body = assert_problem(client.post(url, json={"kind": "synthesize", "input": walk["id"],
                                                 "path": {"points": [[0, 0]]}, "schedule": schedule}), 422)
    assert "points" in body["detail"] and body["errors"][0]["loc"] == ["body", "path"]
