"""End-to-end: plots of clips and jobs, rendered once in the render process, kept with the clip or job, ETag'd."""
from __future__ import annotations

import struct
import xml.etree.ElementTree as ET

import pytest

from locomotion_service.routes import plots as plot_routes
from e2e_support import assert_problem, new_session, upload, wait_job


def _png_size(data: bytes) -> tuple[int, int]:
    assert data[:8] == b"\x89PNG\r\n\x1a\n", "not a PNG"
    assert data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def test_the_service_knows_the_librarys_plot_kinds():
    from locomotion import plots
    assert plot_routes.CLIP_KINDS == plots.CLIP_KINDS
    assert plot_routes.REPORT_KINDS == plots.REPORT_KINDS


@pytest.fixture(scope="module")
def transfer(server, shared_data):
    session_id, client = new_session(server)
    walk = upload(client, session_id, shared_data / "bandai" / "walk_normal_001.bvh")
    tired = upload(client, session_id, shared_data / "bandai" / "walk_tired_001.bvh")
    answer = client.post(f"/v1/sessions/{session_id}/jobs", json={"kind": "transfer", "input": walk["id"],
                                                                   "timing": tired["id"]})
    assert answer.status_code == 202, answer.text
    job = wait_job(client, session_id, answer.json()["id"], timeout=120)
    assert job["status"] == "succeeded", job
    return session_id, client, walk, tired, job


def test_clip_plots_are_images_made_once_and_etagged(server, transfer):
    session_id, client, walk, _, _ = transfer
    base = f"/v1/sessions/{session_id}/clips/{walk['id']}/plots"
    first = client.get(f"{base}/gait.png", params={"width": 800, "height": 450})
    assert first.status_code == 200, first.text
    assert first.headers["content-type"] == "image/png" and _png_size(first.content) == (800, 450)
    etag = first.headers["etag"]
    folder = server.data_dir / "sessions" / session_id / "derived" / walk["id"]
    kept = sorted(p.name for p in folder.glob("plot-gait-*"))
    assert len(kept) == 1 and kept[0].endswith(".png")
    again = client.get(f"{base}/gait.png", params={"width": 800, "height": 450})
    assert again.content == first.content and again.headers["etag"] == etag
    unchanged = client.get(f"{base}/gait.png", params={"width": 800, "height": 450}, headers={"If-None-Match": etag})
    assert unchanged.status_code == 304 and unchanged.content == b"" and unchanged.headers["etag"] == etag
    assert client.get(f"{base}/gait.png", params={"width": 800, "height": 450},
                      headers={"If-None-Match": '"other"'}).status_code == 200
    other_size = client.get(f"{base}/gait.png")
    assert _png_size(other_size.content) == (1000, 600) and other_size.headers["etag"] != etag

    svg = client.get(f"{base}/gait.svg")
    assert svg.status_code == 200 and svg.headers["content-type"].startswith("image/svg+xml")
    root = ET.fromstring(svg.content)
    assert root.tag.endswith("svg")
    for kind in ("curves", "path"):
        answer = client.get(f"{base}/{kind}.png")
        assert answer.status_code == 200 and _png_size(answer.content) == (1000, 600), kind


def test_new_key_times_make_a_new_plot(transfer):
    session_id, client, walk, _, _ = transfer
    url = f"/v1/sessions/{session_id}/clips/{walk['id']}/plots/gait.svg"
    before = client.get(url)
    stances = [{k: s[k] for k in ("foot", "ss", "ms", "es")} for s in walk["analysis"]["stances"][:-1]]
    patched = client.patch(f"/v1/sessions/{session_id}/clips/{walk['id']}/keytimes", json={"stances": stances})
    assert patched.status_code == 200, patched.text
    after = client.get(url, headers={"If-None-Match": before.headers["etag"]})
    assert after.status_code == 200 and after.headers["etag"] != before.headers["etag"]
    assert client.patch(f"/v1/sessions/{session_id}/clips/{walk['id']}/keytimes",
                        json={"stances": None}).status_code == 200
    assert client.get(url).headers["etag"] == before.headers["etag"]


def test_job_plots_of_a_transfer(server, transfer):
    session_id, client, _, _, job = transfer
    base = f"/v1/sessions/{session_id}/jobs/{job['id']}/plots"
    report = client.get(job["report"]).json()
    for kind in ("gait", "curves", "phases", "upper-body", "warp", "path"):
        answer = client.get(f"{base}/{kind}.png", params={"width": 640, "height": 400})
        assert answer.status_code == 200, (kind, answer.text)
        assert _png_size(answer.content) == (640, 400)
        assert client.get(f"{base}/{kind}.png", params={"width": 640, "height": 400},
                          headers={"If-None-Match": answer.headers["etag"]}).status_code == 304
    svg = client.get(f"{base}/warp.svg")
    assert svg.status_code == 200 and ET.fromstring(svg.content).tag.endswith("svg")
    quality = client.get(f"{base}/quality.png")
    if isinstance(report.get("quality"), dict):
        assert quality.status_code == 200
    else:
        assert "quality" in assert_problem(quality, 422)["detail"]


def test_plot_problems(server, transfer):
    session_id, client, walk, _, job = transfer
    clip_base = f"/v1/sessions/{session_id}/clips/{walk['id']}/plots"
    body = assert_problem(client.get(f"{clip_base}/sideways.png"), 404)
    assert body["type"] == "/problems/unknown-plot" and "gait" in body["detail"]
    body = assert_problem(client.get(f"{clip_base}/warp.png"), 422)
    assert body["type"] == "/problems/plot-needs-report" and "/jobs/" in body["detail"]
    assert_problem(client.get(f"{clip_base}/gait.jpg"), 422)
    assert_problem(client.get(f"{clip_base}/gait.png", params={"width": 10}), 422)
    assert_problem(client.get(f"/v1/sessions/{session_id}/clips/c_0000000000000000/plots/gait.png"), 404)
    assert_problem(client.get(f"/v1/sessions/{session_id}/jobs/{job['id']}/plots/sideways.svg"), 404)
    assert_problem(client.get(f"/v1/sessions/{session_id}/jobs/j_0000000000000000/plots/gait.png"), 404)
    assert_problem(server.client().get(f"{clip_base}/gait.png"), 401)

    cycle = client.post(f"/v1/sessions/{session_id}/jobs", json={"kind": "cycle", "input": walk["id"]}).json()
    done = wait_job(client, session_id, cycle["id"])
    body = assert_problem(client.get(f"/v1/sessions/{session_id}/jobs/{cycle['id']}/plots/phases.png"), 422)
    assert body["type"] == "/problems/plot-unavailable" and "phases" in body["detail"]
    assert done["status"] == "succeeded"
    assert server.alive()


def test_only_the_newest_sizes_of_a_plot_are_kept(server, transfer):
    session_id, client, _, tired, _ = transfer
    url = f"/v1/sessions/{session_id}/clips/{tired['id']}/plots/path.svg"
    for width in range(300, 300 + 10 * 20, 20):
        assert client.get(url, params={"width": width, "height": 300}).status_code == 200
    folder = server.data_dir / "sessions" / session_id / "derived" / tired["id"]
    kept = sorted(p.name for p in folder.glob("plot-path-*"))
    assert len(kept) == plot_routes.KEEP_PER_KIND
    assert any(name.startswith("plot-path-480x300-") for name in kept)  # the newest stays
    assert client.get(url, params={"width": 300, "height": 300}).status_code == 200  # an evicted one is made again


def test_deleting_a_clip_drops_its_plots(server, shared_data):
    session_id, client = new_session(server)
    clip = upload(client, session_id, shared_data / "bandai" / "walk_sad_001.bvh")
    assert client.get(f"/v1/sessions/{session_id}/clips/{clip['id']}/plots/curves.svg").status_code == 200
    folder = server.data_dir / "sessions" / session_id / "derived" / clip["id"]
    assert any(folder.iterdir())
    assert client.delete(f"/v1/sessions/{session_id}/clips/{clip['id']}").status_code == 204
    assert not folder.exists()
    assert_problem(client.get(f"/v1/sessions/{session_id}/clips/{clip['id']}/plots/curves.svg"), 404)


def test_a_plot_renders_off_the_event_loop(start_server, shared_data):
    """While the first plot of a fresh server is being made (the render process starts, matplotlib loads),
    the API keeps answering: the plot is not drawn on the event loop."""
    import threading

    server = start_server()
    session_id, client = new_session(server)
    clip = upload(client, session_id, shared_data / "bandai" / "walk_happy_001.bvh")
    answers = {}

    def ask_for_plot():
        answers["plot"] = client.get(f"/v1/sessions/{session_id}/clips/{clip['id']}/plots/curves.png")

    plotting = threading.Thread(target=ask_for_plot)
    plotting.start()
    health = [server.client().get("/healthz").status_code for _ in range(3)]
    listing = client.get(f"/v1/sessions/{session_id}/clips").status_code
    still_plotting = plotting.is_alive()
    plotting.join(timeout=120)
    assert health == [200, 200, 200] and listing == 200
    assert still_plotting, "the plot was done before the API answered: nothing was shown"
    assert answers["plot"].status_code == 200 and _png_size(answers["plot"].content) == (1000, 600)
