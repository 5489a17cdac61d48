"""Service settings: data directory and limits, from arguments or LOCOMOTION_* environment variables."""
from __future__ import annotations

import math
import os
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

from .jobs.cpus import usable_cpus

DEFAULT_DATA_DIR = "./var"
# What to install for a mode whose packages are missing (the extras of pyproject.toml).
SERVICE_EXTRA = "pip install 'locomotion[service]'"
DISTRIBUTED_EXTRA = "pip install 'locomotion[service,distributed]'"


class MissingExtra(RuntimeError):
    """The settings ask for a mode whose packages are not installed; the message names the extra."""


def _cores() -> int:
    """The affinity mask capped by a cgroup CPU quota (`docker run --cpus`): see locomotion_service/jobs/cpus.py."""
    return usable_cpus()


@dataclass(frozen=True)
class Settings:
    """Everything the app needs to know; every limit is configurable (env: LOCOMOTION_<FIELD>)."""

    data_dir: Path = field(default_factory=lambda: Path(DEFAULT_DATA_DIR))
    max_upload_bytes: int = 32 * 1024 * 1024
    max_clips_per_session: int = 1000
    max_jobs_in_flight: int = 8
    session_ttl_seconds: int = 7 * 24 * 3600
    cleanup_interval_seconds: int = 3600
    orphan_min_age_seconds: float = 3600.0  # bytes no row stands for are swept once this old
    workers: int = field(default_factory=_cores)
    worker_nice: int = 10            # job processes yield the CPU to the API process
    max_joints: int = 1000
    max_depth: int = 256
    max_frames: int = 1_000_000
    min_frame_time: float = 1e-4     # seconds: a clip claiming a faster frame rate is a 422
    max_frame_time: float = 10.0
    # Job budgets, checked at submit from the job's parameters and its clips' stored analysis.
    max_output_frames: int = 200_000
    max_path_leg_lengths: float = 1000.0
    max_path_points: int = 1000
    max_schedule_segments: int = 100
    max_schedule_cycles: float = 1000.0
    max_stretch: float = 10.0        # each phase factor within [1/max_stretch, max_stretch]
    max_blend_sources: int = 8
    # Limits of one job in its worker process.
    job_time_limit_seconds: float = 300.0
    job_memory_limit_mb: int = 2048  # address space a job may add to its worker (RLIMIT_AS)
    cancel_grace_seconds: float = 0.3  # a cancelled job not reaching a progress check by then is killed
    # Upload analysis: its own processes and a bounded queue (503 past it).
    upload_workers: int = 1
    upload_queue: int = 16           # uploads being analysed or waiting, past which the answer is 503
    upload_memory_limit_mb: int = 2048
    # Requests.
    max_header_bytes: int = 16384    # all request headers together; past it 431
    session_rate_per_minute: float = 60.0   # new sessions per client address (token bucket)
    session_burst: int = 60
    # Several machines (README "Running on several machines"): metadata in PostgreSQL, bytes in a
    # shared store, jobs on a Celery queue. Empty: SQLite in the data directory, files, in-process pool.
    database_url: str = ""           # postgresql://user@host/db (psycopg 3); default sqlite in data_dir
    database_schema: str = ""        # PostgreSQL schema for the tables (default: the search_path's)
    storage: str = "files"           # "files" (under data_dir; a shared volume) or "database"
    broker_url: str = ""             # redis://host:6379/0 or amqp://...: jobs go to `locomotion worker`s
    queue_name: str = "locomotion"   # queue name and Redis key prefix (several installations, one Redis)
    job_lease_seconds: float = 30.0  # a running job whose worker has not beaten for this long is re-run
    queue_visibility_seconds: float = 600.0  # unacknowledged jobs come back to the queue after this
    queue_sweep_seconds: float = 5.0  # how often API processes and workers send the job messages never sent
    examples: bool = True            # bundle the example library at all
    examples_dir: Path | None = None  # where the generated examples live (default: data_dir/examples)
    cors_origins: str = ""           # comma-separated origins (or *) allowed to call the API; empty: CORS off

    @classmethod
    def from_env(cls, data_dir: str | os.PathLike | None = None, **overrides) -> "Settings":
        """Settings from LOCOMOTION_* variables; `data_dir` and `overrides` win over the environment."""
        values: dict = {}
        for f in fields(cls):
            raw = os.environ.get(f"LOCOMOTION_{f.name.upper()}")
            if raw is None or raw == "":
                continue
            if f.name in ("data_dir", "examples_dir"):
                values[f.name] = Path(raw)
            elif f.name == "cors_origins":
                values[f.name] = raw
            elif f.name == "examples":
                values[f.name] = raw.strip().lower() not in ("0", "false", "no", "off")
            elif isinstance(f.default, str):
                values[f.name] = raw.strip()
            elif isinstance(f.default, float):
                try:
                    values[f.name] = float(raw)
                except ValueError:
                    raise ValueError(f"LOCOMOTION_{f.name.upper()} must be a number, got {raw!r}") from None
                if not math.isfinite(values[f.name]) or values[f.name] <= 0:
                    raise ValueError(f"LOCOMOTION_{f.name.upper()} must be a positive number, got {raw!r}")
            else:
                try:
                    values[f.name] = int(raw)
                except ValueError:
                    raise ValueError(f"LOCOMOTION_{f.name.upper()} must be a whole number, got {raw!r}") from None
        if data_dir is not None:
            values["data_dir"] = Path(data_dir)
        values.update({k: v for k, v in overrides.items() if v is not None})
        settings = cls(**values)
        return replace(settings, data_dir=Path(settings.data_dir).resolve(),
                       examples_dir=Path(settings.examples_dir).resolve() if settings.examples_dir else None,
                       workers=max(1, settings.workers))

    @property
    def db_path(self) -> Path:
        return self.data_dir / "locomotion.sqlite3"

    @property
    def metadata_url(self) -> str:
        """The database of the metadata: LOCOMOTION_DATABASE_URL, else SQLite in the data directory."""
        return self.database_url or f"sqlite:///{self.db_path}"

    @property
    def shared(self) -> bool:
        """Several processes may serve this installation (the database is not the embedded SQLite)."""
        return bool(self.database_url) and not self.database_url.startswith("sqlite")

    @property
    def sessions_dir(self) -> Path:
        return self.data_dir / "sessions"

    @property
    def example_root(self) -> Path:
        return self.examples_dir or (self.data_dir / "examples")
