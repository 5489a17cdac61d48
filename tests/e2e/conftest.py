"""Fixtures of the end-to-end service tests (servers are real uvicorn processes)."""
from __future__ import annotations

from pathlib import Path

import pytest

from service_support import Server


@pytest.fixture(scope="session")
def examples_dir(tmp_path_factory) -> Path:
    """One example library for all test servers (it is generated once per library version)."""
    return tmp_path_factory.mktemp("examples")


@pytest.fixture(scope="session")
def start_server(tmp_path_factory, examples_dir):
    """Factory: start_server(data_dir=None, examples=False, **settings) -> a running Server, stopped at the end.

    Servers start without the example library unless asked (generating it takes a while)."""
    servers: list[Server] = []

    def start(data_dir: Path | None = None, examples: bool = False, **settings) -> Server:
        data_dir = data_dir or tmp_path_factory.mktemp("data")
        env = {"LOCOMOTION_EXAMPLES_DIR": str(examples_dir), "LOCOMOTION_WORKERS": "2",
               "LOCOMOTION_EXAMPLES": str(examples).lower()}
        env.update({f"LOCOMOTION_{k.upper()}": str(v) for k, v in settings.items()})
        server = Server(data_dir, env).start()
        servers.append(server)
        return server

    yield start
    for server in servers:
        server.stop()


@pytest.fixture(scope="session")
def server(start_server) -> Server:
    """The shared server with default settings (and the example library)."""
    return start_server(examples=True)
