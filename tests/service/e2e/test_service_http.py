"""End-to-end HTTP conventions against a real server: cacheable and resumable downloads, methods
(Allow, OPTIONS, HEAD), media types, problem type pages, pagination, Idempotency-Key."""
from __future__ import annotations

import httpx
import pytest

from locomotion.io.bvh import write_bvh
from locomotion.samples.synth import synth_walk
from e2e_support import assert_problem, new_session, wait_job


@pytest.fixture(scope="module")
def walk_bytes() -> bytes:
    return write_bvh(synth_walk("basic", cycles=2, fps=30).motion).encode()


@pytest.fixture(scope="module")
def tired_bytes() -> bytes:
    return write_bvh(synth_walk("tired", cycles=2, fps=30).motion).encode()


def _upload(client: httpx.Client, sid: str, data: bytes, name: str, **headers) -> httpx.Response:
    return client.post(f"/v1/sessions/{sid}/clips", files={"file": (f"{name}.bvh", data)}, headers=headers)


def test_downloads_are_cacheable_conditional_and_resumable(server, walk_bytes):
    sid, client = new_session(server)
    clip = _upload(client, sid, walk_bytes, "walk").json()
    url = f"/v1/sessions/{sid}/clips/{clip['id']}/bvh"
    full = client.get(url)
    assert full.status_code == 200 and full.content == walk_bytes
    assert full.headers["content-type"] == "application/octet-stream"
    assert full.headers["accept-ranges"] == "bytes"
    assert "immutable" in full.headers["cache-control"] and "max-age=" in full.headers["cache-control"]
    assert full.headers["content-disposition"] == 'attachment; filename="walk.bvh"'
    etag, modified = full.headers["etag"], full.headers["last-modified"]
    assert etag.startswith('"') and etag.endswith('"')

    assert client.get(url).headers["etag"] == etag  # the same content keeps its validator
    not_modified = client.get(url, headers={"If-None-Match": etag})
    assert not_modified.status_code == 304 and not_modified.content == b"" and not_modified.headers["etag"] == etag
    assert client.get(url, headers={"If-None-Match": f'W/{etag}, "other"'}).status_code == 304
    assert client.get(url, headers={"If-None-Match": '"other"'}).status_code == 200
    assert client.get(url, headers={"If-Modified-Since": modified}).status_code == 304

    part = client.get(url, headers={"Range": "bytes=10-99"})
    assert part.status_code == 206 and part.content == walk_bytes[10:100]
    assert part.headers["content-range"] == f"bytes 10-99/{len(walk_bytes)}"
    assert part.headers["content-length"] == "90"
    tail = client.get(url, headers={"Range": "bytes=-50"})
    assert tail.status_code == 206 and tail.content == walk_bytes[-50:]
    rest = client.get(url, headers={"Range": "bytes=100-"})
    assert rest.content == walk_bytes[100:]
    # A resumed download: the parts put together are the file.
    assert part.content + rest.content == walk_bytes[10:] and client.get(
        url, headers={"Range": "bytes=0-9"}).content + part.content + rest.content == walk_bytes
    # If-Range with a stale validator gets the whole file again.
    stale = client.get(url, headers={"Range": "bytes=10-99", "If-Range": '"not-the-etag"'})
    assert stale.status_code == 200 and stale.content == walk_bytes
    assert client.get(url, headers={"Range": "bytes=10-99", "If-Range": etag}).status_code == 206
    outside = client.get(url, headers={"Range": f"bytes={len(walk_bytes)}-"})
    body = assert_problem(outside, 416)
    assert body["type"] == "/problems/range-not-satisfiable"
    assert outside.headers["content-range"] == f"bytes */{len(walk_bytes)}"

    head = client.head(url)
    assert head.status_code == 200 and head.content == b""
    assert head.headers["content-length"] == str(len(walk_bytes)) and head.headers["etag"] == etag


def test_job_results_are_immutable_downloads_too(server, walk_bytes, tired_bytes):
    sid, client = new_session(server)
    walk = _upload(client, sid, walk_bytes, "walk").json()["id"]
    tired = _upload(client, sid, tired_bytes, "tired").json()["id"]
    job = client.post(f"/v1/sessions/{sid}/jobs", json={"kind": "transfer", "input": walk, "timing": tired}).json()
    assert wait_job(client, sid, job["id"])["status"] == "succeeded"
    url = f"/v1/sessions/{sid}/jobs/{job['id']}/result"
    result = client.get(url)
    assert result.status_code == 200 and result.content.startswith(b"HIERARCHY")
    assert result.headers["content-disposition"] == 'attachment; filename="walk_transfer.bvh"'
    assert client.get(url, headers={"If-None-Match": result.headers["etag"]}).status_code == 304
    assert client.get(url, headers={"Range": "bytes=0-8"}).content == b"HIERARCHY"
    head = client.head(url)
    assert head.status_code == 200 and head.headers["content-length"] == str(len(result.content))


def test_sessions_are_created_with_a_location(server):
    answer = httpx.post(f"{server.url}/v1/sessions", params={"examples": "false"})
    assert answer.status_code == 201
    sid = answer.json()["id"]
    assert answer.headers["location"] == f"/v1/sessions/{sid}"
    followed = httpx.get(f"{server.url}{answer.headers['location']}",
                         headers={"Authorization": f"Bearer {answer.json()['token']}"})
    assert followed.status_code == 200 and followed.json()["id"] == sid


def test_405_lists_every_method_and_options_and_head_are_answered(server):
    sid, client = new_session(server)
    answer = client.put(f"/v1/sessions/{sid}/clips")
    body = assert_problem(answer, 405)
    assert body["type"] == "/problems/method-not-allowed"
    assert set(answer.headers["allow"].replace(" ", "").split(",")) == {"GET", "HEAD", "POST", "OPTIONS"}
    options = client.options(f"/v1/sessions/{sid}/clips")
    assert options.status_code == 204 and options.headers["allow"] == answer.headers["allow"]
    session_allow = client.options(f"/v1/sessions/{sid}").headers["allow"]
    assert set(session_allow.replace(" ", "").split(",")) == {"GET", "HEAD", "DELETE", "OPTIONS"}
    assert set(client.options("/v1/sessions").headers["allow"].replace(" ", "").split(",")) == {"POST", "OPTIONS"}
    head = client.head(f"/v1/sessions/{sid}/clips")
    listing = client.get(f"/v1/sessions/{sid}/clips")
    assert head.status_code == 200 and head.content == b""
    assert head.headers["content-length"] == listing.headers["content-length"]
    assert_problem(client.options("/v1/nothing-here"), 404)


def test_a_body_of_the_wrong_media_type_is_a_415(server, walk_bytes):
    sid, client = new_session(server)
    answer = client.post(f"/v1/sessions/{sid}/clips", params={"name": "x"}, content=walk_bytes,
                         headers={"Content-Type": "application/x-www-form-urlencoded"})
    body = assert_problem(answer, 415)
    assert body["type"] == "/problems/unsupported-media-type"
    assert "multipart/form-data" in answer.headers["accept-post"]
    assert "application/octet-stream" in body["detail"]
    job = client.post(f"/v1/sessions/{sid}/jobs", content=b'{"kind": "cycle", "input": "c_1"}',
                      headers={"Content-Type": "text/plain"})
    assert assert_problem(job, 415)["type"] == "/problems/unsupported-media-type"
    assert job.headers["accept-post"] == "application/json"
    patch = client.patch(f"/v1/sessions/{sid}/clips/c_1/keytimes", content=b"{}",
                         headers={"Content-Type": "text/csv"})
    assert_problem(patch, 415)
    assert patch.headers["accept-patch"] == "application/json"
    # The raw types are still read: octet-stream (what the spec declares), text/plain, and none at all.
    for media_type in ("application/octet-stream", "text/plain", None):
        headers = {"Content-Type": media_type} if media_type else {}
        request = client.build_request("POST", f"/v1/sessions/{sid}/clips", params={"name": "raw"},
                                       content=walk_bytes, headers=headers)
        assert media_type is not None or "content-type" not in request.headers
        assert client.send(request).status_code == 201
    # Authentication comes first: without a token, the media type does not matter.
    assert_problem(httpx.post(f"{server.url}/v1/sessions/{sid}/jobs", content=b"x",
                              headers={"Content-Type": "text/plain"}), 401)


def test_every_problem_type_resolves_to_a_page(server, walk_bytes):
    sid, client = new_session(server)
    seen = [
        assert_problem(client.put(f"/v1/sessions/{sid}/clips"), 405),
        assert_problem(client.get("/v1/nothing-here"), 404),
        assert_problem(httpx.get(f"{server.url}/v1/sessions/{sid}/clips"), 401),
        assert_problem(client.post(f"/v1/sessions/{sid}/clips", files={"file": ("x.bvh", b"nonsense")}), 422),
        assert_problem(client.post(f"/v1/sessions/{sid}/clips", content=b"--x\r\nbroken",
                                   headers={"Content-Type": "multipart/form-data"}), 400),
        assert_problem(client.get(f"/v1/sessions/{sid}/clips", params={"limit": 0}), 422),
    ]
    for problem in seen:
        assert problem["type"].startswith("/problems/"), problem
        page = httpx.get(f"{server.url}{problem['type']}")
        assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
        assert problem["title"] in page.text
        described = httpx.get(f"{server.url}{problem['type']}", headers={"Accept": "application/json"}).json()
        assert described["type"] == problem["type"] and described["status"] == problem["status"]
        assert len(described["description"]) > len(described["title"])
    index = httpx.get(f"{server.url}/problems", headers={"Accept": "application/json"}).json()["items"]
    for entry in index:
        assert httpx.get(f"{server.url}{entry['type']}").status_code == 200
    assert {"/problems/invalid-bvh", "/problems/idempotency-key-reused"} <= {e["type"] for e in index}
    assert_problem(httpx.get(f"{server.url}/problems/no-such-problem"), 404)


def test_lists_are_paginated_with_next_links(server, walk_bytes):
    sid, client = new_session(server)
    ids = [_upload(client, sid, walk_bytes, f"walk{k}").json()["id"] for k in range(5)]
    first = client.get(f"/v1/sessions/{sid}/clips", params={"limit": 2})
    page = first.json()
    assert [item["id"] for item in page["items"]] == ids[:2]
    assert page["next"] == f"/v1/sessions/{sid}/clips?limit=2&offset=2"
    assert first.headers["link"] == f'<{page["next"]}>; rel="next"'
    seen = []
    url = f"/v1/sessions/{sid}/clips?limit=2"
    while url:
        page = client.get(url).json()
        seen += [item["id"] for item in page["items"]]
        url = page.get("next")
    assert seen == ids
    last = client.get(f"/v1/sessions/{sid}/clips", params={"limit": 2, "offset": 4})
    assert "next" not in last.json() and "link" not in last.headers
    assert [item["id"] for item in client.get(f"/v1/sessions/{sid}/clips").json()["items"]] == ids
    too_big = client.get(f"/v1/sessions/{sid}/clips", params={"limit": 1001})
    assert assert_problem(too_big, 422)["errors"][0]["loc"] == ["query", "limit"]
    jobs = [client.post(f"/v1/sessions/{sid}/jobs", json={"kind": "cycle", "input": ids[0]}).json()["id"]
            for _ in range(3)]
    for job in jobs:
        wait_job(client, sid, job)
    page = client.get(f"/v1/sessions/{sid}/jobs", params={"limit": 2}).json()
    assert [item["id"] for item in page["items"]] == jobs[:2]
    assert [item["id"] for item in client.get(page["next"]).json()["items"]] == jobs[2:]


def test_idempotency_key_on_clips_and_jobs(server, walk_bytes, tired_bytes):
    sid, client = new_session(server)
    key = {"Idempotency-Key": "upload-0001"}
    first = _upload(client, sid, walk_bytes, "walk", **key)
    again = _upload(client, sid, walk_bytes, "walk", **key)  # a retry: another multipart boundary, same request
    assert first.status_code == again.status_code == 201
    assert again.json() == first.json() and again.headers["location"] == first.headers["location"]
    assert again.headers["idempotent-replayed"] == "true" and "idempotent-replayed" not in first.headers
    assert len(client.get(f"/v1/sessions/{sid}/clips").json()["items"]) == 1
    other = _upload(client, sid, tired_bytes, "walk", **key)
    assert assert_problem(other, 422)["type"] == "/problems/idempotency-key-reused"
    walk = first.json()["id"]
    tired = _upload(client, sid, tired_bytes, "tired").json()["id"]

    body = {"kind": "transfer", "input": walk, "timing": tired}
    job_key = {"Idempotency-Key": "job-0001"}
    one = client.post(f"/v1/sessions/{sid}/jobs", json=body, headers=job_key)
    two = client.post(f"/v1/sessions/{sid}/jobs", json=dict(reversed(body.items())), headers=job_key)
    assert one.status_code == two.status_code == 202
    assert one.json()["id"] == two.json()["id"] and one.headers["location"] == two.headers["location"]
    assert [job["id"] for job in client.get(f"/v1/sessions/{sid}/jobs").json()["items"]] == [one.json()["id"]]
    changed = client.post(f"/v1/sessions/{sid}/jobs", json={**body, "cycles": 2}, headers=job_key)
    assert assert_problem(changed, 422)["type"] == "/problems/idempotency-key-reused"
    # Keys are per session and per route; a failed request frees its key.
    assert client.post(f"/v1/sessions/{sid}/jobs", json=body, headers=key).status_code == 202
    missing = client.post(f"/v1/sessions/{sid}/jobs", json={**body, "input": "c_none"},
                          headers={"Idempotency-Key": "job-0002"})
    assert_problem(missing, 404)
    assert client.post(f"/v1/sessions/{sid}/jobs", json=body, headers={"Idempotency-Key": "job-0002"}
                       ).status_code == 202
    other_sid, other_client = new_session(server)
    assert _upload(other_client, other_sid, walk_bytes, "walk", **{"Idempotency-Key": "job-0001"}).status_code == 201
    assert_problem(client.post(f"/v1/sessions/{sid}/jobs", json=body, headers={"Idempotency-Key": "x" * 256}), 422)


def test_idempotency_keys_survive_a_restart(start_server, walk_bytes):
    server = start_server()
    sid, client = new_session(server)
    first = _upload(client, sid, walk_bytes, "walk", **{"Idempotency-Key": "k1"})
    server.stop()
    server.start()
    again = _upload(server.client(client.headers["authorization"].split()[1]), sid, walk_bytes, "walk",
                    **{"Idempotency-Key": "k1"})
    assert again.status_code == 201 and again.json()["id"] == first.json()["id"]
