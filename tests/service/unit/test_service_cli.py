"""`locomotion serve` and `locomotion worker` come from the service's entry points ("locomotion.commands"),
and say which extra to install where the service's packages (or the distributed mode's) are missing."""
from __future__ import annotations

import os
import subprocess
import sys
from importlib.metadata import entry_points
from pathlib import Path

import pytest

from locomotion.cli.main import build_parser

ROOT = Path(__file__).resolve().parents[3]


def _run(code: str, **env: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT,
                          env={**os.environ, "LOCOMOTION_DATA_DIR": os.devnull, **env})


def test_the_service_registers_serve_and_worker_as_entry_points():
    hooks = {entry.name: entry.value for entry in entry_points(group="locomotion.commands")}
    assert hooks["serve"] == "locomotion_service.cli:add_serve"
    assert hooks["worker"] == "locomotion_service.cli:add_worker"


def test_serve_and_worker_keep_their_options_and_help(capsys):
    parser = build_parser()
    serve = parser.parse_args(["serve", "--host", "0.0.0.0", "--port", "8001", "--data-dir", "d", "--quiet"])
    assert (serve.host, serve.port, serve.data_dir, serve.quiet) == ("0.0.0.0", 8001, "d", True)
    assert serve.func.__module__ == "locomotion_service.cli"
    worker = parser.parse_args(["worker", "--concurrency", "3", "--loglevel", "DEBUG", "--ping"])
    assert (worker.concurrency, worker.loglevel, worker.ping, worker.data_dir) == (3, "DEBUG", True, None)
    with pytest.raises(SystemExit) as exit_info:
        parser.parse_args(["--help"])
    assert exit_info.value.code == 0
    listing = capsys.readouterr().out
    assert "start the REST service" in listing and "run service jobs from the queue" in listing
    # The plugin commands come after the library's own (the library-only install's placeholders:
    # tests/locomotion/cli/test_cli.py).
    assert listing.index("    plot ") < listing.index("    serve ") < listing.index("    worker ")


def test_the_library_never_imports_the_service():
    result = _run("import sys, locomotion, locomotion.cli, locomotion.pipeline; "
                  "print(sorted(m for m in sys.modules if m.split('.')[0] in ('locomotion_service', 'service')))")
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[]"


def test_serve_without_the_service_extra_names_it_and_exits_2():
    result = _run("import sys; sys.modules['uvicorn'] = sys.modules['fastapi'] = None; "
                  "from locomotion.cli.main import main; sys.exit(main(['serve', '--port', '1']))")
    assert result.returncode == 2, result.stderr
    assert "pip install 'locomotion[service]'" in result.stderr and "Traceback" not in result.stderr


def test_worker_without_the_distributed_extra_names_it_and_exits_2():
    result = _run("import sys; sys.modules['celery'] = None; "
                  "from locomotion.cli.main import main; sys.exit(main(['worker']))")
    assert result.returncode == 2, result.stderr
    assert "pip install 'locomotion[service,distributed]'" in result.stderr and "Traceback" not in result.stderr


def test_serve_on_postgresql_without_the_distributed_extra_says_which_extra(tmp_path):
    result = _run("import sys; sys.modules['psycopg'] = None; from locomotion.cli.main import main; "
                  f"sys.exit(main(['serve', '--port', '1', '--data-dir', {str(tmp_path)!r}]))",
                  LOCOMOTION_DATABASE_URL="postgresql://nobody@127.0.0.1:1/none")
    assert result.returncode == 1, result.stderr
    assert result.stderr.startswith("locomotion serve: LOCOMOTION_DATABASE_URL names a PostgreSQL database")
    assert "pip install 'locomotion[service,distributed]'" in result.stderr and "Traceback" not in result.stderr
