"""Jobs on a distributed task queue (Celery on Redis or RabbitMQ) when LOCOMOTION_BROKER_URL is set.

The API process only queues job ids (`QueueRunner`, the same interface as the in-process
JobRunner); `locomotion worker` processes on any machine with the same settings run them
(jobs.execute.run_job). The database stays the truth: a worker claims the job row before it
runs and only the claiming attempt may write progress or the result.

Delivery: a message is acknowledged after the job ran (acks_late) and given back when the process
running it dies (reject_on_worker_lost); a message whose worker vanished with it (kill -9 of the
whole machine) comes back after the visibility timeout. Independently, every API process and
every worker sweeps (`sweep_queue`): running jobs whose worker stopped renewing its lease go back
to the queue (once: a job whose worker dies twice fails), and queued jobs whose message was never
sent (jobs.sent_at empty: their API process died between the row and the message) are sent.
Cancel sets the row and revokes the message; the job stops at its next progress report, or its
worker kills the pool process running it after the grace time (`watch_jobs`).
"""
from __future__ import annotations

import logging
import os
import socket
import sys
import threading
import time
from dataclasses import asdict
from functools import partial

from celery import Celery, signals
from celery.exceptions import SoftTimeLimitExceeded

from ..config import Settings
from ..library import bvh_limits
from ..storage.store import Store
from . import execute, process
from .cpus import one_thread_per_process
from .process import time_limit_message

log = logging.getLogger("locomotion_service.queue")
TASK = "locomotion.run_job"
MAX_ATTEMPTS = 2
DEAD_WORKER_REASON = ("the worker running the job stopped (killed, or its machine went away) twice; "
                      "the job was run again once and not a third time")


def make_celery(settings: Settings) -> Celery:
    """The Celery app of this installation (broker, queue and key prefix from the settings)."""
    app = Celery("locomotion", broker=settings.broker_url, set_as_current=False)
    prefix = f"{settings.queue_name}:"
    app.conf.update(
        task_acks_late=True,
        task_reject_on_worker_lost=True,
        task_acks_on_failure_or_timeout=True,
        worker_prefetch_multiplier=1,       # a worker holds only the job it runs: the others stay free to take
        task_ignore_result=True,            # results and status are in the database
        task_serializer="json", accept_content=["json"],
        task_default_queue=settings.queue_name,
        broker_connection_retry_on_startup=True,
        broker_transport_options={
            "visibility_timeout": settings.queue_visibility_seconds,
            "global_keyprefix": prefix,
            "unacked_restore_interval": min(10.0, max(1.0, settings.queue_visibility_seconds / 3)),
            "unacked_restore_throttle": 1,
        },
        broker_pool_limit=4,
        worker_hijack_root_logger=False,
        worker_send_task_events=False,
        worker_enable_remote_control=True,  # revoke reaches the workers
    )
    # The job's wall-time limit: a soft limit raised inside the job (it fails with the reason), and a
    # hard one a little later that kills a pool process stuck in C code.
    app.task(name=TASK, bind=True, acks_late=True, reject_on_worker_lost=True,
             soft_time_limit=settings.job_time_limit_seconds,
             time_limit=settings.job_time_limit_seconds + 30)(_run_task)
    return app


# The worker process's store, opened once per process (a Celery task gets only its arguments).
_worker_store: Store | None = None


def _store() -> Store:
    global _worker_store
    if _worker_store is None:
        _worker_store = Store(Settings.from_env(), pool_size=2)
    return _worker_store


def _run_task(task, job_id: str) -> str:
    store = _store()
    settings = store.settings
    status = execute.run_job(store, job_id, asdict(bvh_limits(settings)), settings.job_memory_limit_mb,
                            worker=f"{socket.gethostname()}:{os.getppid()}/{os.getpid()}",
                            time_limit=(SoftTimeLimitExceeded,),
                            time_limit_reason=time_limit_message(settings.job_time_limit_seconds))
    log.info("job %s: %s", job_id, status)
    if status == "over-memory":
        # Leaving the process from inside the task would lose its result (Celery logs a WorkerLostError);
        # the heap is trimmed here, and a process still too big is replaced once its result is delivered
        # (worker_max_memory_per_child, set in run_worker).
        process.release_heap()
    return status


CANCEL_POLL = 0.2  # seconds between a worker's looks at the rows of the jobs its pool runs
OVER = ("cancelled", "failed")  # a row in one of these (or gone) has no use for its running attempt


@signals.worker_ready.connect
def _start_job_watch(sender=None, **_) -> None:
    """In the worker's main process: watch the jobs its pool runs (see `watch_jobs`)."""
    threading.Thread(target=watch_jobs, args=(sender.hostname,), name="job-watch", daemon=True).start()


def watch_jobs(hostname: str) -> None:
    """The worker's own supervisor of its pool, in its main process (a thread; it never returns).

    Leases: it renews the lease of every job its pool runs. A pool process busy in a long C call
    (writing 40 MB of BVH text) may hold its GIL for seconds, so its own heartbeat thread can miss a
    lease; this process only talks to the broker and the database, and dies with the machine, which
    is what the lease is there to notice.

    Forced stop: a job whose row is over (cancelled from any API process, failed, or its session
    deleted) stops at its next progress report; one that does not report within
    LOCOMOTION_CANCEL_GRACE_SECONDS (stuck in a long computation) has its pool process killed, through
    Celery's own revoke-and-terminate on this worker (the message is acknowledged, not re-run; the pool
    starts a fresh process), and what its result write left is removed.

    Sweep: like every API process, it sends the job messages that were never sent (`sweep_queue`)."""
    from celery.worker import state  # the worker's own request state: only in a worker's main process

    settings = Settings.from_env()
    store = Store(settings, pool_size=1)
    celery = make_celery(settings)
    control = celery.control
    renew_every = max(settings.job_lease_seconds / 4.0, 0.05)
    last_renewal = last_sweep = time.monotonic()
    sweep_every = min(settings.queue_sweep_seconds, settings.job_lease_seconds / 2)
    over_since: dict[str, float] = {}      # job id -> when this process first saw its row over
    killed: dict[str, str | None] = {}     # job id -> its session id, for the jobs it had killed
    while True:
        time.sleep(min(CANCEL_POLL, renew_every, settings.cancel_grace_seconds))
        try:
            running = {request.id for request in list(state.active_requests)}
            now = time.monotonic()
            if running and now - last_renewal >= renew_every:
                store.renew_leases(sorted(running))
                last_renewal = now
            if now - last_sweep >= sweep_every:  # the API processes sweep too; with none left, jobs still go on
                last_sweep = now
                sweep_queue(store, celery, settings)
            rows = store.job_states(sorted(running)) if running else {}
            for job_id in running - set(killed):
                status, session_id = rows.get(job_id, (None, None))
                if status not in OVER and status is not None:
                    over_since.pop(job_id, None)
                elif now - over_since.setdefault(job_id, now) >= settings.cancel_grace_seconds:
                    log.warning("job %s is %s but its pool process went on for %.1f s; killing it", job_id,
                                status or "deleted", now - over_since[job_id])
                    control.revoke(job_id, terminate=True, signal="SIGKILL", destination=[hostname])
                    killed[job_id] = session_id
            for job_id in [job_id for job_id in killed if job_id not in running]:
                session_id = killed.pop(job_id)
                over_since.pop(job_id, None)
                if session_id is not None:  # (a deleted session took its bytes with it)
                    store.discard_result(session_id, job_id)
            for job_id in set(over_since) - running:
                over_since.pop(job_id)
        except Exception:  # the database or broker is away for a moment: look again next time
            log.warning("job watch failed", exc_info=True)


@signals.worker_process_init.connect
def _child_started(**_) -> None:
    """A pool process dies with its worker: after kill -9 of `locomotion worker` its job must not go on."""
    settings = Settings.from_env()
    process.init_worker(os.getppid(), settings.worker_nice)
    process.warm_up()


def send_job(celery: Celery, job_id: str) -> None:
    """Publish the job's message (its task id is the job id: a revoke names it)."""
    celery.send_task(TASK, args=[job_id], task_id=job_id)


def sweep_queue(store: Store, celery: Celery, settings: Settings) -> None:
    """Jobs no worker would hear of otherwise: running ones whose worker stopped renewing the lease go back
    to the queue (or fail after MAX_ATTEMPTS), and queued ones whose message was never sent (their API
    process died between the row and the message, or the broker was away) are sent. Every API process and
    worker runs this; the row locks make each job go to one of them (Repository.send_unsent)."""
    again, failed = store.requeue_stale(settings.job_lease_seconds, MAX_ATTEMPTS, DEAD_WORKER_REASON)
    for job_id in failed:
        log.warning("job %s lost its worker twice; failed", job_id)
    for job_id in again:
        log.warning("job %s lost its worker; queued again", job_id)
        send_job(celery, job_id)
        store.mark_sent(job_id)
    for job_id in store.send_unsent(settings.queue_sweep_seconds, partial(send_job, celery)):
        log.warning("job %s was queued without its message (its API process died, or the broker was away); "
                    "sent it", job_id)


class QueueRunner:
    """The API side of the queue: submit, cancel, and the sweep for jobs no worker would hear of."""

    def __init__(self, settings: Settings, store: Store):
        self.settings = settings
        self.store = store
        self.celery = make_celery(settings)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> None:
        """Send jobs left queued (Redis lost its messages, say: sending one twice is harmless), then sweep."""
        for row in self.store.jobs_with_status(("queued",)):
            self.submit(row["id"])
        self._thread = threading.Thread(target=self._watch, name="queue-sweep", daemon=True)
        self._thread.start()

    def submit(self, job_id: str) -> None:
        """Publish the job's message. The row is already written: when the broker is away the job is not
        lost, a sweep sends it later (Repository.send_unsent), so the request still succeeds."""
        try:
            send_job(self.celery, job_id)
        except Exception:
            log.warning("could not send job %s to the queue; a sweep sends it later", job_id, exc_info=True)
            return
        self.store.mark_sent(job_id)

    def cancel(self, job_id: str) -> None:
        """The row already says cancelled: drop the queued message; a running job stops at its next report
        (or its worker kills it after the grace time: watch_jobs)."""
        try:
            self.celery.control.revoke(job_id)
        except Exception:  # the row decides; revoke only saves a worker the look at it
            log.warning("could not revoke job %s", job_id, exc_info=True)

    def reap(self) -> None:
        sweep_queue(self.store, self.celery, self.settings)

    def _watch(self) -> None:
        while not self._stop.wait(min(self.settings.queue_sweep_seconds, self.settings.job_lease_seconds / 2)):
            try:
                self.reap()
            except Exception:  # the database or broker is away for a moment: look again next time
                log.warning("queue sweep failed", exc_info=True)

    def busy_workers(self) -> int:
        return self.store.count_running()

    def shutdown(self) -> None:
        """Stop watching; jobs keep running on the workers (they are not this process's)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
        self.celery.pool.force_close_all()


def worker_answers(timeout: float = 2.0) -> bool:
    """Whether a `locomotion worker` on this host answers a ping through the broker (its health check)."""
    settings = Settings.from_env()
    if not settings.broker_url:
        return False
    replies = make_celery(settings).control.ping(timeout=timeout) or []
    mine = f"locomotion@{socket.gethostname()}."
    return any(name.startswith(mine) for reply in replies for name in reply)


def run_worker(concurrency: int | None = None, loglevel: str = "INFO") -> None:
    """`locomotion worker`: a Celery worker for this installation's queue (settings from LOCOMOTION_*)."""
    settings = Settings.from_env()
    if not settings.broker_url:
        raise SystemExit("locomotion worker: set LOCOMOTION_BROKER_URL (redis://... or amqp://...) and "
                         "LOCOMOTION_DATABASE_URL (postgresql://...) to the API's values")
    if not settings.shared:
        raise SystemExit("locomotion worker: LOCOMOTION_DATABASE_URL must name a shared database "
                         "(postgresql://...), not the embedded SQLite")
    if one_thread_per_process():
        # numpy (imported by now) sized its BLAS threads to every core, and the pool processes fork from
        # this one: start again with one thread per process (the same process id, the same arguments).
        os.execv(sys.executable, [sys.executable, *sys.orig_argv[1:]])
    store = Store(settings)
    store.initialise()  # the schema is current before the first job (migrations are idempotent)
    store.close()       # the pool processes fork from this one: they open their own connections
    app = make_celery(settings)
    if settings.job_memory_limit_mb:
        # A pool process that stays a whole job's memory budget above its starting size after a job
        # (the pool processes fork from this one) is replaced by billiard after its result is out.
        app.conf.worker_max_memory_per_child = process.resident_kb() + settings.job_memory_limit_mb * 1024
    # prefork: each job in a pool process (its memory limit and a kill stay with it); the worker
    # process itself stays small and keeps talking to the broker.
    app.worker_main(["worker", f"--concurrency={concurrency or settings.workers}", "--pool=prefork",
                     f"--loglevel={loglevel}", f"--hostname=locomotion@{socket.gethostname()}.{os.getpid()}",
                     "--without-gossip", "--without-mingle", "-Q", settings.queue_name])
