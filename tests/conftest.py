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


# --- PostgreSQL and Redis for the distributed mode of the service -----------------------------------
TEST_DATABASE_URL = os.environ.get("LOCOMOTION_TEST_DATABASE_URL", "postgresql://postgres@127.0.0.1:5432/test")
TEST_BROKER_URL = os.environ.get("LOCOMOTION_TEST_BROKER_URL", "redis://127.0.0.1:6379/0")


def _require_services() -> bool:
    return os.environ.get("LOCOMOTION_REQUIRE_SERVICES", "").lower() not in ("", "0", "false", "no")


def services_unreachable() -> str | None:
    """None when PostgreSQL and Redis answer; else why not."""
    try:
        import psycopg
        with psycopg.connect(TEST_DATABASE_URL, connect_timeout=3) as connection:
            connection.execute("SELECT 1")
    except Exception as error:  # any failure to connect is the reason
        return f"PostgreSQL at {TEST_DATABASE_URL} cannot be reached ({type(error).__name__}: {error})"
    try:
        import redis
        redis.Redis.from_url(TEST_BROKER_URL, socket_connect_timeout=3).ping()
    except Exception as error:
        return f"Redis at {TEST_BROKER_URL} cannot be reached ({type(error).__name__}: {error})"
    return None


@pytest.fixture(scope="session")
def services() -> tuple[str, str]:
    """(database URL, broker URL) of PostgreSQL and Redis; skips when either cannot be reached, and
    fails instead under LOCOMOTION_REQUIRE_SERVICES=1."""
    reason = services_unreachable()
    if reason is not None:
        if _require_services():
            pytest.fail(reason + " (LOCOMOTION_REQUIRE_SERVICES is set)")
        pytest.skip("distributed mode: " + reason)
    return TEST_DATABASE_URL, TEST_BROKER_URL
