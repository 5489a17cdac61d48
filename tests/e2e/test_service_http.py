"""End-to-end HTTP conventions against a real server: cacheable and resumable downloads, methods
(Allow, OPTIONS, HEAD), media types, problem type pages, pagination, Idempotency-Key."""
from __future__ import annotations

import httpx
import pytest

from locomotion.bvh import write_bvh
from locomotion.synth import synth_walk
from service_support import assert_problem, new_session, wait_job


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
