"""docker/ mirrors the README set-up: the image installs the package and runs `locomotion serve`."""
from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_dockerfile_installs_the_package_and_runs_the_service_as_a_user():
    text = (ROOT / "docker" / "Dockerfile").read_text()
    assert re.search(r"^FROM python:3\.1[1-9]-slim", text, re.M)
    for source in re.findall(r"^COPY (.+) \S+$", text, re.M):
        for name in source.split():
            assert (ROOT / name).exists(), f"the Dockerfile copies {name}, which is not in the repository"
    assert "pip install ." in text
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
