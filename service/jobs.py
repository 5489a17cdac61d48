"""The job runner of the API process: a process pool sized to the cores, off the event loop.

Workers write their own progress and final status (service.worker); this side submits,
cancels, notices dead workers (a broken pool is replaced and its queued jobs resubmitted)
and, at start-up, settles jobs a previous server process left behind.
"""
from __future__ import annotations

import logging
import multiprocessing
import os
import threading
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict
from functools import partial

from locomotion.bvh import BvhLimits

from . import worker
from .config import Settings
from .store import Store

log = logging.getLogger("service.jobs")

RESTART_REASON = "the server stopped while the job was running (restart or crash); submit it again"
DEAD_WORKER_REASON = "the worker process running the job died (killed, or out of memory)"


def bvh_limits(settings: Settings) -> BvhLimits:
    return BvhLimits(max_joints=settings.max_joints, max_depth=settings.max_depth,
                     max_frames=settings.max_frames, max_bytes=settings.max_upload_bytes)


class JobRunner:
    """Submits job ids to worker processes; the job rows in the store are the truth."""

    def __init__(self, settings: Settings, store: Store):
        self.settings = settings
        self.store = store
        self._lock = threading.Lock()
        self._pool: ProcessPoolExecutor | None = None
        self._futures: dict[str, Future] = {}
        self._limits = asdict(bvh_limits(settings))
        self._closed = False

    def _new_pool(self) -> ProcessPoolExecutor:
        # spawn: forking a process that runs threads (uvicorn, the thread pool) is not safe.
        return ProcessPoolExecutor(max_workers=self.settings.workers,
                                   mp_context=multiprocessing.get_context("spawn"),
                                   initializer=worker.init_worker,
                                   initargs=(os.getpid(), self.settings.worker_nice))

    def start(self) -> None:
        """Create the pool and settle what a previous process left: running -> failed, queued -> run."""
        with self._lock:
            self._pool = self._new_pool()
            for _ in range(self.settings.workers):  # start the workers now, in the background
                self._pool.submit(worker.warm_up)
        for row in self.store.jobs_with_status(("running",)):
            self.store.finish_job(row["id"], "failed", RESTART_REASON, from_statuses=("running",))
        for row in self.store.jobs_with_status(("queued",)):
            self.submit(row["id"])

    def submit(self, job_id: str) -> None:
        with self._lock:
            if self._closed or self._pool is None:
                return
            pool = self._pool
            try:
                future = pool.submit(worker.run_job, str(self.store.db_path), str(self.store.sessions_dir),
                                     job_id, self._limits)
            except BrokenProcessPool:
                self._pool = pool = self._new_pool()
                future = pool.submit(worker.run_job, str(self.store.db_path), str(self.store.sessions_dir),
                                     job_id, self._limits)
            self._futures[job_id] = future
        future.add_done_callback(partial(self._done, job_id, pool))

    def _done(self, job_id: str, pool: ProcessPoolExecutor, future: Future) -> None:
        with self._lock:
            if self._futures.get(job_id) is future:
                del self._futures[job_id]
        if future.cancelled() or self._closed:
            return
        error = future.exception()
        if error is None:
            return
        if isinstance(error, BrokenProcessPool):
            with self._lock:
                if self._pool is pool and not self._closed:
                    log.warning("a job worker process died; starting a new pool")
                    self._pool = self._new_pool()
            row = self.store.get_job_any(job_id)
            if row is not None and row["status"] == "queued":
                self.submit(job_id)  # it never started: run it in the new pool
            else:
                self.store.finish_job(job_id, "failed", DEAD_WORKER_REASON, from_statuses=("running",))
            return
        log.error("job %s failed outside the pipeline: %r", job_id, error)
        self.store.finish_job(job_id, "failed", f"the job could not run ({type(error).__name__}); "
                              "the error is in the server log")

    def cancel(self, job_id: str) -> None:
        """Stop a job whose row was already set to cancelled: drop it if queued (a running one
        stops at its next progress report; its result is discarded either way)."""
        with self._lock:
            future = self._futures.get(job_id)
        if future is not None:
            future.cancel()

    def busy_workers(self) -> int:
        with self._lock:
            return sum(1 for f in self._futures.values() if f.running())

    def shutdown(self) -> None:
        """Stop taking jobs; jobs in flight are marked failed (a restart would say the same)."""
        with self._lock:
            self._closed = True
            pool, self._pool = self._pool, None
            futures = list(self._futures.items())
        for job_id, _ in futures:
            self.store.finish_job(job_id, "failed", RESTART_REASON, from_statuses=("running",))
        if pool is None:
            return
        processes = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for process in processes:  # a running job would otherwise hold the shutdown up
            if process.is_alive():
                process.terminate()
        for process in processes:
            process.join(timeout=5)
        pool.shutdown(wait=True)  # joins the pool's manager thread, which frees its queues
