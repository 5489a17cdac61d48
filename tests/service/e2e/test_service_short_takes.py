"""End-to-end: a take that holds less than a gait cycle, uploaded and looped with mirror_half."""
from __future__ import annotations

from e2e_support import new_session, upload, wait_job


def test_short_take_says_what_is_missing_and_loops_mirrored_on_request(server, shared_data):
    session_id, client = new_session(server)
    clip = upload(client, session_id, shared_data / "xia" / "sexy_01_001.bvh")
    analysis = clip["analysis"]
    assert analysis["cycle"] is None
    assert analysis["cycle_error"].startswith("the clip holds a left stance (frames ")
    assert [p["cut"] for p in analysis["partial_stances"]] == ["start", "end"]
    answer = client.post(f"/v1/sessions/{session_id}/jobs", json={"kind": "cycle", "input": clip["id"]})
    assert answer.status_code == 422, answer.text  # known at submit (issue 10): no 202 for a job that cannot run
    assert "no loop cycle" in answer.json()["detail"] and "the clip holds a left stance" in answer.json()["detail"]
    answer = client.post(f"/v1/sessions/{session_id}/jobs",
                         json={"kind": "cycle", "input": clip["id"], "mirror_half": True, "repeat": 2})
    assert answer.status_code == 202, answer.text
    job = wait_job(client, session_id, answer.json()["id"])
    assert job["status"] == "succeeded", job
    report = client.get(job["report"]).json()
    assert report["cycle"]["mirrored"] and "the gait becomes symmetric" in report["warnings"][0]
