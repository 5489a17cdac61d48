"""The job runner of an API process: the in-process pool (jobs.pool), or the Celery queue to
`locomotion worker`s (jobs.queue) when LOCOMOTION_BROKER_URL is set."""
from __future__ import annotations

from typing import Protocol

from ..config import DISTRIBUTED_EXTRA, MissingExtra, Settings
from ..storage.store import Store
from .pool import JobRunner


class Runner(Protocol):
    """What the routes and the lifespan ask of a runner; the job rows in the store are the truth."""

    def start(self) -> None: ...

    def submit(self, job_id: str) -> None: ...

    def cancel(self, job_id: str) -> None: ...

    def busy_workers(self) -> int: ...

    def shutdown(self) -> None: ...


def make_runner(settings: Settings, store: Store) -> Runner:
    """Jobs on `locomotion worker`s through the broker when one is set, else in this process's pool."""
    if settings.broker_url:
        if not settings.shared:
            raise ValueError("LOCOMOTION_BROKER_URL needs LOCOMOTION_DATABASE_URL=postgresql://...: workers on "
                             "other machines cannot reach the embedded SQLite")
        try:
            from .queue import QueueRunner  # Celery, of the distributed extra: only when a broker is set
        except ImportError as error:
            raise MissingExtra(f"LOCOMOTION_BROKER_URL is set, but the distributed mode's packages are not "
                               f"installed ({error.name} is missing): {DISTRIBUTED_EXTRA}") from None
        return QueueRunner(settings, store)
    return JobRunner(settings, store)
