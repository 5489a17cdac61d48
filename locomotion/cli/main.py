"""`locomotion` command line: info, convert, synth, analyze, cycle, table, transfer, synthesize, plot, serve, worker,
remote.

Exit codes: 0 success, 1 a clear error on stderr (bad input, impossible request), 2 bad usage.
A clip argument of `-` reads standard input and `-o -` writes standard output; an existing
output file is kept unless --force is given; --quiet silences progress and status lines.
"""
from __future__ import annotations

import argparse
import os
import sys
from importlib.metadata import PackageNotFoundError, version

from locomotion.cli import commands, remote
from locomotion.cli.common import CliError, UsageError
from locomotion.errors import BvhError, LocomotionError


def _version() -> str:
    try:
        return version("locomotion")
    except PackageNotFoundError:  # a source tree that is not installed
        return "0.0.0"


def cmd_serve(args) -> None:
    try:
        import service
    except ModuleNotFoundError:
        raise CliError("the `service` package of locomotion is not installed (pip install locomotion)") from None
    if getattr(service, "DISTRIBUTION", None) != "locomotion":
        where = getattr(service, "__file__", None) or list(getattr(service, "__path__", []))
        raise CliError(f"the `service` package found at {where} is not locomotion's (another distribution "
                       "uses the name): install locomotion in a virtual environment of its own")
    from service.server import serve
    serve(args.host, args.port, args.data_dir)


def cmd_worker(args) -> None:
    from service.queue import run_worker, worker_answers
    if args.ping:
        sys.exit(0 if worker_answers() else 1)
    if args.data_dir:
        os.environ["LOCOMOTION_DATA_DIR"] = args.data_dir
    run_worker(args.concurrency, args.loglevel)


def _common() -> argparse.ArgumentParser:
    """Options every command takes."""
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("-q", "--quiet", action="store_true", help="no progress bar and no status lines")
    return common


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="locomotion", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}",
                        help="print the version and exit")
    sub = parser.add_subparsers(dest="command", required=True)
    common = [_common()]

    for add in commands.COMMANDS:
        add(sub, common)

    p = sub.add_parser("serve", parents=common, help="start the REST service")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8000, help="port to listen on (default 8000)")
    p.add_argument("--data-dir", default=None, help="default: $LOCOMOTION_DATA_DIR or ./var")
    p.set_defaults(func=cmd_serve)

    p = sub.add_parser("worker", parents=common, help="run service jobs from the queue (LOCOMOTION_BROKER_URL, "
                                                      "LOCOMOTION_DATABASE_URL: the API's settings)")
    p.add_argument("--concurrency", type=int, default=None, help="jobs at once (default: $LOCOMOTION_WORKERS, "
                                                                  "or the cores)")
    p.add_argument("--data-dir", default=None, help="the shared data directory (files storage); default: "
                                                    "$LOCOMOTION_DATA_DIR or ./var")
    p.add_argument("--loglevel", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"],
                   help="log level (default INFO)")
    p.add_argument("--ping", action="store_true", help="exit 0 when a worker on this host answers through the "
                                                       "broker, else 1 (a container health check)")
    p.set_defaults(func=cmd_worker)

    remote.add_remote(sub, common)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        args.func(args)
    except UsageError as error:
        command = " ".join(filter(None, [args.command, getattr(args, "remote_command", None)]))
        print(f"usage error: locomotion {command}: {error} (see locomotion {command} --help)", file=sys.stderr)
        return 2
    except (CliError, LocomotionError, BvhError) as error:
        print(f"locomotion {args.command}: {error}", file=sys.stderr)
        return 1
    except OSError as error:
        print(f"locomotion {args.command}: {error}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
