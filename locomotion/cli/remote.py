"""`locomotion remote transfer`: the local `transfer` run by a locomotion server, through `locomotion.client`."""
from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Callable

from locomotion.cli.commands import add_transfer_options, timing_items, transfer_params
from locomotion.cli.common import CliError, add_force, progress_for, say, write_bytes, write_report

if TYPE_CHECKING:
    from locomotion.client import Client

STDIN = "-"


class RemoteError(Exception):
    """What went wrong on the server or on the way to it, in one line for the user."""


def add_remote(subparsers, parents) -> None:
    """`locomotion remote COMMAND`; today the one COMMAND is `transfer`."""
    remote = subparsers.add_parser("remote", help="run a command on a locomotion server (see `remote transfer -h`)")
    remote_sub = remote.add_subparsers(dest="remote_command", required=True)
    p = add_force(remote_sub.add_parser("transfer", parents=parents, help="`transfer` on a server: uploads the "
                                        "clips, runs the job, downloads the result"))
    p.add_argument("--server", required=True, help="the service's base URL, e.g. http://127.0.0.1:8000")
    p.add_argument("--session", help="id of the session to use (default: a new one, deleted at the end)")
    p.add_argument("--token", help="the session's bearer token (default: $LOCOMOTION_TOKEN)")
    p.add_argument("--keep-session", action="store_true",
                   help="keep a new session (its id and token are printed on stderr)")
    add_transfer_options(p, "BVH file to upload (- reads standard input) or the id of a clip in the session")
    p.set_defaults(func=cmd_remote_transfer)


def cmd_remote_transfer(args) -> None:
    params = transfer_params(args)
    try:
        data, report = remote_transfer(args.server, args.input, timing_items(args.timing or []), params,
                                       session_id=args.session, token=args.token, keep_session=args.keep_session,
                                       progress=progress_for(args, "transfer"), say=lambda line: say(args, line))
    except RemoteError as error:
        raise CliError(str(error)) from None
    write_bytes(args.output, data)
    if args.report:
        write_report(args.report, report)
    say(args, f"wrote {args.output}: {len(data)} bytes from {args.server}")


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
    import httpx  # why: httpx and the client (~0.2 s) load for `remote` commands only
    from locomotion.client import Client, JobFailed, ProblemError, transfer_request  # why: as httpx above
    token = token or os.environ.get("LOCOMOTION_TOKEN")
    if bool(session_id) != bool(token):
        raise RemoteError("give both --session and --token (or $LOCOMOTION_TOKEN) to use a session, or neither "
                          "for a new one")
    created = session_id is None
    try:
        client = Client.create_session(server) if created else Client(server, session_id, token)
        if created and keep_session:
            print(f"session {client.session_id} token {client.token}", file=sys.stderr)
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
    except ProblemError as error:
        where = f" (line {error.line})" if error.line else ""
        raise RemoteError(f"the server answered {error.status} {error.title}: {error.detail}{where}") from None
    except httpx.TransportError as error:
        raise RemoteError(f"cannot reach the server {server}: {error}") from None
    except (JobFailed, httpx.HTTPError) as error:
        raise RemoteError(str(error)) from None
