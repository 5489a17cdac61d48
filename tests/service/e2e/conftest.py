"""Fixtures of the end-to-end service tests (servers are real uvicorn processes).

Every test that uses `server` or `start_server` runs in both modes: embedded (SQLite, files, the
in-process pool) and distributed (PostgreSQL, a Celery queue on Redis, `locomotion worker`
processes). A few tests watch what only one mode has (the API's own job processes, the lock on an
embedded data directory) and skip in the other with the reason. Distributed tests skip when
PostgreSQL or Redis cannot be reached; with LOCOMOTION_REQUIRE_SERVICES=1 (as in CI) that is a
failure. Each distributed server gets its own PostgreSQL schema and Redis key prefix, dropped at the
end of the run.

Starting a server costs seconds of CPU (the API, its upload worker and its job workers each import
the library), so each mode's shared `server` is started once per test process, a module's own
servers (`start_server`) live until the module's end, and servers are stopped all at once, not in
turn.
"""
from __future__ import annotations

from pathlib import Path

import pytest

from e2e_support import Namespaces, Server, Worker, distributed_env, stop_all

MODES = ["embedded", "distributed"]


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


def _server_factory(request, tmp_path_factory, examples_dir, service_mode):
    """(start, servers): start(data_dir=None, examples=False, **settings) -> a running Server."""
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

    return start, servers


def _stop(servers: list[Server]) -> None:
    stop_all([process for server in servers for process in (server, *server.workers)])


@pytest.fixture(scope="module")
def start_server(request, tmp_path_factory, examples_dir, service_mode):
    """Factory: start_server(data_dir=None, examples=False, **settings) -> a running Server, stopped at
    the end of the module.

    Servers start without the example library unless asked (generating it takes a while). In
    distributed mode a server is an API process and one `locomotion worker` with LOCOMOTION_WORKERS
    pool processes."""
    start, servers = _server_factory(request, tmp_path_factory, examples_dir, service_mode)
    yield start
    _stop(servers)


@pytest.fixture(scope="session")
def shared_servers() -> dict[str, Server]:
    """The shared server of each mode, by mode: started on first use, stopped at the end of the run.

    Kept here rather than in a fixture of `service_mode`: under pytest-xdist a worker runs a module's
    embedded tests, then its distributed ones, then the next module's, and a fixture of the mode would
    start the shared servers again at every switch."""
    servers: dict[str, Server] = {}
    yield servers
    _stop(list(servers.values()))


@pytest.fixture(scope="module")
def server(request, tmp_path_factory, examples_dir, service_mode, shared_servers) -> Server:
    """The shared server with default settings (and the example library) of this test's mode."""
    if service_mode not in shared_servers:
        start, _ = _server_factory(request, tmp_path_factory, examples_dir, service_mode)
        shared_servers[service_mode] = start(examples=True)
    return shared_servers[service_mode]
