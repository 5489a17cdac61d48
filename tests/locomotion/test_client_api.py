"""locomotion.client: the async client mirrors the sync one, every public method is typed, and
problem documents become exceptions (httpx MockTransport; the live-server tests are in tests/service/e2e)."""
from __future__ import annotations

import inspect

import httpx
import pytest

from locomotion.client import AsyncClient, Client, ProblemError


def _public(cls) -> dict[str, inspect.Signature]:
    return {name: inspect.signature(member) for name, member in vars(cls).items()
            if callable(member) and not name.startswith("_") and name not in ("close", "aclose")}


def test_the_async_client_has_the_sync_clients_methods_all_typed():
    sync, asynchronous = _public(Client), _public(AsyncClient)
    assert set(sync) == set(asynchronous) and len(sync) >= 12
    for name, signature in sync.items():
        assert signature.return_annotation is not inspect.Signature.empty, f"Client.{name} has no return type"
        assert list(signature.parameters) == list(asynchronous[name].parameters), name
        assert inspect.iscoroutinefunction(getattr(AsyncClient, name)) or name == "create_session" and \
            inspect.iscoroutinefunction(AsyncClient.create_session.__func__), name
        for parameter in list(signature.parameters.values())[1:]:
            assert parameter.annotation is not inspect.Parameter.empty, f"Client.{name}({parameter.name}) untyped"


def test_a_problem_document_becomes_an_exception():
    def answer(request: httpx.Request) -> httpx.Response:
        return httpx.Response(422, json={"type": "/problems/invalid-bvh", "title": "The upload is not valid BVH",
                                         "status": 422, "detail": "x: line 3: bad", "line": 3},
                              headers={"Content-Type": "application/problem+json"})

    with Client("http://test", "s_1", "t", transport=httpx.MockTransport(answer)) as api:
        with pytest.raises(ProblemError) as error:
            api.upload(b"HIERARCHY", name="x")
    assert (error.value.status, error.value.type, error.value.name, error.value.detail, error.value.line) == (
        422, "/problems/invalid-bvh", "invalid-bvh", "x: line 3: bad", 3)


def test_a_broken_connection_is_retried_with_the_same_idempotency_key():
    keys: list[str] = []

    def flaky(request: httpx.Request) -> httpx.Response:
        keys.append(request.headers["idempotency-key"])
        if len(keys) == 1:
            raise httpx.ConnectError("connection reset")
        return httpx.Response(202, json={"id": "j_1", "status": "queued"})

    with Client("http://test", "s_1", "t", transport=httpx.MockTransport(flaky)) as api:
        assert api.submit({"kind": "cycle", "input": "c_1"}) == {"id": "j_1", "status": "queued"}
    assert len(keys) == 2 and keys[0] == keys[1]


def test_a_retry_that_finds_its_first_try_in_flight_waits_for_the_answer():
    answers = [httpx.Response(409, json={"type": "/problems/idempotency-key-in-use", "title": "in use",
                                         "status": 409, "detail": "retry"}),
               httpx.Response(201, json={"id": "c_1"})]

    with Client("http://test", "s_1", "t", transport=httpx.MockTransport(lambda request: answers.pop(0))) as api:
        assert api.upload(b"HIERARCHY", name="x") == {"id": "c_1"}
    assert answers == []


def test_the_client_imports_without_numpy_scipy_or_the_service():
    """A `[client]` install has httpx only: importing the client must not reach for the library's science."""
    import subprocess
    import sys
    code = ("import sys, locomotion.client; "
            "print(sorted(m for m in ('numpy', 'scipy', 'locomotion_service', 'service', 'matplotlib') "
            "if m in sys.modules))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"


def test_the_public_api_names_load_on_first_use():
    import locomotion
    assert set(locomotion.__all__) >= {"Motion", "Analysis", "analyse", "transfer", "TransferOptions",
                                       "read_bvh", "write_bvh", "LocomotionError"}
    for name in locomotion.__all__:
        assert getattr(locomotion, name) is not None, name
    assert issubclass(locomotion.TransferError, locomotion.LocomotionError)
    assert issubclass(locomotion.LocomotionError, ValueError)
