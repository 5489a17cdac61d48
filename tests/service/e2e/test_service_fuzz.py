"""A hypothesis fuzzer of clip headers and job parameters against a real server: every answer is a
success or a 4xx problem document, never a 5xx and never a hang; the API process stays small."""
from __future__ import annotations

import json
import re

import httpx
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from e2e_support import new_session, upload

from test_service_hostile import API_MEMORY_MB, peak_rss_mb

FUZZ = settings(max_examples=60, deadline=None, derandomize=True,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
HANG = 60.0  # seconds: an answer slower than this is a hang

numbers = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**30, 10**30),
                    st.sampled_from([0, -1, 1e-300, 1e-12, 1e-4, 1e308, -1e308, 10**400]))
tokens = st.one_of(numbers.map(str), st.text(st.characters(codec="utf-8", exclude_categories=["Cs"]), max_size=12),
                   st.sampled_from(["", "nan", "inf", "-0", "0x10", "1e", "{", "}", "\t", "1 2"]))


def assert_answer(answer: httpx.Response, *success: int) -> None:
    assert answer.status_code < 500, answer.text
    if answer.status_code not in success:
        assert 400 <= answer.status_code < 500, answer.text
        assert answer.headers["content-type"].startswith("application/problem+json"), answer.headers
        body = answer.json()
        assert body["status"] == answer.status_code and body["detail"] and "Traceback" not in answer.text


@pytest.fixture(scope="module")
def fuzzed(start_server):
    """A server with short job limits (an accepted job must not run away) and no session rate limit."""
    return start_server(job_time_limit_seconds=20, session_burst=1000)


@pytest.fixture(scope="module")
def short_walk(shared_data) -> str:
    """F cut to 120 frames: a valid clip whose header lines the fuzzer rewrites."""
    text = (shared_data / "bandai" / "walk_normal_001.bvh").read_text()
    head, motion = text.split("MOTION", 1)
    lines = motion.strip().split("\n")
    return head + "MOTION\nFrames: 120\n" + lines[1] + "\n" + "\n".join(lines[2:122]) + "\n"


def mostly(plausible, hostile):
    """Mostly plausible values (so the request gets past the first check), sometimes hostile ones."""
    return st.one_of(plausible, plausible, plausible, hostile)


frame_times = mostly(st.floats(1e-15, 1e15).map(repr), tokens)
frame_counts = mostly(st.integers(0, 240).map(str), tokens)
offsets = mostly(st.lists(numbers.map(str), min_size=3, max_size=3).map(" ".join),
                 st.lists(tokens, max_size=4).map(" ".join))
channel_names = st.sampled_from(["Xposition", "Yposition", "Zposition", "Xrotation", "Yrotation", "Zrotation",
                                 "Wrotation", "xrotation"])
channels = mostly(st.lists(channel_names, min_size=0, max_size=6).map(lambda c: f"{len(c)} {' '.join(c)}"),
                  st.lists(tokens, max_size=7).map(" ".join))
LINE_EDITS = st.one_of(
    st.tuples(st.just("Frames:"), frame_counts),
    st.tuples(st.just("Frame Time:"), frame_times),
    st.tuples(st.just("OFFSET"), offsets),
    st.tuples(st.just("CHANNELS"), channels),
    st.tuples(st.just("JOINT"), mostly(st.text("abcdefghXYZ_", min_size=1, max_size=8), tokens)),
)


@FUZZ
@given(edits=st.lists(st.tuples(LINE_EDITS, st.integers(0, 40)), min_size=1, max_size=3))
def test_fuzzed_clip_headers_get_a_clip_or_a_problem(fuzzed, short_walk, fuzz_session, edits):
    session_id, client = fuzz_session
    lines = short_walk.split("\n")
    for (keyword, value), which in edits:
        found = [k for k, line in enumerate(lines) if line.strip().startswith(keyword)]
        if found:
            k = found[which % len(found)]
            indent = lines[k][:len(lines[k]) - len(lines[k].lstrip())]
            lines[k] = f"{indent}{keyword} {value}"
    answer = client.post(f"/v1/sessions/{session_id}/clips", params={"name": "fuzzed"},
                         content="\n".join(lines).encode("utf-8", "surrogatepass"), timeout=HANG)
    assert_answer(answer, 201)
    if answer.status_code == 201:
        client.delete(f"/v1/sessions/{session_id}/clips/{answer.json()['id']}")


@pytest.fixture(scope="module")
def fuzz_session(fuzzed, shared_data):
    session_id, client = new_session(fuzzed)
    return session_id, client


@pytest.fixture(scope="module")
def clips(fuzzed, fuzz_session, shared_data) -> list[str]:
    session_id, client = fuzz_session
    return [upload(client, session_id, shared_data / "bandai" / name)["id"]
            for name in ("walk_normal_001.bvh", "walk_tired_001.bvh")]


def job_bodies(clip_ids: list[str]):
    clip = mostly(st.sampled_from(clip_ids), st.sampled_from(["", "c_0000000000000000", "x" * 65]))
    count = mostly(st.integers(1, 3000), numbers)
    factor = mostly(st.floats(0.001, 1000), numbers)
    point = mostly(st.lists(mostly(st.floats(-1e4, 1e4), numbers), min_size=2, max_size=2),
                   st.lists(numbers, max_size=3))
    stretch = st.dictionaries(mostly(st.sampled_from(["MS-ES", "SS-MS", "ES-SS", "MS_L-ES_R"]),
                                     st.sampled_from(["SS-XX", "-", "MS_L-ES", ""])), factor, max_size=3)
    timing_entry = st.fixed_dictionaries({"clip": clip}, optional={"weight": factor})
    segment = st.fixed_dictionaries({"timing": st.one_of(clip, st.lists(timing_entry, max_size=10))},
                                    optional={"cycles": mostly(st.floats(0.1, 2000), numbers),
                                              "until": mostly(st.floats(0, 1), numbers), "stretch": stretch})
    cycle = st.fixed_dictionaries({"kind": st.just("cycle"), "input": clip},
                                  optional={"repeat": count, "start_stance": mostly(st.integers(0, 20), numbers)})
    transfer = st.fixed_dictionaries(
        {"kind": st.just("transfer"), "input": clip},
        optional={"timing": st.one_of(clip, st.lists(timing_entry, max_size=12)), "cycles": count,
                  "stretch": stretch, "fps": factor, "method": st.sampled_from(["ratio", "arclength", "x"])})
    synthesize = st.fixed_dictionaries(
        {"kind": st.just("synthesize"), "input": clip,
         "path": st.fixed_dictionaries({"points": st.lists(point, min_size=0, max_size=8)},
                                       optional={"units": st.sampled_from(["leg", "clip", "km"]),
                                                 "smooth": st.sampled_from([True, False, 1])}),
         "schedule": st.lists(segment, min_size=0, max_size=4)},
        optional={"handover": mostly(st.floats(0, 2), numbers), "end": st.sampled_from(["finish", "trim", "never"])})
    return st.one_of(cycle, transfer, synthesize)


@FUZZ
@given(data=st.data())
def test_fuzzed_job_parameters_get_a_job_or_a_problem(fuzzed, fuzz_session, clips, data):
    session_id, client = fuzz_session
    body = data.draw(job_bodies(clips))
    text = json.dumps(body)  # NaN and Infinity as Python's json writes them (and reads them back)
    answer = client.post(f"/v1/sessions/{session_id}/jobs", content=text,
                         headers={"content-type": "application/json"}, timeout=HANG)
    assert_answer(answer, 202)
    if answer.status_code == 202:  # accepted: it must fit the budget, so it ends (here: cancelled at once)
        client.delete(f"/v1/sessions/{session_id}/jobs/{answer.json()['id']}", timeout=HANG)


def test_after_the_fuzzing_the_server_is_healthy_and_small(fuzzed, fuzz_session):
    session_id, client = fuzz_session
    assert httpx.get(f"{fuzzed.url}/healthz", timeout=10).status_code == 200
    jobs = client.get(f"/v1/sessions/{session_id}/jobs").json()["items"]
    assert all(job["status"] in ("cancelled", "succeeded", "failed", "queued", "running") for job in jobs)
    assert not any(job["status"] == "failed" and "unexpectedly" in (job["error"] or "") for job in jobs), jobs
    assert peak_rss_mb(fuzzed.process.pid) < API_MEMORY_MB
    assert "Traceback" not in fuzzed.log(), re.findall(r"ERROR.*", fuzzed.log())[:5]
