"""The OpenAPI document validates, and a client generated from it (openapi-python-client, the test
extra) runs a transfer end to end against a real server: its download is the CLI's output."""
from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
from openapi_spec_validator import validate

from locomotion.io.bvh import write_bvh
from locomotion.cli.main import main
from locomotion.samples.synth import synth_walk

ROOT = Path(__file__).resolve().parents[3]
GENERATOR = Path(sys.executable).with_name("openapi-python-client")


def test_the_spec_validates_as_openapi_3(server):
    checked_in = json.loads((ROOT / "openapi" / "openapi.json").read_text())
    validate(checked_in)
    served = httpx.get(f"{server.url}/openapi.json").json()
    validate(served)
    assert served["openapi"].startswith("3.")
    assert served["servers"][0]["url"] == "/"
    upload = served["paths"]["/v1/sessions/{sid}/clips"]["post"]["requestBody"]["content"]
    assert "application/octet-stream" in upload and "text/plain" not in upload
    for path in ("/v1/sessions/{sid}/clips/{cid}/bvh", "/v1/sessions/{sid}/jobs/{jid}/result"):
        content = served["paths"][path]["get"]["responses"]["200"]["content"]
        assert content == {"application/octet-stream": {"schema": {"type": "string", "format": "binary"},
                                                        "example": content["application/octet-stream"]["example"]}}


@pytest.fixture(scope="module")
def generated(tmp_path_factory):
    """The package openapi-python-client makes of openapi/openapi.json, importable as `locomotion_api`."""
    out = tmp_path_factory.mktemp("generated")
    env = {**os.environ, "PATH": f"{GENERATOR.parent}{os.pathsep}{os.environ.get('PATH', '')}"}
    result = subprocess.run([str(GENERATOR), "generate", "--path", str(ROOT / "openapi" / "openapi.json"),
                             "--meta", "none", "--output-path", str(out / "locomotion_api")],
                            capture_output=True, text=True, timeout=300, env=env, cwd=out)
    assert result.returncode == 0 and (out / "locomotion_api" / "client.py").is_file(), result.stdout + result.stderr
    sys.path.insert(0, str(out))
    try:
        yield importlib.import_module("locomotion_api")
    finally:
        sys.path.remove(str(out))
        for name in [n for n in sys.modules if n == "locomotion_api" or n.startswith("locomotion_api.")]:
            del sys.modules[name]


def test_a_generated_client_runs_a_transfer(server, generated, tmp_path):
    from locomotion_api import AuthenticatedClient, Client
    from locomotion_api.api.clips import add_clip
    from locomotion_api.api.jobs import create_job, get_job, get_job_result
    from locomotion_api.api.sessions import create_session
    from locomotion_api.models import AddClipFilesBody, Clip, JobAccepted, Problem, SessionCreated, TransferJob
    from locomotion_api.types import File

    walk, tired = tmp_path / "walk.bvh", tmp_path / "tired.bvh"
    walk.write_text(write_bvh(synth_walk("basic", cycles=3, fps=30).motion))
    tired.write_text(write_bvh(synth_walk("tired", cycles=3, fps=30).motion))

    session = create_session.sync(client=Client(base_url=server.url), examples=False)
    assert isinstance(session, SessionCreated)
    api = AuthenticatedClient(base_url=server.url, token=session.token)
    ids = []
    for path in (walk, tired):
        with open(path, "rb") as handle:
            clip = add_clip.sync(session.id, client=api, body=AddClipFilesBody(file=File(payload=handle,
                                                                                       file_name=path.name)))
        assert isinstance(clip, Clip), clip
        ids.append(clip.id)
    raw = add_clip.sync(session.id, client=api, body=File(payload=walk.read_bytes()), name="raw")
    assert isinstance(raw, Clip) and raw.name == "raw" and raw.size == walk.stat().st_size
    broken = add_clip.sync(session.id, client=api, body=File(payload=b"HIERARCHY\n{"), name="broken")
    assert isinstance(broken, Problem) and broken.status == 422 and broken.type_ == "/problems/invalid-bvh"

    accepted = create_job.sync(session.id, client=api, body=TransferJob(kind="transfer", input_=ids[0],
                                                                         timing=ids[1], cycles=2))
    assert isinstance(accepted, JobAccepted), accepted
    deadline = time.monotonic() + 120
    while (job := get_job.sync(session.id, accepted.id, client=api)).status.value in ("queued", "running"):
        assert time.monotonic() < deadline
        time.sleep(0.1)
    assert job.status.value == "succeeded", job.error
    result = get_job_result.sync(session.id, accepted.id, client=api)
    downloaded = result.payload.read()

    local = tmp_path / "local.bvh"
    assert main(["transfer", "--input", str(walk), "--timing", str(tired), "--cycles", "2", "-o", str(local),
                 "-q"]) == 0
    assert downloaded == local.read_bytes()
