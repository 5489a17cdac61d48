"""The third-party scripts the preview page uses are vendored unchanged, as VENDORED.json records them."""
from __future__ import annotations

import fnmatch
import hashlib
import json
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]
STATIC = ROOT / "locomotion_service" / "static"
VENDOR = STATIC / "vendor"


def _record() -> dict:
    return json.loads((VENDOR / "VENDORED.json").read_text())


def test_every_vendored_file_matches_its_recorded_sha256():
    for package in _record()["packages"]:
        assert package["files"], f"{package['package']} records no files"
        for name, digest in package["files"].items():
            path = VENDOR / name
            assert path.is_file(), f"{name} is recorded in VENDORED.json but missing"
            assert hashlib.sha256(path.read_bytes()).hexdigest() == digest, f"{name} differs from its record"


def test_nothing_is_vendored_without_a_record():
    recorded = {name for package in _record()["packages"] for name in package["files"]}
    present = {str(p.relative_to(VENDOR)) for p in VENDOR.rglob("*") if p.is_file() and p.name != "VENDORED.json"}
    assert present == recorded, f"unrecorded: {sorted(present - recorded)}, missing: {sorted(recorded - present)}"


def test_each_package_is_pinned_with_its_licence_file():
    for package in _record()["packages"]:
        assert package["version"].count(".") == 2 and not package["version"].startswith(("^", "~", ">"))
        assert package["licence_file"] in package["files"]
        assert package["licence"] in (VENDOR / package["licence_file"]).read_text()
        assert package["tarball_integrity"].startswith("sha512-")


def test_three_has_what_the_page_and_the_node_reader_import():
    files = next(p for p in _record()["packages"] if p["package"] == "three")["files"]
    for name in ("three/build/three.module.js", "three/build/three.core.js",
                 "three/examples/jsm/loaders/BVHLoader.js", "three/examples/jsm/controls/OrbitControls.js"):
        assert name in files
    # three.module.js loads its core beside it; nothing else outside the vendored set.
    assert "from './three.core.js'" in (VENDOR / "three/build/three.module.js").read_text()


def test_the_static_files_ship_inside_the_package():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    patterns = config["tool"]["setuptools"]["package-data"]["locomotion_service"]
    service_dir = ROOT / "locomotion_service"
    for path in STATIC.rglob("*"):
        if path.is_file():
            relative = str(path.relative_to(service_dir))
            assert any(fnmatch.fnmatch(relative, pattern) for pattern in patterns), f"{relative} would not ship"
