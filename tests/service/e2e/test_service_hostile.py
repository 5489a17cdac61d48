"""End-to-end: the requests of issue 10, each as a hostile user sent it, against a real server.

F is the shared walk_normal_001.bvh. Every answer must be a 4xx problem document naming what is
wrong (or a success), the API process must stay small and keep answering, and nothing stored is lost.
"""
from __future__ import annotations

import re
import socket
import threading
from pathlib import Path

import httpx
import pytest

from e2e_support import assert_problem, new_session, upload

API_MEMORY_MB = 500


def rss_mb(pid: int) -> float:
    """Resident memory of a process (VmRSS), in MB."""
    status = Path(f"/proc/{pid}/status").read_text()
    return int(re.search(r"VmRSS:\s+(\d+) kB", status).group(1)) / 1024


def bytes_read(pid: int) -> int:
    """Bytes a process has read by read/recv calls so far (rchar of /proc/PID/io), sockets included."""
    return int(re.search(r"rchar:\s+(\d+)", Path(f"/proc/{pid}/io").read_text()).group(1))


def peak_rss_mb(pid: int) -> float:
    """Peak resident memory of a process so far (VmHWM), in MB."""
    status = Path(f"/proc/{pid}/status").read_text()
    return int(re.search(r"VmHWM:\s+(\d+) kB", status).group(1)) / 1024


@pytest.fixture(scope="module")
def walk(shared_data) -> bytes:
    return (shared_data / "bandai" / "walk_normal_001.bvh").read_bytes()


@pytest.fixture(scope="module")
def hostile(start_server):
    """One server for this module, with the default limits."""
    return start_server()


def frame_time_line(data: bytes) -> int:
    return data[:data.index(b"Frame Time")].count(b"\n") + 1


@pytest.mark.parametrize("frame_time", [b"0.000001", b"0.00000001", b"1e-12", b"1e300"])
def test_a_clip_claiming_an_absurd_frame_time_is_a_422_naming_the_line(hostile, walk, frame_time):
    session_id, client = new_session(hostile)
    data = re.sub(rb"Frame Time:[^\n]*", b"Frame Time: " + frame_time, walk)
    answer = client.post(f"/v1/sessions/{session_id}/clips", files={"file": ("F.bvh", data)})
    body = assert_problem(answer, 422)
    assert body["line"] == frame_time_line(walk)
    assert "Frame Time" in body["detail"] and "0.0001 to 10 s" in body["detail"]
    assert httpx.get(f"{hostile.url}/healthz", timeout=5).status_code == 200
    assert rss_mb(hostile.process.pid) < API_MEMORY_MB


def test_three_hierarchies_of_30_mib_of_braces_at_once(hostile, walk):
    """Each is a 422 at its first brace, the API stays under its memory bound, reads go on."""
    session_id, client = new_session(hostile)
    clip = client.post(f"/v1/sessions/{session_id}/clips", files={"file": ("F.bvh", walk)}).json()
    data = b"HIERARCHY\n" + b"{" * (30 << 20) + b"\nMOTION\nFrames: 0\nFrame Time: 0.1\n"
    answers: list[httpx.Response] = []

    def send() -> None:
        with hostile.client(client.headers["authorization"].split()[1], timeout=120) as own:
            answers.append(own.post(f"/v1/sessions/{session_id}/clips", files={"file": ("braces.bvh", data)}))

    threads = [threading.Thread(target=send) for _ in range(3)]
    for thread in threads:
        thread.start()
    reads = 0
    while any(thread.is_alive() for thread in threads):
        assert client.get(f"/v1/sessions/{session_id}/clips/{clip['id']}").status_code == 200
        reads += 1
    for thread in threads:
        thread.join()
    assert reads > 0
    for answer in answers:
        body = assert_problem(answer, 422)
        assert body["line"] == 2 and "'{' without a joint" in body["detail"]
    assert peak_rss_mb(hostile.process.pid) < API_MEMORY_MB
    assert client.get(f"/v1/sessions/{session_id}/clips/{clip['id']}/bvh").content == walk


@pytest.fixture(scope="module")
def library(hostile, walk, shared_data):
    """A session with F and a second walk, for the job requests."""
    session_id, client = new_session(hostile)
    first = client.post(f"/v1/sessions/{session_id}/clips", files={"file": ("F.bvh", walk)}).json()
    second = upload(client, session_id, shared_data / "bandai" / "walk_tired_001.bvh")
    return session_id, client, first, second


def post_job(library, body: dict | str) -> httpx.Response:
    session_id, client, *_ = library
    if isinstance(body, str):  # JSON text with NaN or huge numbers, as a hostile client writes it
        return client.post(f"/v1/sessions/{session_id}/jobs", content=body,
                           headers={"content-type": "application/json"})
    return client.post(f"/v1/sessions/{session_id}/jobs", json=body)


def test_transfer_of_100_cycles_with_a_stretch_of_100_is_over_budget(library):
    _, _, walk, tired = library
    body = assert_problem(post_job(library, {"kind": "transfer", "input": walk["id"], "timing": tired["id"],
                                             "cycles": 100, "stretch": {"SS-MS": 100, "ES-SS": 100,
                                                                        "MS-ES": 100}}), 422)
    assert body["errors"][0]["loc"] == ["body", "stretch"]
    # Overlapping spans multiply: 100 x 100 on the phases two of them cover.
    assert "is 10,000, over the limit of 10 (LOCOMOTION_MAX_STRETCH)" in body["detail"]
    body = assert_problem(post_job(library, {"kind": "transfer", "input": walk["id"], "timing": tired["id"],
                                             "cycles": 100, "stretch": {"MS-ES": 10}, "fps": 1000}), 422)
    assert "frames" in body["detail"] and "200,000" in body["detail"]
    assert body["errors"][0]["loc"] == ["body", "cycles"]


def test_a_schedule_of_a_billion_cycles_is_over_budget(library):
    _, _, walk, tired = library
    body = assert_problem(post_job(library, {"kind": "synthesize", "input": walk["id"],
                                             "path": {"points": [[0, 0], [4, 0]], "units": "leg"},
                                             "schedule": [{"timing": tired["id"], "cycles": 1e9},
                                                          {"timing": walk["id"]}]}), 422)
    assert body["errors"][0]["loc"] == ["body", "schedule"]
    assert "1,000,000,000" in body["detail"] and "1,000" in body["detail"]


@pytest.mark.parametrize("path, figure", [
    ({"points": [[0, 0], [100000, 0]], "units": "leg"}, "100,000"),
    ({"points": [[0, 0], [1e308, 0]]}, "leg lengths"),
    ({"points": [[0, 0], [1e308, 1e308]]}, "e+30"),
    ({"points": [[0, 0], [1.7e308, 0], [-1.7e308, 0]]}, "is inf"),
    ({"points": [[k % 2, k] for k in range(100000)], "units": "leg"}, "path points is 100,000"),
])
def test_paths_too_long_or_with_too_many_points_are_over_budget(library, path, figure):
    _, _, walk, tired = library
    body = assert_problem(post_job(library, {"kind": "synthesize", "input": walk["id"], "path": path,
                                             "schedule": [{"timing": tired["id"]}]}), 422)
    assert body["errors"][0]["loc"] == ["body", "path"]
    assert figure in body["detail"] and "over the limit" in body["detail"]


@pytest.mark.parametrize("points", ["[[0, 0], [NaN, 0]]", "[[0, 0], [Infinity, 0]]", "[[0, 0], [1e400, 0]]",
                                    "[[0, 0], [1" + "0" * 400 + ", 0]]", "[[0, 0], [true, 0]]"])
def test_path_coordinates_that_are_not_finite_numbers_are_a_422(library, points):
    _, _, walk, tired = library
    text = (f'{{"kind": "synthesize", "input": "{walk["id"]}", "path": {{"points": {points}}}, '
            f'"schedule": [{{"timing": "{tired["id"]}"}}]}}')
    body = assert_problem(post_job(library, text), 422)
    assert body["errors"][0]["loc"] == ["body", "path"]
    assert "path point 1" in body["detail"] and "finite" in body["detail"]


@pytest.mark.parametrize("field, value", [("weight", "NaN"), ("weight", "Infinity"), ("fps", "NaN"),
                                          ("cycles", "1e400"), ("stretch", '{"MS-ES": NaN}')])
def test_non_finite_transfer_parameters_are_a_422(library, field, value):
    _, _, walk, tired = library
    timing = f'[{{"clip": "{tired["id"]}", "weight": {value}}}]' if field == "weight" else f'"{tired["id"]}"'
    extra = "" if field == "weight" else f', "{field}": {value}'
    text = f'{{"kind": "transfer", "input": "{walk["id"]}", "timing": {timing}{extra}}}'
    assert_problem(post_job(library, text), 422)


def test_every_rejected_job_left_no_job_behind(library):
    session_id, client, *_ = library
    assert client.get(f"/v1/sessions/{session_id}/jobs").json()["items"] == []


def test_a_10_mb_authorization_header_is_refused_unread(hostile):
    head = b"GET /v1/sessions/s_0/clips HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer " + b"x" * (10 << 20)
    read_before = bytes_read(hostile.process.pid)
    sent = 0
    with socket.create_connection(("127.0.0.1", hostile.port), timeout=30) as connection:
        try:
            while sent < len(head):
                sent += connection.send(head[sent:sent + 65536])
        except OSError:  # the server closed the connection: it stopped reading the head
            pass
        try:
            reply = connection.recv(4096)
        except OSError:
            reply = b""
    # What the client managed to send says little: loopback buffers autotune to megabytes (tcp_rmem).
    # What the server process itself read from its sockets is the measure.
    read = bytes_read(hostile.process.pid) - read_before
    assert read < len(head) // 16, f"the server read {read} bytes of a {len(head)}-byte head"
    assert sent < len(head), "the server kept the connection open to the end of a 10 MB head"
    assert reply == b"" or reply.startswith(b"HTTP/1.1 431")
    answer = httpx.get(f"{hostile.url}/v1/sessions/s_0/clips", headers={"Authorization": "Bearer " + "x" * 40000})
    body = assert_problem(answer, 431)
    assert "over the limit of 16384" in body["detail"]
    assert httpx.get(f"{hostile.url}/healthz").status_code == 200
    assert rss_mb(hostile.process.pid) < API_MEMORY_MB


def test_session_creation_is_rate_limited_per_client(start_server):
    limited = start_server(session_rate_per_minute=6, session_burst=5)
    answers = [httpx.post(f"{limited.url}/v1/sessions", params={"examples": "false"}) for _ in range(8)]
    assert [a.status_code for a in answers[:5]] == [201] * 5
    refused = answers[5]
    body = assert_problem(refused, 429)
    assert body["type"] == "/problems/too-many-sessions"
    assert 1 <= int(refused.headers["retry-after"]) <= 10


def test_two_file_parts_in_one_upload_are_a_422(hostile, walk, shared_data):
    session_id, client = new_session(hostile)
    tired = (shared_data / "bandai" / "walk_tired_001.bvh").read_bytes()
    answer = client.post(f"/v1/sessions/{session_id}/clips", files=[("file", ("a.bvh", walk)),
                                                                     ("file", ("b.bvh", tired))])
    body = assert_problem(answer, 422)
    assert body["errors"][0]["loc"] == ["body", "file"] and "more than one" in body["detail"]
    assert client.get(f"/v1/sessions/{session_id}/clips").json()["items"] == []


def test_the_upload_queue_answers_503_with_retry_after_past_its_limit(start_server, walk):
    tight = start_server(upload_queue=1, upload_workers=1)
    session_id, client = new_session(tight)
    token = client.headers["authorization"].split()[1]
    answers: list[httpx.Response] = []

    def send() -> None:
        with tight.client(token, timeout=60) as own:
            answers.append(own.post(f"/v1/sessions/{session_id}/clips", files={"file": ("F.bvh", walk)}))

    threads = [threading.Thread(target=send) for _ in range(6)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    statuses = sorted(a.status_code for a in answers)
    assert 201 in statuses and set(statuses) <= {201, 503}, statuses
    busy = [a for a in answers if a.status_code == 503]
    assert busy, "six uploads at once through a queue of one"
    body = assert_problem(busy[0], 503)
    assert body["type"] == "/problems/service-busy" and busy[0].headers["retry-after"] == "2"
    stored = client.get(f"/v1/sessions/{session_id}/clips").json()["items"]
    assert len(stored) == statuses.count(201)
    for item in stored:
        assert client.get(f"/v1/sessions/{session_id}/clips/{item['id']}/bvh").content == walk
