"""Schemathesis against the running server's own schema: no 5xx, answers match the documented
status codes, media types and schemas. Path ids point at real objects most of the time, so the
generated requests reach the handlers instead of stopping at 404."""
from __future__ import annotations

import hashlib

import httpx
import pytest
import schemathesis
from hypothesis import HealthCheck, given, settings
from schemathesis.checks import not_a_server_error
from schemathesis.specs.openapi.checks import (content_type_conformance, response_headers_conformance,
                                               response_schema_conformance, status_code_conformance)

from locomotion_service.app import create_app
from locomotion_service.config import Settings
from e2e_support import new_session, upload, wait_job

CHECKS = [not_a_server_error, status_code_conformance, content_type_conformance, response_headers_conformance,
          response_schema_conformance]


@pytest.fixture(scope="module")
def fuzz_target(server, shared_data):
    """A session with a clip and a finished job, for the generated requests to hit."""
    session_id, client = new_session(server)
    clip = upload(client, session_id, shared_data / "bandai" / "walk_normal_001.bvh")
    job_id = client.post(f"/v1/sessions/{session_id}/jobs", json={"kind": "cycle", "input": clip["id"]}).json()["id"]
    wait_job(client, session_id, job_id)
    return {"server": server, "sid": session_id, "token": client.headers["authorization"], "cid": clip["id"],
            "jid": job_id, "path": shared_data / "bandai" / "walk_normal_001.bvh"}


SCHEMA = create_app(Settings()).openapi()
OPERATIONS = [(method.upper(), path) for path, item in SCHEMA["paths"].items() for method in item]


def _mostly_real(generated: str, real: str) -> str:
    """The real id for three cases in four (decided by the generated value, so it replays)."""
    return real if hashlib.sha256(str(generated).encode()).digest()[0] % 4 else generated


@pytest.mark.parametrize("method, path", OPERATIONS, ids=[f"{m} {p}" for m, p in OPERATIONS])
def test_schema_conformance_and_no_server_errors(method, path, fuzz_target):
    operation = schemathesis.openapi.from_dict(SCHEMA)[path][method]

    @given(case=operation.as_strategy())
    @settings(max_examples=12, deadline=None, derandomize=True, database=None,
              suppress_health_check=list(HealthCheck))
    def check(case):
        call(case, fuzz_target)

    check()


def call(case, fuzz_target) -> None:
    target = dict(fuzz_target)
    if case.method.upper() == "DELETE":  # destroy something of a throwaway session, not the shared one
        session_id, client = new_session(target["server"])
        clip = upload(client, session_id, target["path"])
        target.update(sid=session_id, token=client.headers["authorization"], cid=clip["id"])
        target["jid"] = client.post(f"/v1/sessions/{session_id}/jobs",
                                    json={"kind": "cycle", "input": clip["id"]}).json()["id"]
    parameters = dict(case.path_parameters or {})
    if "sid" in parameters:
        parameters["sid"] = _mostly_real(parameters["sid"], target["sid"])
    for key in ("cid", "jid"):
        if key in parameters:
            parameters[key] = _mostly_real(parameters[key], target[key])
    case.path_parameters = parameters
    case.call_and_validate(base_url=target["server"].url, headers={"Authorization": target["token"]},
                           checks=CHECKS)
    assert httpx.get(f"{target['server'].url}/healthz").status_code == 200
