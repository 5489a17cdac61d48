"""The service's shape: library.py is its one door into `locomotion`, the embedded mode needs none of
the distributed mode's packages, and no function is over 120 lines or imports inside without a reason."""
from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
PACKAGE = ROOT / "locomotion_service"


def _modules(folder: Path):
    for path in sorted(folder.rglob("*.py")):
        yield path, ast.parse(path.read_text(), str(path))


def _imported(tree: ast.AST) -> set[str]:
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
    return names


def test_library_py_is_the_only_door_into_locomotion():
    doors = {path.relative_to(PACKAGE).as_posix() for path, tree in _modules(PACKAGE)
             if any(name.split(".")[0] == "locomotion" for name in _imported(tree))}
    assert doors == {"library.py"}


def test_the_library_names_no_service_module():
    for path, tree in _modules(ROOT / "locomotion"):
        assert not {name.split(".")[0] for name in _imported(tree)} & {"locomotion_service", "service"}, path


def test_no_function_over_120_lines_and_no_unexplained_import_inside_one():
    for path, tree in _modules(PACKAGE):
        lines = path.read_text().splitlines()
        for node in ast.walk(tree):
            if not isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                continue
            where = f"{path.relative_to(ROOT)}:{node.lineno} {node.name}"
            assert node.end_lineno - node.lineno + 1 <= 120, f"{where} is over 120 lines"
            for inner in ast.walk(node):
                if isinstance(inner, (ast.Import, ast.ImportFrom)):
                    line, above = lines[inner.lineno - 1], lines[inner.lineno - 2].strip()
                    assert "#" in line or above.startswith("#"), f"{where}: an import without a comment saying why"


def test_the_embedded_mode_runs_without_the_distributed_extra(tmp_path):
    """Celery, kombu, redis and psycopg unimportable: the app starts, serves, and a distributed setting
    names the extra to install."""
    code = f"""
import sys
for name in ("celery", "kombu", "billiard", "redis", "psycopg"):
    sys.modules[name] = None
from fastapi.testclient import TestClient
from locomotion_service.app import create_app
from locomotion_service.config import Settings
settings = Settings.from_env(data_dir={str(tmp_path / "data")!r}, examples=False, workers=1)
with TestClient(create_app(settings)) as client:
    assert client.get("/healthz").json()["status"] == "ok"
    assert client.post("/v1/sessions", params={{"examples": "false"}}).status_code == 201
for url in ("postgresql://nobody@127.0.0.1:1/none", ""):
    try:
        create_app(Settings.from_env(data_dir={str(tmp_path / "other")!r}, database_url=url,
                                     broker_url="redis://127.0.0.1:1/0"))
    except (RuntimeError, ValueError) as error:  # MissingExtra is a RuntimeError
        print(type(error).__name__, error)
print("loaded:", sorted(m for m in ("celery", "kombu", "redis", "psycopg") if sys.modules.get(m) is not None))
"""
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=180, cwd=ROOT,
                            env={**os.environ, "LOCOMOTION_DATA_DIR": str(tmp_path / "env")})
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()
    assert lines[0].startswith("MissingExtra") and "pip install 'locomotion[service,distributed]'" in lines[0]
    assert "psycopg is missing" in lines[0]
    assert lines[1].startswith("ValueError") and "LOCOMOTION_DATABASE_URL=postgresql" in lines[1]
    assert lines[-1] == "loaded: []"


def test_a_broker_without_celery_names_the_extra(monkeypatch, tmp_path):
    import pytest

    from locomotion_service.config import Settings
    from locomotion_service.jobs.runner import make_runner
    monkeypatch.setitem(sys.modules, "celery", None)
    monkeypatch.delitem(sys.modules, "locomotion_service.jobs.queue", raising=False)
    settings = Settings(data_dir=tmp_path, database_url="postgresql://nobody@127.0.0.1:1/none",
                        broker_url="redis://127.0.0.1:1/0")
    with pytest.raises(RuntimeError, match=r"celery is missing\): pip install 'locomotion\[service,distributed\]'"):
        make_runner(settings, store=None)
