"""`locomotion remote transfer`: the local `transfer` run by a locomotion server, through `locomotion.client`."""
from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import Callable

import httpx

from locomotion.client import Client, JobFailed, ProblemError, transfer_request

STDIN = "-"


class RemoteError(Exception):
    """What went wrong on the server or on the way to it, in one line for the user."""


def _describe(error: Exception, server: str) -> str:
    if isinstance(error, ProblemError):
        where = f" (line {error.line})" if error.line else ""
        return f"the server answered {error.status} {error.title}: {error.detail}{where}"
    if isinstance(error, JobFailed):
        return str(error)
    if isinstance(error, httpx.TransportError):
        return f"cannot reach the server {server}: {error}"
    return str(error)


def _clip_id(client: Client, item: str, uploaded: dict[str, str]) -> str:
    """The clip id for a --input/--timing value: an id of the session, or a file (or stdin) uploaded once."""
    if item in uploaded:
        return uploaded[item]
    if item == STDIN:
        clip = client.upload(sys.stdin.buffer.read(), name="stdin")
    elif Path(item).is_file():
        clip = client.upload(Path(item))
    elif item.startswith("c_") and "/" not in item:
        return item  # a clip already in the session (the server says 404 if it is not)
    else:
        raise RemoteError(f"no such file: {item}")
    uploaded[item] = clip["id"]
    return clip["id"]


def remote_transfer(server: str, input_item: str, timing: list[tuple[str, float]], params: dict, *,
                    session_id: str | None = None, token: str | None = None, keep_session: bool = False,
                    progress: Callable[[float, str], None] | None = None,
                    say: Callable[[str], None] = lambda line: None) -> tuple[bytes, dict]:
    """Upload the clips (files not yet on the server), run a transfer job, return the result BVH and report.

    Without `session_id` a new session is made for the run and deleted afterwards (kept, and
    its id and token printed on stderr, with `keep_session`)."""
    token = token or os.environ.get("LOCOMOTION_TOKEN")
    if bool(session_id) != bool(token):
        raise RemoteError("give both --session and --token (or $LOCOMOTION_TOKEN) to use a session, or neither "
                          "for a new one")
    created = session_id is None
    try:
        client = Client.create_session(server) if created else Client(server, session_id, token)
    except (ProblemError, httpx.HTTPError) as error:
        raise RemoteError(_describe(error, server)) from None
    if created and keep_session:
        print(f"session {client.session_id} token {client.token}", file=sys.stderr)
    try:
        with client:
            uploaded: dict[str, str] = {}
            input_id = _clip_id(client, input_item, uploaded)
            sources = [(_clip_id(client, item, uploaded), weight) for item, weight in timing]
            timing_arg = sources[0][0] if len(sources) == 1 and sources[0][1] == 1.0 else (sources or None)
            options = {k: value for k, value in params.items() if value is not None}
            job = client.submit(transfer_request(input_id, timing_arg, **options))
            say(f"job {job['id']} on {server}")
            client.wait(job["id"], progress=progress)
            data = client.result(job["id"])
            report = client.report(job["id"])
            if created and not keep_session:
                client.delete_session()
            return data, report
    except (ProblemError, JobFailed, httpx.HTTPError) as error:
        raise RemoteError(_describe(error, server)) from None
