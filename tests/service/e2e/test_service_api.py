"""End-to-end: sessions, the clip library, uploads and problem documents, against a real server."""
from __future__ import annotations

import socket
import time

import httpx
import numpy as np
import pytest

from locomotion.io.bvh import read_bvh
from e2e_support import assert_problem, new_session, upload

BROKEN_CHANNEL = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Wrotation
  End Site
  {
    OFFSET 0 10 0
  }
}
MOTION
Frames: 1
Frame Time: 0.0333333
0 0 0 0 0 0
"""


def test_healthz_docs_and_schema_are_served(server):
    health = httpx.get(f"{server.url}/healthz").json()
    assert health["status"] == "ok" and health["workers"] == 2
    assert httpx.get(f"{server.url}/docs").status_code == 200
    schema = httpx.get(f"{server.url}/openapi.json").json()
    assert "/v1/sessions/{sid}/clips" in schema["paths"]


def test_unknown_route_and_method_are_problems(server):
    assert_problem(httpx.get(f"{server.url}/v1/nothing-here"), 404)
    assert_problem(httpx.put(f"{server.url}/v1/sessions"), 405)


def test_multipart_upload_gives_metadata_and_analysis(server, shared_data):
    session_id, client = new_session(server)
    path = shared_data / "bandai" / "walk_normal_001.bvh"
    answer = client.post(f"/v1/sessions/{session_id}/clips", files={"file": (path.name, path.read_bytes())})
    assert answer.status_code == 201, answer.text
    clip = answer.json()
    assert answer.headers["location"] == f"/v1/sessions/{session_id}/clips/{clip['id']}"
    motion = read_bvh(path)
    assert clip["name"] == "walk_normal_001" and clip["origin"] == "upload"
    assert clip["frames"] == motion.frame_count == clip["info"]["frames"]
    assert clip["joints"] == motion.skeleton.joint_count
    assert clip["size"] == path.stat().st_size
    assert clip["info"]["up_axis"] == "y" and clip["info"]["units"] == "cm"
    assert clip["info"]["rig"]["left_ankle"] == "Foot_L"
    analysis = clip["analysis"]
    assert len(analysis["stances"]) >= 4
    for stance in analysis["stances"]:
        assert stance["foot"] in ("left", "right")
        assert 0 <= stance["ss"] <= stance["ms"] <= stance["es"] <= motion.frame_count
    assert {s["foot"] for s in analysis["stances"]} == {"left", "right"}
    assert analysis["cycle"] is not None and analysis["cycle"]["start"] < analysis["cycle"]["end"]
    assert client.get(f"/v1/sessions/{session_id}/clips/{clip['id']}").json() == clip
    listing = client.get(f"/v1/sessions/{session_id}/clips").json()["items"]
    assert [item["id"] for item in listing] == [clip["id"]]
    assert "analysis" not in listing[0]


def test_raw_upload_and_download_round_trip(server, shared_data):
    session_id, client = new_session(server)
    path = shared_data / "bandai" / "walk_tired_001.bvh"
    answer = client.post(f"/v1/sessions/{session_id}/clips", params={"name": "tired"}, content=path.read_bytes(),
                         headers={"Content-Type": "application/octet-stream"})
    assert answer.status_code == 201, answer.text
    clip = answer.json()
    assert clip["name"] == "tired"
    download = client.get(f"/v1/sessions/{session_id}/clips/{clip['id']}/bvh")
    assert download.status_code == 200
    assert 'filename="tired.bvh"' in download.headers["content-disposition"]
    assert download.content == path.read_bytes()
    np.testing.assert_array_equal(read_bvh(download.content).channels, read_bvh(path).channels)


def test_raw_upload_needs_a_name(server, shared_data):
    session_id, client = new_session(server)
    answer = client.post(f"/v1/sessions/{session_id}/clips", content=b"HIERARCHY\n",
                         headers={"Content-Type": "text/plain"})
    body = assert_problem(answer, 422)
    assert body["errors"][0]["loc"] == ["query", "name"]


def test_malformed_bvh_is_a_problem_naming_the_line(server):
    session_id, client = new_session(server)
    answer = client.post(f"/v1/sessions/{session_id}/clips", files={"file": ("broken.bvh", BROKEN_CHANNEL)})
    body = assert_problem(answer, 422)
    assert body["type"] == "/problems/invalid-bvh"
    assert body["line"] == 5
    assert "Wrotation" in body["detail"] and "broken" in body["detail"]
    truncated = BROKEN_CHANNEL.replace("Wrotation", "Yrotation").replace("0 0 0 0 0 0\n", "0 0 0\n")
    body = assert_problem(client.post(f"/v1/sessions/{session_id}/clips", files={"file": ("short.bvh", truncated)}),
                          422)
    assert body["line"] == 14 and "3 values, expected 6" in body["detail"]
    assert httpx.get(f"{server.url}/healthz").status_code == 200


@pytest.mark.parametrize("payload", [
    b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR" + bytes(range(256)) * 4,
    "Ünïcode text that is not BVH at all\n".encode(),
    b"",
    b"HIERARCHY\nROOT Hips\n{\n",
])
def test_non_bvh_uploads_are_problems_and_the_server_keeps_running(server, payload):
    session_id, client = new_session(server)
    answer = client.post(f"/v1/sessions/{session_id}/clips", files={"file": ("x.bvh", payload)})
    body = assert_problem(answer, 422)
    assert body["type"] == "/problems/invalid-bvh"
    assert client.get(f"/v1/sessions/{session_id}/clips").json() == {"items": []}
    assert httpx.get(f"{server.url}/healthz").status_code == 200


def test_upload_without_file_field_or_with_bad_roles(server, shared_data):
    session_id, client = new_session(server)
    body = assert_problem(client.post(f"/v1/sessions/{session_id}/clips", files={"other": ("a.bvh", b"x")}), 422)
    assert body["errors"][0]["loc"] == ["body", "file"]
    path = shared_data / "bandai" / "walk_normal_001.bvh"
    answer = client.post(f"/v1/sessions/{session_id}/clips", files={"file": (path.name, path.read_bytes())},
                         params={"roles": "{not json"})
    assert assert_problem(answer, 422)["errors"][0]["loc"] == ["roles"]
    answer = client.post(f"/v1/sessions/{session_id}/clips", files={"file": (path.name, path.read_bytes())},
                         params={"roles": '{"left_ankle": "NoSuchJoint"}'})
    body = assert_problem(answer, 422)
    assert body["type"] == "/problems/analysis-failed" and "NoSuchJoint" in body["detail"]


def test_rig_roles_given_at_upload_are_kept(server, shared_data):
    session_id, client = new_session(server)
    path = shared_data / "bandai" / "walk_normal_001.bvh"
    answer = client.post(f"/v1/sessions/{session_id}/clips",
                         files={"file": (path.name, path.read_bytes()), "roles": (None, '{"head": "Head"}')})
    assert answer.status_code == 201, answer.text
    clip = answer.json()
    assert clip["roles"] == {"head": "Head"} and clip["info"]["rig"]["head"] == "Head"
    assert client.get(f"/v1/sessions/{session_id}/clips/{clip['id']}").json()["roles"] == {"head": "Head"}


def test_oversized_upload_is_refused_before_the_body_is_read(server):
    """Content-Length over 32 MB: 413 comes back although almost none of the body was sent."""
    session_id, client = new_session(server)
    token = client.headers["authorization"]
    with socket.create_connection(("127.0.0.1", server.port), timeout=10) as sock:
        sock.sendall((f"POST /v1/sessions/{session_id}/clips?name=big HTTP/1.1\r\nHost: x\r\n"
                      f"Authorization: {token}\r\nContent-Type: application/octet-stream\r\n"
                      f"Content-Length: {64 * 1024 * 1024}\r\n\r\nHIERARCHY\n").encode())
        reply = b""
        while chunk := sock.recv(65536):  # the server closes the connection after the answer
            reply += chunk
    reply = reply.decode("latin-1")
    assert reply.startswith("HTTP/1.1 413"), reply[:200]
    assert "application/problem+json" in reply and "33554432" in reply
    assert httpx.get(f"{server.url}/healthz").status_code == 200


def test_oversized_uploads_with_and_without_length(start_server):
    small = start_server(max_upload_bytes=100_000)
    session_id, client = new_session(small)
    blob = b"0 " * 60_000
    body = assert_problem(client.post(f"/v1/sessions/{session_id}/clips", params={"name": "big"}, content=blob), 413)
    assert body["type"] == "/problems/payload-too-large"

    def chunks():  # no Content-Length: the server counts while it reads
        for _ in range(60):
            yield b"0 " * 1000

    answer = client.post(f"/v1/sessions/{session_id}/clips", params={"name": "big"}, content=chunks())
    assert_problem(answer, 413)
    body = assert_problem(client.post(f"/v1/sessions/{session_id}/clips", files={"file": ("big.bvh", blob)}), 413)
    assert "100000" in body["detail"]
    assert client.get(f"/v1/sessions/{session_id}/clips").json() == {"items": []}
    assert httpx.get(f"{small.url}/healthz").status_code == 200


def test_sessions_are_kept_apart(server, shared_data):
    a_id, a = new_session(server)
    b_id, b = new_session(server)
    clip = upload(a, a_id, shared_data / "bandai" / "walk_normal_001.bvh")
    # No token, a wrong token: 401 with a challenge.
    for answer in (httpx.get(f"{server.url}/v1/sessions/{a_id}/clips"),
                   httpx.get(f"{server.url}/v1/sessions/{a_id}", headers={"Authorization": "Bearer nope"}),
                   httpx.get(f"{server.url}/v1/sessions/{a_id}", headers={"Authorization": "Basic eDp5"})):
        assert_problem(answer, 401)
        assert answer.headers["www-authenticate"].startswith("Bearer")
    # B's token on A's session or A's clip: 404, as if they did not exist.
    assert_problem(b.get(f"/v1/sessions/{a_id}"), 404)
    assert_problem(b.get(f"/v1/sessions/{a_id}/clips/{clip['id']}"), 404)
    assert_problem(b.get(f"/v1/sessions/{b_id}/clips/{clip['id']}"), 404)
    assert_problem(b.get(f"/v1/sessions/{b_id}/clips/{clip['id']}/bvh"), 404)
    assert_problem(b.delete(f"/v1/sessions/{b_id}/clips/{clip['id']}"), 404)
    assert_problem(b.delete(f"/v1/sessions/{a_id}"), 404)
    assert a.get(f"/v1/sessions/{a_id}/clips/{clip['id']}").status_code == 200
    assert b.get(f"/v1/sessions/{b_id}/clips").json() == {"items": []}


def test_session_lifecycle(server, shared_data):
    session_id, client = new_session(server)
    info = client.get(f"/v1/sessions/{session_id}").json()
    assert info["id"] == session_id and info["clips"] == 0 and info["jobs"] == 0
    lifetime = (np.datetime64(info["expires_at"].rstrip("Z")) - np.datetime64(info["created_at"].rstrip("Z")))
    assert lifetime == np.timedelta64(7 * 24 * 3600, "s")
    clip = upload(client, session_id, shared_data / "bandai" / "walk_normal_001.bvh")
    assert client.get(f"/v1/sessions/{session_id}").json()["clips"] == 1
    assert client.delete(f"/v1/sessions/{session_id}/clips/{clip['id']}").status_code == 204
    assert_problem(client.get(f"/v1/sessions/{session_id}/clips/{clip['id']}"), 404)
    assert client.delete(f"/v1/sessions/{session_id}").status_code == 204
    assert_problem(client.get(f"/v1/sessions/{session_id}"), 401)
    assert not (server.data_dir / "sessions" / session_id).exists()


def test_keytimes_override_updates_the_analysis(server, shared_data):
    session_id, client = new_session(server)
    clip = upload(client, session_id, shared_data / "bandai" / "walk_normal_001.bvh")
    url = f"/v1/sessions/{session_id}/clips/{clip['id']}/keytimes"
    detected = clip["analysis"]["stances"]
    given = [{"foot": s["foot"], "ss": s["ss"] + 1, "ms": s["ms"] + 1, "es": s["es"]} for s in detected]
    answer = client.patch(url, json={"stances": given})
    assert answer.status_code == 200, answer.text
    patched = answer.json()
    assert patched["keytimes_overridden"] is True
    assert [(s["foot"], s["ss"], s["ms"], s["es"]) for s in patched["analysis"]["stances"]] == \
        [(s["foot"], s["ss"], s["ms"], s["es"]) for s in given]
    assert client.get(f"/v1/sessions/{session_id}/clips/{clip['id']}").json()["analysis"] == patched["analysis"]
    assert client.get(f"/v1/sessions/{session_id}/clips").json()["items"][0]["keytimes_overridden"] is True
    reset = client.patch(url, json={"stances": None}).json()
    assert reset["keytimes_overridden"] is False and reset["analysis"]["stances"] == detected
    frames = clip["frames"]
    for bad in ({"stances": [{"foot": "left", "ss": 5, "ms": 3, "es": 9}]},
                {"stances": [{"foot": "middle", "ss": 1, "ms": 2, "es": 3}]},
                {"stances": [{"foot": "left", "ss": 1, "ms": 2, "es": frames + 5}]},
                {"stances": "all"}, {}):
        assert_problem(client.patch(url, json=bad), 422)


def test_clip_limit_per_session(start_server, shared_data):
    small = start_server(max_clips_per_session=2)
    session_id, client = new_session(small)
    path = shared_data / "bandai" / "walk_normal_001.bvh"
    first = upload(client, session_id, path)
    upload(client, session_id, path)
    body = assert_problem(client.post(f"/v1/sessions/{session_id}/clips", files={"file": (path.name,
                                                                                           path.read_bytes())}), 409)
    assert body["type"] == "/problems/clip-limit" and "2" in body["detail"]
    client.delete(f"/v1/sessions/{session_id}/clips/{first['id']}")
    upload(client, session_id, path)


def test_sessions_expire_and_are_cleaned_up(start_server, shared_data):
    short = start_server(session_ttl_seconds=2, cleanup_interval_seconds=1)
    session_id, client = new_session(short)
    upload(client, session_id, shared_data / "bandai" / "walk_normal_001.bvh")
    assert (short.data_dir / "sessions" / session_id / "clips").is_dir()
    deadline = time.monotonic() + 10
    while (short.data_dir / "sessions" / session_id).exists() and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not (short.data_dir / "sessions" / session_id).exists()
    assert_problem(client.get(f"/v1/sessions/{session_id}"), 401)


def test_new_sessions_get_the_example_library(server):
    pytest.importorskip("locomotion.samples.synth")
    examples = httpx.get(f"{server.url}/healthz").json()["examples"]
    assert examples > 0
    answer = httpx.post(f"{server.url}/v1/sessions")
    assert answer.status_code == 201, answer.text
    assert answer.json()["clips"] == examples
    session_id, token = answer.json()["id"], answer.json()["token"]
    client = server.client(token)
    items = client.get(f"/v1/sessions/{session_id}/clips").json()["items"]
    assert len(items) == examples and {item["origin"] for item in items} == {"example"}
    clip = client.get(f"/v1/sessions/{session_id}/clips/{items[0]['id']}").json()
    assert clip["analysis"]["stances"] and clip["analysis"]["cycle"] is not None
    assert read_bvh(client.get(f"/v1/sessions/{session_id}/clips/{items[0]['id']}/bvh").content).frame_count \
        == clip["frames"]
    # Deleting an example clip in one session leaves the others' alone.
    assert client.delete(f"/v1/sessions/{session_id}/clips/{items[0]['id']}").status_code == 204
    other_id, other = new_session(server, examples=True)
    assert len(other.get(f"/v1/sessions/{other_id}/clips").json()["items"]) == examples
    empty_id, empty = new_session(server, examples=False)
    assert empty.get(f"/v1/sessions/{empty_id}/clips").json() == {"items": []}


def test_a_second_server_on_the_same_data_dir_refuses_to_start(server):
    import subprocess
    import sys
    if server.distributed:
        pytest.skip("with PostgreSQL several API processes share one installation "
                    "(tests/service/e2e/test_service_scale.py)")
    done = subprocess.run([sys.executable, "-m", "locomotion_service", "--port", "0",
                           "--data-dir", str(server.data_dir)], capture_output=True, text=True, timeout=60)
    assert done.returncode == 1
    assert "another server is using the data directory" in done.stderr and "Traceback" not in done.stderr
    assert httpx.get(f"{server.url}/healthz").status_code == 200
