"""docker/ mirrors the README set-up: the image installs the package and runs `locomotion serve`."""
from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]


def test_dockerfile_installs_the_package_and_runs_the_service_as_a_user():
    text = (ROOT / "docker" / "Dockerfile").read_text()
    assert re.search(r"^FROM python:3\.1[1-9]-slim", text, re.M)
    for source in re.findall(r"^COPY (.+) \S+$", text, re.M):
        for name in source.split():
            assert (ROOT / name).exists(), f"the Dockerfile copies {name}, which is not in the repository"
    assert re.search(r"^RUN pip install (--[\w-]+ )*\.", text, re.M)
    user = re.search(r"^USER (\S+)", text, re.M)
    assert user and user.group(1) not in ("root", "0")
    assert 'VOLUME ["/data"]' in text and "LOCOMOTION_DATA_DIR=/data" in text
    assert re.search(r"^HEALTHCHECK .*\n?.*/healthz", text, re.M)
    assert '"locomotion", "serve"' in text and "0.0.0.0" in text


def test_compose_builds_that_image_with_a_data_volume():
    text = (ROOT / "docker" / "compose.yaml").read_text()
    assert "dockerfile: docker/Dockerfile" in text and "context: .." in text
    assert re.search(r"^\s+- locomotion-data:/data$", text, re.M)
    assert "8000:8000" in text


def _lock() -> dict[str, tuple[str, list[str]]]:
    """requirements.lock as name -> (pinned version, hashes)."""
    pins: dict[str, tuple[str, list[str]]] = {}
    name = None
    for line in (ROOT / "requirements.lock").read_text().splitlines():
        pinned = re.match(r"^([A-Za-z0-9_.-]+)==([^ ;\\]+)", line)
        if pinned:
            name = pinned.group(1).lower().replace("_", "-")
            pins[name] = (pinned.group(2), [])
        elif name and "--hash=sha256:" in line:
            pins[name][1].append(line.split("--hash=sha256:")[1].strip(" \\"))
    return pins


def test_the_lock_pins_every_dependency_with_hashes_within_the_declared_bounds():
    import tomllib

    from packaging.requirements import Requirement
    from packaging.version import Version
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())
    pins = _lock()
    # The image's set: the library, the service in both modes, and what builds the project.
    extras = project["project"]["optional-dependencies"]
    declared = [Requirement(text) for text in project["project"]["dependencies"] + extras["service"]
                + extras["distributed"] + project["build-system"]["requires"]]
    declared = [requirement for requirement in declared if requirement.marker is None or requirement.marker.evaluate()]
    for requirement in declared:
        name = requirement.name.lower().replace("_", "-")
        assert name in pins, f"{name} is a dependency but is not in requirements.lock: run `make lock`"
        assert requirement.specifier.contains(Version(pins[name][0]), prereleases=True), \
            f"requirements.lock pins {name}=={pins[name][0]}, outside {requirement}: run `make lock`"
    for name, (pinned, hashes) in pins.items():
        assert hashes and all(re.fullmatch(r"[0-9a-f]{64}", h) for h in hashes), f"{name}=={pinned} has no hashes"


def test_the_image_installs_the_lock_then_the_project_without_resolving_again():
    text = (ROOT / "docker" / "Dockerfile").read_text()
    lock = re.search(r"^RUN pip install --require-hashes --no-deps -r requirements\.lock$", text, re.M)
    project = re.search(r"^RUN pip install --no-deps --no-build-isolation \.", text, re.M)
    assert lock and project and lock.start() < project.start()
    assert text.index("COPY requirements.lock") < lock.start() < text.index("COPY locomotion")
    assert "!requirements.lock" in (ROOT / "docker" / "Dockerfile.dockerignore").read_text()


def test_the_uid_of_the_image_is_documented_for_bind_mounts():
    text = (ROOT / "docker" / "Dockerfile").read_text()
    uid = re.search(r"useradd .*--uid (\d+)", text).group(1)
    gid = re.search(r"groupadd .*--gid (\d+)", text).group(1)
    readme = (ROOT / "README.md").read_text()
    assert f"uid {uid}" in readme and f"chown -R {uid}:{gid}" in readme
    assert f"uid {uid}" in text


def test_a_users_own_service_package_does_not_meet_ours(tmp_path):
    """A `service` package of the user's (here one that fails on import) is not ours: the app imports
    and `locomotion serve` parses as if it were not there."""
    import os
    import subprocess
    import sys
    fake = tmp_path / "service"
    fake.mkdir()
    (fake / "__init__.py").write_text("raise ImportError('the user\'s own service package')\n")
    code = ("import sys, locomotion_service.app; from locomotion.cli.main import build_parser; "
            "args = build_parser().parse_args(['serve', '--port', '1']); print(args.port, args.func.__module__)")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                            env={**os.environ, "PYTHONPATH": str(tmp_path)}, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr and result.stdout.split()[0] == "1"


def test_the_wheel_installs_locomotion_and_locomotion_service_only():
    import tomllib
    from setuptools import find_packages
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]["find"]
    top_level = {name.split(".")[0] for name in find_packages(str(ROOT), include=config["include"])}
    assert top_level == {"locomotion", "locomotion_service"}


def test_the_library_needs_numpy_and_scipy_alone_and_the_extras_bring_the_rest():
    import tomllib

    from packaging.requirements import Requirement
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    names = lambda texts: {Requirement(text).name.lower() for text in texts}  # noqa: E731
    extras = project["optional-dependencies"]
    assert names(project["dependencies"]) == {"numpy", "scipy"}
    assert names(extras["plots"]) == {"matplotlib"} and names(extras["client"]) == {"httpx"}
    assert {"fastapi", "uvicorn", "pydantic", "python-multipart", "sqlalchemy", "alembic", "matplotlib"} <= \
        names(extras["service"])
    assert not names(extras["service"]) & {"celery", "psycopg", "redis"}
    assert names(extras["distributed"]) == {"psycopg", "celery", "redis"}
    assert "locomotion[service,distributed,plots,client]" in extras["test"]
    assert project["license"] and (ROOT / "LICENSE").is_file()
    assert all((ROOT / path).is_file() for path in project["license-files"])
