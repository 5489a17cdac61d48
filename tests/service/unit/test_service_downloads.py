"""locomotion_service/http/downloads.py on content bigger than SMALL_FILE (streamed in chunks) and on bytes,
through a minimal app with the methods middleware (HEAD) and the problem handlers (416)."""
from __future__ import annotations

import asyncio
import os

import httpx
import pytest
from fastapi import FastAPI, Request

from locomotion_service.http.downloads import CHUNK, SMALL_FILE, content_disposition, immutable_download
from locomotion_service.http.methods import MethodsMiddleware
from locomotion_service.http.problems import install_handlers


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    big = tmp_path_factory.mktemp("big") / "big.bvh"
    data = os.urandom(SMALL_FILE * 3 + 12345)
    big.write_bytes(data)
    app = FastAPI()
    install_handlers(app)
    app.add_middleware(MethodsMiddleware, routes=app.router.routes)

    @app.get("/file")
    def file(request: Request):
        return immutable_download(request, big, filename="big.bvh")

    @app.get("/bytes")
    def made(request: Request):
        return immutable_download(request, b"0123456789", filename="plot é.png", media_type="image/png",
                                  etag="plot-v1", last_modified=1_700_000_000)

    yield _Client(app), data


class _Client:
    """Requests to the ASGI app in this process (httpx's ASGI transport)."""

    def __init__(self, app):
        self.app = app

    def request(self, method: str, url: str, headers: dict | None = None) -> httpx.Response:
        async def send() -> httpx.Response:
            async with httpx.AsyncClient(transport=httpx.ASGITransport(app=self.app), base_url="http://test") as c:
                return await c.request(method, url, headers=headers)
        return asyncio.run(send())

    def get(self, url: str, headers: dict | None = None) -> httpx.Response:
        return self.request("GET", url, headers)

    def head(self, url: str, headers: dict | None = None) -> httpx.Response:
        return self.request("HEAD", url, headers)


def test_a_big_file_streams_whole_and_in_ranges(served):
    client, data = served
    whole = client.get("/file")
    assert whole.status_code == 200 and whole.content == data
    assert whole.headers["content-length"] == str(len(data))
    first, last = CHUNK - 10, 2 * SMALL_FILE + 7  # across chunk boundaries, past the read-at-once size
    part = client.get("/file", headers={"Range": f"bytes={first}-{last}"})
    assert part.status_code == 206 and part.content == data[first:last + 1]
    assert part.headers["content-range"] == f"bytes {first}-{last}/{len(data)}"
    head = client.head("/file")
    assert head.status_code == 200 and head.content == b"" and head.headers["content-length"] == str(len(data))
    several = client.get("/file", headers={"Range": "bytes=0-1,5-6"})
    assert several.status_code == 200 and several.content == data  # several ranges: the whole file
    unsatisfiable = client.get("/file", headers={"Range": "bytes=-0"})
    assert unsatisfiable.status_code == 416 and unsatisfiable.json()["type"] == "/problems/range-not-satisfiable"


def test_bytes_with_a_given_validator(served):
    client, _ = served
    answer = client.get("/bytes")
    assert answer.content == b"0123456789" and answer.headers["etag"] == '"plot-v1"'
    assert answer.headers["content-type"] == "image/png"
    assert answer.headers["last-modified"] == "Tue, 14 Nov 2023 22:13:20 GMT"
    assert answer.headers["content-disposition"] == content_disposition("plot é.png")
    assert "filename*=utf-8''plot%20%C3%A9.png" in answer.headers["content-disposition"]
    assert client.get("/bytes", headers={"If-None-Match": '"plot-v1"'}).status_code == 304
    assert client.get("/bytes", headers={"If-Modified-Since": "Tue, 14 Nov 2023 22:13:20 GMT"}).status_code == 304
    assert client.get("/bytes", headers={"If-Modified-Since": "Tue, 14 Nov 2023 22:13:19 GMT"}).status_code == 200
    assert client.get("/bytes", headers={"Range": "bytes=2-4"}).content == b"234"
    stale = client.get("/bytes", headers={"Range": "bytes=2-4", "If-Range": "Tue, 14 Nov 2023 22:13:21 GMT"})
    assert stale.status_code == 200 and stale.content == b"0123456789"
    fresh = client.get("/bytes", headers={"Range": "bytes=2-4", "If-Range": "Tue, 14 Nov 2023 22:13:20 GMT"})
    assert fresh.status_code == 206
