"""The service's sub-commands of `locomotion`: `serve` and `worker`.

Registered in pyproject.toml under the entry-point group "locomotion.commands"; locomotion's CLI calls
each hook with its sub-parsers and the common parent parsers, so the library never names this package.
Nothing here imports the service's dependencies until a command runs: without the service (or the
distributed) extra the command says which extra to install, and exits 2.
"""
from __future__ import annotations

import argparse
import os
import sys

from .config import DISTRIBUTED_EXTRA, SERVICE_EXTRA
# The top-level modules of the extras: a ModuleNotFoundError naming one means the extra is not installed.
SERVICE_MODULES = {"fastapi", "starlette", "uvicorn", "pydantic", "pydantic_core", "multipart", "python_multipart",
                   "httptools", "uvloop", "sqlalchemy", "alembic", "anyio", "matplotlib"}
DISTRIBUTED_MODULES = {"celery", "kombu", "billiard", "redis", "psycopg", "psycopg_binary"}


def add_serve(subparsers, parents: list[argparse.ArgumentParser]) -> None:
    """`locomotion serve`: start the REST service."""
    p = subparsers.add_parser("serve", parents=parents, help="start the REST service")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8000, help="port to listen on (default 8000)")
    p.add_argument("--data-dir", default=None, help="default: $LOCOMOTION_DATA_DIR or ./var")
    p.set_defaults(func=cmd_serve)


def add_worker(subparsers, parents: list[argparse.ArgumentParser]) -> None:
    """`locomotion worker`: run the service's jobs from the queue (distributed mode)."""
    p = subparsers.add_parser("worker", parents=parents, help="run service jobs from the queue (LOCOMOTION_BROKER_URL, "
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


def _not_installed(command: str, error: ModuleNotFoundError, modules: set[str], install: str) -> None:
    """Exit 2 naming the extra when `error` is a missing dependency of it (any other error is a bug)."""
    if (error.name or "").split(".")[0] not in modules:
        raise error
    print(f"locomotion {command}: {error.name} is not installed, and the command needs it: {install}",
          file=sys.stderr)
    raise SystemExit(2)


def cmd_serve(args) -> None:
    try:
        from .server import serve  # uvicorn, FastAPI, SQLAlchemy: the service extra, loaded when the command runs
    except ModuleNotFoundError as error:
        _not_installed("serve", error, SERVICE_MODULES, SERVICE_EXTRA)
    serve(args.host, args.port, args.data_dir)


def cmd_worker(args) -> None:
    try:
        from .jobs.queue import run_worker, worker_answers  # Celery: the distributed extra, loaded when it runs
    except ModuleNotFoundError as error:
        _not_installed("worker", error, SERVICE_MODULES | DISTRIBUTED_MODULES, DISTRIBUTED_EXTRA)
    if args.ping:
        sys.exit(0 if worker_answers() else 1)
    if args.data_dir:
        os.environ["LOCOMOTION_DATA_DIR"] = args.data_dir
    run_worker(args.concurrency, args.loglevel)
