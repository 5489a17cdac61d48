"""End-to-end: the preview page and the API docs are served from the package with nothing from outside,
CORS is off unless configured, and BVH downloads and jobs offer the rotations layout."""
from __future__ import annotations

import re
import warnings
from html.parser import HTMLParser

import numpy as np
import pytest

from locomotion.io.bvh import read_bvh
from locomotion.core.kinematics import global_pose
from e2e_support import assert_problem, new_session, upload, wait_job

URL = re.compile(r"""(?:src|href)=["']([^"']+)["']|from\s+["']([^"']+)["']|import\s+["']([^"']+)["']""")


class _Links(HTMLParser):
    def __init__(self):
        super().__init__()
        self.urls: list[str] = []
        self.importmap: list[str] = []
        self._in_importmap = False

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        self._in_importmap = tag == "script" and attrs.get("type") == "importmap"
        for key in ("src", "href"):
            if attrs.get(key):
                self.urls.append(attrs[key])

    def handle_data(self, data):
        if self._in_importmap:
            self.importmap.extend(re.findall(r'"(/[^"]+)"', data))


def _module_imports(text: str) -> list[str]:
    return [m for m in re.findall(r"""(?:^|\n)\s*import\s[^;]*?from\s+["']([^"']+)["']""", text)]


def test_the_page_and_every_asset_it_loads_come_from_the_server(server):
    page = server.client().get("/")
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    links = _Links()
    links.feed(page.text)
    assert "/static/vendor/three/build/three.module.js" in links.importmap
    assert "/static/vendor/three/examples/jsm/" in links.importmap
    local = [u for u in links.urls if not u.startswith(("data:", "#"))]
    assert all(u.startswith("/") for u in local), f"the page loads from elsewhere: {local}"
    client = server.client()
    seen, queue = set(), [u for u in local if u.startswith("/static/")]
    while queue:  # follow the page's ES module imports through to three.js
        url = queue.pop()
        if url in seen:
            continue
        seen.add(url)
        answer = client.get(url)
        assert answer.status_code == 200, url
        if url.endswith(".js"):
            for target in _module_imports(answer.text):
                if target == "three":
                    target = "/static/vendor/three/build/three.module.js"
                elif target.startswith("three/addons/"):
                    target = "/static/vendor/three/examples/jsm/" + target.removeprefix("three/addons/")
                elif target.startswith("."):
                    target = url.rsplit("/", 1)[0] + "/" + target
                    while "/./" in target or "/../" in target:
                        target = re.sub(r"/\./", "/", re.sub(r"/[^/]+/\.\./", "/", target, count=1))
                assert target.startswith("/static/"), f"{url} imports {target} from outside"
                queue.append(target)
    assert {"/static/preview/preview.js", "/static/preview/player.js", "/static/vendor/three/build/three.core.js",
            "/static/vendor/three/examples/jsm/loaders/BVHLoader.js"} <= seen
    assert client.get("/app", follow_redirects=False).headers["location"] == "/"


@pytest.mark.parametrize("page, marker", [("/docs", "SwaggerUIBundle"), ("/redoc", "<redoc")])
def test_the_api_docs_load_their_assets_from_the_package(server, page, marker):
    client = server.client()
    answer = client.get(page)
    assert answer.status_code == 200 and marker in answer.text
    urls = [a or b or c for a, b, c in URL.findall(answer.text)]
    assert urls and all(u.startswith("/static/vendor-docs/") for u in urls), urls
    assert "fonts.googleapis" not in answer.text and "cdn.jsdelivr" not in answer.text
    for url in urls:
        assert client.get(url).status_code == 200, url
    assert "'/openapi.json'" in answer.text or '"/openapi.json"' in answer.text


def test_cors_is_off_by_default_and_follows_the_setting(server, start_server):
    preflight = {"Origin": "http://tools.example", "Access-Control-Request-Method": "POST",
                 "Access-Control-Request-Headers": "authorization"}
    plain = server.client().options("/v1/sessions", headers=preflight)
    assert "access-control-allow-origin" not in plain.headers
    cors = start_server(cors_origins="http://tools.example, http://other.example")
    allowed = cors.client().options("/v1/sessions", headers=preflight)
    assert allowed.status_code == 200
    assert allowed.headers["access-control-allow-origin"] == "http://tools.example"
    assert "authorization" in allowed.headers["access-control-allow-headers"].lower()
    refused = cors.client().options("/v1/sessions", headers={**preflight, "Origin": "http://evil.example"})
    assert "access-control-allow-origin" not in refused.headers
    created = cors.client().post("/v1/sessions", params={"examples": "false"}, headers={"Origin": "http://tools.example"})
    assert created.status_code == 201 and created.headers["access-control-allow-origin"] == "http://tools.example"
    assert "location" in created.headers.get("access-control-expose-headers", "").lower()


def _same_world_positions(a, b, leg_length: float) -> float:
    pa, pb = global_pose(a).positions, global_pose(b).positions
    assert pa.shape == pb.shape
    return float(np.abs(pa - pb).max() / leg_length)


def test_rotations_layout_downloads_and_job_option(server, shared_data):
    session_id, client = new_session(server)
    source = shared_data / "bandai" / "walk_normal_001.bvh"
    clip = upload(client, session_id, source)
    base = f"/v1/sessions/{session_id}/clips/{clip['id']}"
    stored = client.get(f"{base}/bvh")
    assert stored.content == source.read_bytes()
    assert client.get(f"{base}/bvh", params={"layout": "source"}).content == stored.content
    rotations = client.get(f"{base}/bvh", params={"layout": "rotations"})
    assert rotations.status_code == 200 and 'filename="walk_normal_001.bvh"' in rotations.headers["content-disposition"]
    motion = read_bvh(rotations.content)
    names = motion.skeleton.names
    assert names == read_bvh(source).skeleton.names
    assert np.allclose(motion.skeleton.offsets[0], 0)
    moving = [names[j] for j in range(1, len(names)) if "Xposition" in motion.skeleton.channels[j]]
    assert moving == ["Hips"], moving  # joint_Root stands still; only the Hips really translate
    leg = clip["analysis"]["leg_length"]
    assert _same_world_positions(motion, read_bvh(source), leg) < 1e-3
    assert client.get(f"{base}/bvh", params={"layout": "rotations"}).content == rotations.content  # made once
    assert_problem(client.get(f"{base}/bvh", params={"layout": "sideways"}), 422)

    answer = client.post(f"/v1/sessions/{session_id}/jobs", json={"kind": "cycle", "input": clip["id"],
                                                                   "layout": "rotations"})
    assert answer.status_code == 202, answer.text
    job = wait_job(client, session_id, answer.json()["id"])
    assert job["status"] == "succeeded" and job["params"]["layout"] == "rotations"
    result = read_bvh(client.get(job["result"]).content)
    assert np.allclose(result.skeleton.offsets[0], 0) and "Xposition" not in result.skeleton.channels[2]
    notes = client.get(job["report"]).json()["layout_warnings"]
    assert len(notes) == 1 and notes[0].startswith("joint 'Hips': its position channels move"), notes
    plain = wait_job(client, session_id, client.post(f"/v1/sessions/{session_id}/jobs", json={
        "kind": "cycle", "input": clip["id"]}).json()["id"])
    plain_result = client.get(plain["result"])
    converted = client.get(plain["result"], params={"layout": "rotations"})
    assert converted.status_code == 200
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert _same_world_positions(read_bvh(converted.content), read_bvh(plain_result.content), leg) < 1e-3
    assert "layout_warnings" not in client.get(plain["report"]).json()
