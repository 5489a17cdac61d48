"""Fixtures of the end-to-end service tests (servers are real uvicorn processes).

Every test that uses `server` or `start_server` runs embedded (SQLite, files, the in-process pool);
the API, job, HTTP, client and short-take tests also run distributed (PostgreSQL, a Celery queue on
Redis, `locomotion worker` processes), and LOCOMOTION_E2E_ALL_MODES=1 runs every one of them in both
modes (it takes the suite past 10 minutes on 2 cores: the browser, plot, fuzz and hostile-request
tests add about 4 minutes distributed, and what they test is above the store and the queue). Distributed tests skip when PostgreSQL or Redis cannot be reached; with
LOCOMOTION_REQUIRE_SERVICES=1 (as in CI) that is a failure. Each distributed server gets its own
PostgreSQL schema and Redis key prefix, dropped at the end of the run.
"""
from __future__ import annotations

import os
from pathlib import Path

import pytest

from service_support import Namespaces, Server, Worker, distributed_env

MODES = ["embedded", "distributed"]
DISTRIBUTED_MODULES = {"test_service_api", "test_service_jobs", "test_service_http", "test_client",
                       "test_service_short_takes", "test_service_scale"}


def pytest_collection_modifyitems(config, items):
    """Deselect the distributed runs of the modules outside DISTRIBUTED_MODULES (unless all modes are asked)."""
    if os.environ.get("LOCOMOTION_E2E_ALL_MODES", "").lower() not in ("", "0", "false", "no"):
        return
    dropped = [item for item in items
               if getattr(item, "callspec", None) is not None
               and item.callspec.params.get("service_mode") == "distributed"
               and item.module.__name__.rsplit(".", 1)[-1] not in DISTRIBUTED_MODULES]
    if dropped:
        config.hook.pytest_deselected(items=dropped)
        items[:] = [item for item in items if item not in set(dropped)]


@pytest.fixture(scope="session")
def namespaces(services):
    spaces = Namespaces(*services)
    yield spaces
    spaces.drop()


@pytest.fixture(scope="session")
def examples_dir(tmp_path_factory) -> Path:
    """One example library for all test servers (it is generated once per library version)."""
    return tmp_path_factory.mktemp("examples")


@pytest.fixture(scope="session", params=MODES)
def service_mode(request) -> str:
    """Which mode the servers of this test run in; distributed needs PostgreSQL and Redis (see `services`)."""
    if request.param == "distributed":
        request.getfixturevalue("services")
    return request.param


@pytest.fixture(scope="session")
def start_server(request, tmp_path_factory, examples_dir, service_mode):
    """Factory: start_server(data_dir=None, examples=False, **settings) -> a running Server, stopped at the end.

    Servers start without the example library unless asked (generating it takes a while). In
    distributed mode a server is an API process and one `locomotion worker` with LOCOMOTION_WORKERS
    pool processes."""
    servers: list[Server] = []

    def start(data_dir: Path | None = None, examples: bool = False, **settings) -> Server:
        data_dir = data_dir or tmp_path_factory.mktemp("data")
        env = {"LOCOMOTION_EXAMPLES_DIR": str(examples_dir), "LOCOMOTION_WORKERS": "2",
               "LOCOMOTION_EXAMPLES": str(examples).lower()}
        env.update({f"LOCOMOTION_{k.upper()}": str(v) for k, v in settings.items()})
        workers = []
        if service_mode == "distributed":
            env.update(distributed_env(request.getfixturevalue("namespaces"), data_dir))
            workers = [Worker(env, data_dir.with_suffix(".worker.log"), concurrency=int(env["LOCOMOTION_WORKERS"]))]
        server = Server(data_dir, env, workers=workers).start()
        servers.append(server)
        return server

    yield start
    for server in servers:
        server.close()


@pytest.fixture(scope="session")
def server(start_server) -> Server:
    """The shared server with default settings (and the example library)."""
    return start_server(examples=True)
