"""The job runner of the API process: a supervised pool of worker processes, one job at a time each.

Workers write their own progress and final status (jobs.execute). The supervisor thread here
hands queued job ids to idle workers and watches each one: past the job's wall-time limit, or a
cancelled job that does not reach a progress check within the grace time, it kills that worker
alone and starts a fresh one. A worker that dies fails only its own job: the job goes back to
the queue once, and fails with the reason if its worker dies again. At start-up it settles the
jobs a previous server process left behind.
"""
from __future__ import annotations

import collections
import logging
import multiprocessing
import os
import threading
import time
from dataclasses import asdict, dataclass
from multiprocessing.connection import Connection, wait

from ..config import Settings
from ..library import bvh_limits
from ..storage.store import Store
from . import execute
from .cpus import one_thread_per_process
from .process import time_limit_message

log = logging.getLogger("locomotion_service.jobs")

RESTART_REASON = "the server stopped while the job was running (restart or crash); submit it again"
DEAD_TWICE_REASON = ("the worker process running the job died twice (killed, or out of memory); "
                     "the job was run again once and not a third time")
TICK = 0.05  # seconds between the supervisor's checks of deadlines and cancels


@dataclass
class Slot:
    """One worker process and the job it runs (None while idle)."""

    process: multiprocessing.Process
    connection: Connection
    ready: bool = False
    job_id: str | None = None
    deadline: float = 0.0
    kill_at: float | None = None  # set by a cancel: the job must be gone by then


class JobRunner:
    """Submits job ids to worker processes; the job rows in the store are the truth."""

    def __init__(self, settings: Settings, store: Store):
        self.settings = settings
        self.store = store
        self._lock = threading.Lock()
        self._queue: collections.deque[str] = collections.deque()
        self._slots: list[Slot] = []
        self._deaths: dict[str, int] = {}  # job id -> how many of its workers died
        self._limits = asdict(bvh_limits(settings))
        self._context = multiprocessing.get_context("spawn")  # forking a threaded process is not safe
        self._wake_read, self._wake_write = self._context.Pipe(duplex=False)
        self._thread: threading.Thread | None = None
        self._closed = False

    # --- the API side -----------------------------------------------------------------------
    def start(self) -> None:
        """Start the workers and the supervisor; settle what a previous process left: running -> failed,
        queued -> run."""
        one_thread_per_process()  # the worker processes are spawned: they import numpy with it
        for row in self.store.jobs_with_status(("running",)):
            self.store.finish_job(row["id"], "failed", RESTART_REASON, from_statuses=("running",))
        with self._lock:
            self._slots = [self._new_slot() for _ in range(self.settings.workers)]
            self._queue.extend(row["id"] for row in self.store.jobs_with_status(("queued",)))
        self._thread = threading.Thread(target=self._supervise, name="job-supervisor", daemon=True)
        self._thread.start()

    def submit(self, job_id: str) -> None:
        with self._lock:
            if self._closed:
                return
            self._queue.append(job_id)
        self._wake()

    def cancel(self, job_id: str) -> None:
        """Stop a job whose row was already set to cancelled: drop it if queued; a running one stops at
        its next progress check, or its worker is killed after the grace time."""
        with self._lock:
            if job_id in self._queue:
                self._queue.remove(job_id)
            for slot in self._slots:
                if slot.job_id == job_id and slot.kill_at is None:
                    slot.kill_at = time.monotonic() + self.settings.cancel_grace_seconds
        self._wake()

    def busy_workers(self) -> int:
        with self._lock:
            return sum(1 for slot in self._slots if slot.job_id is not None)

    def shutdown(self) -> None:
        """Stop taking jobs and stop the workers now; jobs that were running are marked failed (a restart
        would say the same), queued ones stay queued for the next start."""
        with self._lock:
            self._closed = True
            slots, self._slots = self._slots, []
        self._wake()
        if self._thread is not None:
            self._thread.join(timeout=5)
        for slot in slots:
            if slot.job_id is not None:
                self.store.finish_job(slot.job_id, "failed", RESTART_REASON, from_statuses=("running",))
            self._stop(slot)

    # --- the supervisor thread --------------------------------------------------------------
    def _wake(self) -> None:
        try:
            self._wake_write.send_bytes(b"!")
        except OSError:
            pass

    def _new_slot(self) -> Slot:
        ours, theirs = self._context.Pipe()
        process = self._context.Process(
            target=execute.serve_jobs, name="locomotion-job-worker", daemon=True,
            args=(theirs, os.getpid(), self.settings.worker_nice, self.settings, self._limits,
                  self.settings.job_memory_limit_mb))
        process.start()
        theirs.close()
        return Slot(process, ours)

    @staticmethod
    def _stop(slot: Slot) -> None:
        """Kill a worker and wait for it (a job in it is gone; its row is settled by the caller)."""
        if slot.process.is_alive():
            slot.process.kill()
        slot.process.join(timeout=5)
        slot.connection.close()

    def _supervise(self) -> None:
        while True:
            with self._lock:
                if self._closed:
                    return
                waitables = [self._wake_read] + [s.connection for s in self._slots] + \
                            [s.process.sentinel for s in self._slots]
            try:
                ready = wait(waitables, timeout=TICK)
            except OSError:
                ready = []
            if self._wake_read in ready:
                while self._wake_read.poll():
                    self._wake_read.recv_bytes()
            try:
                self._step()
            except Exception:  # keep supervising: one bad step must not stop every job
                log.exception("job supervisor step failed")

    def _step(self) -> None:
        now = time.monotonic()
        with self._lock:
            if self._closed:
                return
            for index, slot in enumerate(self._slots):
                self._read_messages(slot)
                if not slot.process.is_alive():
                    self._slots[index] = self._replace(slot, died=True)
                elif slot.job_id is not None and now >= slot.deadline:
                    log.warning("job %s is over its time limit; killing its worker", slot.job_id)
                    self.store.finish_job(slot.job_id, "failed", time_limit_message(
                        self.settings.job_time_limit_seconds), from_statuses=("running", "queued"))
                    self._kill(index, slot)
                elif slot.kill_at is not None and now >= slot.kill_at:
                    log.info("cancelled job %s did not stop in time; killing its worker", slot.job_id)
                    self._kill(index, slot)
            for slot in self._slots:
                if slot.ready and slot.job_id is None and self._queue:
                    job_id = self._queue.popleft()
                    try:
                        slot.connection.send(("run", job_id))
                    except OSError:  # it died meanwhile: the next step replaces it
                        self._queue.appendleft(job_id)
                        continue
                    slot.job_id, slot.kill_at = job_id, None
                    slot.deadline = now + self.settings.job_time_limit_seconds
                    log.info("job %s runs in worker process %s", job_id, slot.process.pid)

    def _kill(self, index: int, slot: Slot) -> None:
        """Replace the worker of a job whose row is already final, and remove what its result write left."""
        job_id = slot.job_id
        self._deaths.pop(job_id, None)
        self._slots[index] = self._replace(slot, died=False)
        self._discard(job_id)

    def _discard(self, job_id: str) -> None:
        """After a kill: what the job's result write left (the row is final, so it has no result)."""
        row = self.store.get_job_any(job_id)
        if row is not None and row["status"] != "succeeded":
            self.store.discard_result(row["session_id"], job_id)

    def _read_messages(self, slot: Slot) -> None:
        try:
            while slot.connection.poll():
                message = slot.connection.recv()
                if message[0] == "ready":
                    slot.ready = True
                elif message[0] == "done" and message[1] == slot.job_id:
                    if message[2] == "crashed":
                        self.store.finish_job(slot.job_id, "failed", "the job could not run; the error is in "
                                              "the server log", from_statuses=("running",))
                    self._deaths.pop(slot.job_id, None)
                    slot.job_id, slot.kill_at = None, None
        except (EOFError, OSError):
            pass  # the process is gone: is_alive() says so next

    def _replace(self, slot: Slot, died: bool) -> Slot:
        """A fresh worker in place of `slot`; the job it ran (if any) is re-queued once when it died."""
        job_id = slot.job_id
        self._stop(slot)
        if died and job_id is not None:
            deaths = self._deaths.get(job_id, 0) + 1
            self._deaths[job_id] = deaths
            log.warning("the worker running job %s died (exit code %s)", job_id, slot.process.exitcode)
            if deaths >= 2:
                self.store.finish_job(job_id, "failed", DEAD_TWICE_REASON, from_statuses=("running", "queued"))
                self._deaths.pop(job_id, None)
            elif self.store.requeue(job_id, from_statuses=("running", "queued")):
                self._queue.appendleft(job_id)  # (still queued: the worker died before it started the job)
        elif died:
            log.warning("an idle job worker died (exit code %s); starting another", slot.process.exitcode)
        return self._new_slot()
