"""Swagger UI and ReDoc, which /docs and /redoc load from the package, are vendored as VENDORED-docs.json records."""
from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
VENDOR = ROOT / "locomotion_service" / "static" / "vendor-docs"
RECORD = VENDOR / "VENDORED-docs.json"


def _packages() -> list[dict]:
    return json.loads(RECORD.read_text())["packages"]


def test_every_recorded_file_is_there_unchanged():
    for package in _packages():
        assert package["files"], f"{package['package']} records no files"
        for name, digest in package["files"].items():
            path = VENDOR / name
            assert path.is_file(), f"{name} is recorded in {RECORD.name} but missing"
            assert hashlib.sha256(path.read_bytes()).hexdigest() == digest, f"{name} differs from its record"


def test_nothing_is_there_without_a_record():
    recorded = {name for package in _packages() for name in package["files"]}
    present = {str(p.relative_to(VENDOR)) for p in VENDOR.rglob("*") if p.is_file() and p != RECORD}
    assert present == recorded, f"unrecorded: {sorted(present - recorded)}, missing: {sorted(recorded - present)}"


def test_versions_are_pinned_and_licences_shipped():
    names = set()
    for package in _packages():
        names.add(package["package"])
        assert re.fullmatch(r"\d+\.\d+\.\d+", package["version"]), package["version"]
        assert package["version"] in package["source"]
        assert package["licence_file"] in package["files"]
        licence = (VENDOR / package["licence_file"]).read_text()
        assert ("Apache License" if package["licence"] == "Apache-2.0" else "MIT License") in licence
        assert package["tarball_integrity"].startswith("sha512-")
    assert names == {"swagger-ui-dist", "redoc"}


def test_the_docs_pages_load_only_the_vendored_files():
    from locomotion_service.routes.pages import VENDOR as URL_PREFIX
    recorded = {name for package in _packages() for name in package["files"]}
    source = (ROOT / "locomotion_service" / "routes" / "pages.py").read_text()
    for path in re.findall(r'\{VENDOR\}/([^"]+)"', source):
        assert path in recorded, f"/docs or /redoc loads {path}, which is not vendored"
    assert URL_PREFIX == "/static/vendor-docs"
