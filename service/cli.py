"""`locomotion serve` and `locomotion worker`: the service's commands. The `locomotion` command line
finds them through the entry-point group `locomotion.commands` (pyproject.toml), so that the library
never imports the service; each hook registers its sub-parser with the CLI's common options.
"""
from __future__ import annotations

import os
import sys


def add_serve(subparsers, parents) -> None:
    p = subparsers.add_parser("serve", parents=parents, help="start the REST service")
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1)")
    p.add_argument("--port", type=int, default=8000, help="port to listen on (default 8000)")
    p.add_argument("--data-dir", default=None, help="default: $LOCOMOTION_DATA_DIR or ./var")
    p.set_defaults(func=cmd_serve)


def cmd_serve(args) -> None:
    from service.server import serve  # why: the CLI loads this module on every start; the app loads for serve only
    serve(args.host, args.port, args.data_dir)


def add_worker(subparsers, parents) -> None:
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


def cmd_worker(args) -> None:
    from service.queue import run_worker, worker_answers  # why: Celery and the job store load for worker only
    if args.ping:
        sys.exit(0 if worker_answers() else 1)
    if args.data_dir:
        os.environ["LOCOMOTION_DATA_DIR"] = args.data_dir
    run_worker(args.concurrency, args.loglevel)
