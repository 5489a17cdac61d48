"""Shared fixtures: the real clips in ../shared/data, mandatory when LOCOMOTION_REQUIRE_DATA is set."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

SHARED_DATA = Path(os.environ.get("LOCOMOTION_SHARED_DATA", Path(__file__).resolve().parents[1].parent / "shared" / "data"))


def _require_data() -> bool:
    return os.environ.get("LOCOMOTION_REQUIRE_DATA", "").lower() not in ("", "0", "false", "no")


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """The folder of real clips; skips when absent, fails instead under LOCOMOTION_REQUIRE_DATA=1."""
    if not (SHARED_DATA / "bandai").is_dir():
        message = f"real clips not found at {SHARED_DATA}"
        if _require_data():
            pytest.fail(message + " (LOCOMOTION_REQUIRE_DATA is set)")
        pytest.skip(message)
    return SHARED_DATA


@pytest.fixture(scope="session")
def bandai_clips(shared_data: Path) -> list[Path]:
    return sorted((shared_data / "bandai").glob("*.bvh"))


@pytest.fixture(scope="session")
def bandai_walks(bandai_clips: list[Path]) -> list[Path]:
    return [p for p in bandai_clips if p.name.startswith("walk_")]
