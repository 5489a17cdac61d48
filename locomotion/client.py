"""A Python client of the locomotion REST service (`locomotion serve`), over httpx; sync and async.

    from locomotion.client import Client
    with Client.create_session("http://127.0.0.1:8000") as api:     # or Client(server, session, token)
        walk = api.upload("walk.bvh")["id"]
        tired = api.upload(Path("tired.bvh"))["id"]
        job = api.submit_transfer(walk, tired, cycles=2)
        api.wait(job["id"], progress=lambda fraction, message: print(fraction, message))
        api.result(job["id"], to="walk_tired.bvh")

`AsyncClient` has the same methods as coroutines. Every error answer (an RFC 9457 problem
document) raises `ProblemError` with its `status`, `type`, `title`, `detail` and, for a BVH parse
error, `line`. Clip and job creation send an `Idempotency-Key`, so a request lost to a broken
connection is retried without making a second clip or job.

Each operation is written once, as a generator that yields the HTTP requests it needs (and the
pauses while it polls) and gets the answers back; `Client` and `AsyncClient` only run those
generators with a blocking or an asynchronous httpx client.
"""
from __future__ import annotations

import json
import os
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any, Callable, Generator, Union

import httpx

JsonDict = dict[str, Any]
Source = Union[str, os.PathLike, bytes, IO[bytes]]
ProgressCallback = Callable[[float, str], None]
FINISHED = ("succeeded", "failed", "cancelled")
RETRIES = 2  # extra tries after a broken connection (every request is a GET, DELETE or carries a key)


class ProblemError(Exception):
    """An error answer of the service: the RFC 9457 problem document as attributes."""

    def __init__(self, status: int, document: JsonDict):
        self.status = status
        self.document = document
        self.type: str = str(document.get("type", "about:blank"))
        self.title: str = str(document.get("title", ""))
        self.detail: str = str(document.get("detail", ""))
        self.line: int | None = document.get("line")
        self.instance: str | None = document.get("instance")
        self.errors: list[JsonDict] | None = document.get("errors")
        super().__init__(f"{status} {self.title}: {self.detail}" if self.detail else f"{status} {self.title}")

    @property
    def name(self) -> str:
        """The problem type's last segment, e.g. "invalid-bvh" for /problems/invalid-bvh."""
        return self.type.rstrip("/").rsplit("/", 1)[-1]


class JobFailed(Exception):
    """A job that ended `failed` or `cancelled`; `job` is its last state (with `error`)."""

    def __init__(self, job: JsonDict):
        self.job = job
        super().__init__(f"job {job['id']} {job['status']}" + (f": {job['error']}" if job.get("error") else ""))


@dataclass(frozen=True)
class _Call:
    method: str
    url: str
    options: JsonDict = field(default_factory=dict)


@dataclass(frozen=True)
class _Pause:
    seconds: float


Operation = Generator[Union[_Call, _Pause], Any, Any]


def _problem(response: httpx.Response) -> ProblemError:
    try:
        document = response.json()
        if not isinstance(document, dict):
            raise ValueError
    except ValueError:
        document = {"title": response.reason_phrase, "detail": response.text[:500]}
    return ProblemError(response.status_code, document)


def _retryable(error: Exception) -> bool:
    """A broken connection, or a retry that found its first try still being processed (409 in-use)."""
    return isinstance(error, httpx.TransportError) or (
        isinstance(error, ProblemError) and error.status == 409 and error.name == "idempotency-key-in-use")


def _checked(response: httpx.Response) -> httpx.Response:
    if response.status_code >= 400:
        raise _problem(response)
    return response


def _read_source(source: Source, name: str | None) -> tuple[bytes, str]:
    """The bytes to upload and the clip's file name."""
    if isinstance(source, (bytes, bytearray, memoryview)):
        return bytes(source), f"{name or 'upload'}.bvh"
    if isinstance(source, (str, os.PathLike)):
        path = Path(source)
        return path.read_bytes(), (f"{name}.bvh" if name else path.name)
    data = source.read()
    file_name = Path(getattr(source, "name", "") or "upload.bvh").name
    return data, (f"{name}.bvh" if name else file_name)


class _Operations:
    """The client's operations as generators (see the module docstring); shared by both clients."""

    def __init__(self, server: str, session_id: str, token: str):
        self.server = server.rstrip("/")
        self.session_id = session_id
        self.token = token

    @property
    def base(self) -> str:
        return f"/v1/sessions/{self.session_id}"

    def _get_json(self, url: str, **options: Any) -> Operation:
        response = yield _Call("GET", url, options)
        return response.json()

    def _session(self) -> Operation:
        return (yield from self._get_json(self.base))

    def _delete_session(self) -> Operation:
        yield _Call("DELETE", self.base)

    def _upload(self, source: Source, name: str | None, roles: dict[str, str] | None,
                idempotency_key: str | None) -> Operation:
        data, file_name = _read_source(source, name)
        form = {"roles": json.dumps(roles)} if roles else {}
        if name:
            form["name"] = name
        response = yield _Call("POST", f"{self.base}/clips", {
            "files": {"file": (file_name, data, "application/octet-stream")}, "data": form,
            "headers": {"Idempotency-Key": idempotency_key or str(uuid.uuid4())}})
        return response.json()

    def _all_pages(self, url: str) -> Operation:
        items: list[JsonDict] = []
        next_url: str | None = f"{url}?limit=1000"
        while next_url:
            page = yield from self._get_json(next_url)
            items += page["items"]
            next_url = page.get("next")
        return items

    def _submit(self, request: JsonDict, idempotency_key: str | None) -> Operation:
        response = yield _Call("POST", f"{self.base}/jobs", {
            "json": request, "headers": {"Idempotency-Key": idempotency_key or str(uuid.uuid4())}})
        return response.json()

    def _wait(self, job_id: str, progress: ProgressCallback | None, poll: float, timeout: float | None) -> Operation:
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            job = yield from self._get_json(f"{self.base}/jobs/{job_id}")
            if progress is not None:
                progress(float(job["progress"]), job.get("message") or job["status"])
            if job["status"] in FINISHED:
                if job["status"] != "succeeded":
                    raise JobFailed(job)
                return job
            if deadline is not None and time.monotonic() > deadline:
                raise TimeoutError(f"job {job_id} is still {job['status']} after {timeout} s")
            yield _Pause(poll)

    def _result(self, job_id: str, to: str | os.PathLike | None) -> Operation:
        response = yield _Call("GET", f"{self.base}/jobs/{job_id}/result")
        if to is None:
            return response.content
        target = Path(to)
        target.write_bytes(response.content)
        return target

    def _cancel(self, job_id: str) -> Operation:
        response = yield _Call("DELETE", f"{self.base}/jobs/{job_id}")
        return response.json()


def transfer_request(input: str, timing: str | list[tuple[str, float]] | None = None, *,
                     method: str = "rhythm", shift: bool = True, scale: bool = True, cycles: int = 1,
                     stretch: dict[str, float] | None = None, fps: float | None = None,
                     **options: Any) -> JsonDict:
    """The JSON of a transfer job: clip ids, and the options of `locomotion transfer` (further job fields,
    such as `mirror_half` or `layout`, as keywords; None leaves a field at the server's default)."""
    request: JsonDict = {"kind": "transfer", "input": input, "method": method, "shift": shift, "scale": scale,
                         "cycles": cycles}
    if isinstance(timing, str):
        request["timing"] = timing
    elif timing:
        request["timing"] = [{"clip": clip, "weight": weight} for clip, weight in timing]
    if stretch:
        request["stretch"] = stretch
    if fps is not None:
        request["fps"] = fps
    request.update({name: value for name, value in options.items() if value is not None})
    return request


def _session_call(server: str, examples: bool) -> tuple[str, JsonDict]:
    return f"{server.rstrip('/')}/v1/sessions", {"params": {"examples": str(examples).lower()}}


class Client(_Operations):
    """A blocking client of one session; a context manager (closes its connections at the end)."""

    def __init__(self, server: str, session_id: str, token: str, *, timeout: float = 60.0,
                 transport: httpx.BaseTransport | None = None):
        super().__init__(server, session_id, token)
        self.http = httpx.Client(base_url=self.server, timeout=timeout, transport=transport,
                                 headers={"Authorization": f"Bearer {token}"})

    @classmethod
    def create_session(cls, server: str, *, examples: bool = False, timeout: float = 60.0,
                       transport: httpx.BaseTransport | None = None) -> "Client":
        """A new session (without the example library unless asked) and a client of it."""
        url, options = _session_call(server, examples)
        with httpx.Client(timeout=timeout, transport=transport) as http:
            created = _checked(http.post(url, **options)).json()
        return cls(server, created["id"], created["token"], timeout=timeout, transport=transport)

    def _run(self, operation: Operation) -> Any:
        try:
            step = next(operation)
            while True:
                if isinstance(step, _Pause):
                    time.sleep(step.seconds)
                    step = operation.send(None)
                else:
                    step = operation.send(self._send(step))
        except StopIteration as stop:
            return stop.value

    def _send(self, call: _Call) -> httpx.Response:
        for attempt in range(RETRIES + 1):
            try:
                return _checked(self.http.request(call.method, call.url, **call.options))
            except (httpx.TransportError, ProblemError) as error:
                if attempt == RETRIES or not _retryable(error):
                    raise
                time.sleep(0.5 * (attempt + 1))
        raise AssertionError("unreachable")

    def session(self) -> JsonDict:
        """The session: created_at, expires_at, clips, jobs."""
        return self._run(self._session())

    def delete_session(self) -> None:
        """Delete the session with its clips, jobs and results."""
        self._run(self._delete_session())

    def upload(self, source: Source, name: str | None = None, roles: dict[str, str] | None = None,
               idempotency_key: str | None = None) -> JsonDict:
        """Add a clip from a path, bytes or a binary file; the clip with its analysis."""
        return self._run(self._upload(source, name, roles, idempotency_key))

    def clips(self) -> list[JsonDict]:
        """Every clip of the session (all pages), oldest first."""
        return self._run(self._all_pages(f"{self.base}/clips"))

    def clip(self, clip_id: str) -> JsonDict:
        """One clip with its metadata and analysis."""
        return self._run(self._get_json(f"{self.base}/clips/{clip_id}"))

    def jobs(self) -> list[JsonDict]:
        """Every job of the session (all pages), oldest first."""
        return self._run(self._all_pages(f"{self.base}/jobs"))

    def submit(self, request: JsonDict, idempotency_key: str | None = None) -> JsonDict:
        """Start a job from its JSON (kind cycle, transfer or synthesize); {"id", "status"}."""
        return self._run(self._submit(request, idempotency_key))

    def submit_transfer(self, input: str, timing: str | list[tuple[str, float]] | None = None,
                        **options: Any) -> JsonDict:
        """Start a transfer job (see `transfer_request` for the options)."""
        return self.submit(transfer_request(input, timing, **options))

    def job(self, job_id: str) -> JsonDict:
        """A job's state and progress."""
        return self._run(self._get_json(f"{self.base}/jobs/{job_id}"))

    def wait(self, job_id: str, progress: ProgressCallback | None = None, poll: float = 0.2,
             timeout: float | None = None) -> JsonDict:
        """Poll until the job finished; calls progress(fraction, message); raises JobFailed unless it succeeded."""
        return self._run(self._wait(job_id, progress, poll, timeout))

    def result(self, job_id: str, to: str | os.PathLike | None = None) -> bytes | Path:
        """The result BVH: its bytes, or written to the path `to` (which is returned)."""
        return self._run(self._result(job_id, to))

    def report(self, job_id: str) -> JsonDict:
        """What the pipeline measured while making the result."""
        return self._run(self._get_json(f"{self.base}/jobs/{job_id}/report"))

    def cancel(self, job_id: str) -> JsonDict:
        """Cancel a job that has not finished."""
        return self._run(self._cancel(job_id))

    def close(self) -> None:
        self.http.close()

    def __enter__(self) -> "Client":
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


class AsyncClient(_Operations):
    """The asynchronous client: the methods of `Client`, as coroutines (`async with` closes it)."""

    def __init__(self, server: str, session_id: str, token: str, *, timeout: float = 60.0,
                 transport: httpx.AsyncBaseTransport | None = None):
        super().__init__(server, session_id, token)
        self.http = httpx.AsyncClient(base_url=self.server, timeout=timeout, transport=transport,
                                      headers={"Authorization": f"Bearer {token}"})

    @classmethod
    async def create_session(cls, server: str, *, examples: bool = False, timeout: float = 60.0,
                             transport: httpx.AsyncBaseTransport | None = None) -> "AsyncClient":
        """A new session (without the example library unless asked) and a client of it."""
        url, options = _session_call(server, examples)
        async with httpx.AsyncClient(timeout=timeout, transport=transport) as http:
            created = _checked(await http.post(url, **options)).json()
        return cls(server, created["id"], created["token"], timeout=timeout, transport=transport)

    async def _run(self, operation: Operation) -> Any:
        try:
            step = next(operation)
            while True:
                if isinstance(step, _Pause):
                    await _sleep(step.seconds)
                    step = operation.send(None)
                else:
                    step = operation.send(await self._send(step))
        except StopIteration as stop:
            return stop.value

    async def _send(self, call: _Call) -> httpx.Response:
        for attempt in range(RETRIES + 1):
            try:
                return _checked(await self.http.request(call.method, call.url, **call.options))
            except (httpx.TransportError, ProblemError) as error:
                if attempt == RETRIES or not _retryable(error):
                    raise
                await _sleep(0.5 * (attempt + 1))
        raise AssertionError("unreachable")

    async def session(self) -> JsonDict:
        """The session: created_at, expires_at, clips, jobs."""
        return await self._run(self._session())

    async def delete_session(self) -> None:
        """Delete the session with its clips, jobs and results."""
        await self._run(self._delete_session())

    async def upload(self, source: Source, name: str | None = None, roles: dict[str, str] | None = None,
                     idempotency_key: str | None = None) -> JsonDict:
        """Add a clip from a path, bytes or a binary file; the clip with its analysis."""
        return await self._run(self._upload(source, name, roles, idempotency_key))

    async def clips(self) -> list[JsonDict]:
        """Every clip of the session (all pages), oldest first."""
        return await self._run(self._all_pages(f"{self.base}/clips"))

    async def clip(self, clip_id: str) -> JsonDict:
        """One clip with its metadata and analysis."""
        return await self._run(self._get_json(f"{self.base}/clips/{clip_id}"))

    async def jobs(self) -> list[JsonDict]:
        """Every job of the session (all pages), oldest first."""
        return await self._run(self._all_pages(f"{self.base}/jobs"))

    async def submit(self, request: JsonDict, idempotency_key: str | None = None) -> JsonDict:
        """Start a job from its JSON (kind cycle, transfer or synthesize); {"id", "status"}."""
        return await self._run(self._submit(request, idempotency_key))

    async def submit_transfer(self, input: str, timing: str | list[tuple[str, float]] | None = None,
                              **options: Any) -> JsonDict:
        """Start a transfer job (see `transfer_request` for the options)."""
        return await self.submit(transfer_request(input, timing, **options))

    async def job(self, job_id: str) -> JsonDict:
        """A job's state and progress."""
        return await self._run(self._get_json(f"{self.base}/jobs/{job_id}"))

    async def wait(self, job_id: str, progress: ProgressCallback | None = None, poll: float = 0.2,
                   timeout: float | None = None) -> JsonDict:
        """Poll until the job finished; calls progress(fraction, message); raises JobFailed unless it succeeded."""
        return await self._run(self._wait(job_id, progress, poll, timeout))

    async def result(self, job_id: str, to: str | os.PathLike | None = None) -> bytes | Path:
        """The result BVH: its bytes, or written to the path `to` (which is returned)."""
        return await self._run(self._result(job_id, to))

    async def report(self, job_id: str) -> JsonDict:
        """What the pipeline measured while making the result."""
        return await self._run(self._get_json(f"{self.base}/jobs/{job_id}/report"))

    async def cancel(self, job_id: str) -> JsonDict:
        """Cancel a job that has not finished."""
        return await self._run(self._cancel(job_id))

    async def aclose(self) -> None:
        await self.http.aclose()

    async def __aenter__(self) -> "AsyncClient":
        return self

    async def __aexit__(self, *exc_info: object) -> None:
        await self.aclose()


async def _sleep(seconds: float) -> None:
    # asyncio is imported on first async wait, not with the module: it is a third of the client's import time
    import asyncio
    await asyncio.sleep(seconds)
