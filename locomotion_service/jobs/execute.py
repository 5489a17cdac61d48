"""Code that runs a job, inside a job worker process (the pool's or a Celery pool process).

A worker owns its job row while it runs: it marks it running, records progress,
and writes the result and the final status itself, so the API process only has to
notice workers that die. Every status change is conditional on the status the
worker expects, so a cancel (or a restart marking the job failed) always wins.
"""
from __future__ import annotations

import contextlib
import json
import logging
import os
import socket
import threading
import time
import warnings

from ..config import Settings
from ..library import (BvhLayoutWarning, BvhLimits, jsonable, load_clip, motion_of, pipeline, stored_analysis,
                       user_errors, write_bvh)
from ..storage.store import BlobMissing, Store
from .process import address_space_limit, init_worker, memory_limit_message, warm_up

log = logging.getLogger("locomotion_service.worker")
PROGRESS_INTERVAL = 0.1  # seconds between progress writes (and cancel checks) when nothing changes much


class JobCancelled(Exception):
    """Raised from the progress callback once the job's row says it was cancelled."""


class ClipMissing(Exception):
    """A clip the job names was deleted between the job's creation and its start."""


class Progress:
    """The `progress(fraction, message="")` callable handed to pipeline functions.

    Writes to the job row are spaced out (a pipeline may report every frame); each write
    also tells whether the job was cancelled, and then raises JobCancelled.
    """

    def __init__(self, store: Store, job_id: str, attempt: int, interval: float = PROGRESS_INTERVAL):
        self.store, self.job_id, self.attempt, self.interval = store, job_id, attempt, interval
        self.fraction = 0.0
        self._written = (-1.0, "")
        self._last_write = float("-inf")

    def __call__(self, fraction: float, message: str = "") -> None:
        try:
            value = float(fraction)
        except (TypeError, ValueError):
            value = self.fraction
        if value == value:  # NaN never moves progress
            self.fraction = min(max(value, self.fraction), 1.0)
        message = str(message)[:200]
        now = time.monotonic()
        since = now - self._last_write
        changed = message != self._written[1] or self.fraction - self._written[0] >= 0.05
        if since < self.interval and not (changed and since >= 0.005):
            return
        self._last_write = now
        self._written = (self.fraction, message)
        if not self.store.record_progress(self.job_id, self.attempt, self.fraction, message):
            raise JobCancelled()


class Heartbeat:
    """Renews the attempt's lease on its job row from a thread while the job computes (a pipeline
    may go a while between progress reports); another worker takes a job whose lease ran out."""

    def __init__(self, store: Store, job_id: str, attempt: int, lease_seconds: float):
        self.store, self.job_id, self.attempt = store, job_id, attempt
        self.interval = max(lease_seconds / 4.0, 0.05)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._beat, name=f"heartbeat-{job_id}", daemon=True)

    def _beat(self) -> None:
        while not self._stop.wait(self.interval):
            try:
                if not self.store.heartbeat(self.job_id, self.attempt):
                    return  # cancelled or taken over: the next progress report stops the job
            except Exception:  # the database is away for a moment: beat again next time
                log.warning("heartbeat of job %s failed", self.job_id, exc_info=True)

    def __enter__(self) -> "Heartbeat":
        self._thread.start()
        return self

    def __exit__(self, *_) -> None:
        self._stop.set()
        self._thread.join(timeout=5)


def _load_clip(store: Store, session_id: str, clip_id: str, limits: BvhLimits):
    row = store.get_clip(session_id, clip_id)
    try:
        data = None if row is None else store.blobs.get(store.clip_key(session_id, clip_id))
    except BlobMissing:
        data = None
    if data is None:
        raise ClipMissing(f"clip {clip_id} was deleted before the job could read it")
    roles = json.loads(row["roles"]) if row["roles"] else None
    stances = json.loads(row["stances"]) if row["stances"] else None
    try:
        stored = stored_analysis(store.blobs.get(store.analysis_key(session_id, clip_id)), roles, stances)
    except BlobMissing:   # a clip kept before analyses were stored, or an example clip
        stored = None
    return stored if stored is not None else load_clip(data, limits, row["name"], roles, stances)


def _execute(store: Store, session_id: str, kind: str, params: dict, progress: Progress, limits: BvhLimits):
    module = pipeline()

    def clip(clip_id: str):
        return _load_clip(store, session_id, clip_id, limits)

    params = params["run"]
    options = dict(params.get("options") or {})
    source = clip(params["input"])
    # Every clip (input and timing sources) carries its rig roles and hand-set key times in `meta`,
    # which the library's analysis honours.
    if kind == "cycle":
        return module.run_cycle(source, options, progress)
    if kind == "transfer":
        timing = [(clip(entry["clip"]), float(entry["weight"])) for entry in params["timing"]]
        return module.run_transfer(source, timing, options, progress)
    if kind == "synthesize":   # path synthesis takes the clips' Motions
        timing_clips = {clip_id: motion_of(clip(clip_id)) for clip_id in params["timing_clips"]}
        return module.run_synthesize(motion_of(source), params["path"], params["schedule"], timing_clips, options,
                                     progress)
    raise ValueError(f"unknown job kind {kind!r}")


def run_job(store: Store, job_id: str, limits: dict, memory_limit_mb: int = 0, worker: str = "",
            time_limit: tuple[type[BaseException], ...] = (), time_limit_reason: str = "") -> str:
    """Run one attempt at a job to its end; returns the final status (also written to the job row),
    "over-memory" when it failed past `memory_limit_mb` (the worker should then be replaced: its heap
    is fragmented), "skipped" when there was nothing to run (cancelled, finished, or running elsewhere).
    An exception of `time_limit` (the queue's soft time limit) fails the job with `time_limit_reason`.

    The result goes under one key per job, written whole (blob `put` is atomic) before the row says
    succeeded, and only the attempt that owns the row may say so: a job run twice leaves one result."""
    attempt = store.claim_job(job_id, worker or f"{socket.gethostname()}:{os.getpid()}",
                              store.settings.job_lease_seconds)
    if attempt is None:
        return "skipped"
    row = store.get_job_any(job_id)
    session_id, kind, params = row["session_id"], row["kind"], json.loads(row["params"])
    progress = Progress(store, job_id, attempt)
    limit = address_space_limit(memory_limit_mb) if memory_limit_mb else contextlib.nullcontext()

    def fail(reason: str) -> None:
        store.finish_job(job_id, "failed", reason, from_statuses=("running",), attempt=attempt)

    try:
        with Heartbeat(store, job_id, attempt, store.settings.job_lease_seconds):
            with limit:
                motion, report = _execute(store, session_id, kind, params, progress, BvhLimits(**limits))
                with warnings.catch_warnings(record=True) as layout_notes:
                    warnings.simplefilter("always", BvhLayoutWarning)
                    text = write_bvh(motion, layout=params["run"].get("layout", "source"))
                del motion
            if layout_notes:  # joints that keep moving position channels in the rotations layout
                report = {**report, "layout_warnings": [str(note.message) for note in layout_notes]}
            # Naturalness warnings (report["quality"]) are what a user should see first: they name what failed.
            quality_warnings = (report.get("quality") or {}).get("warnings") or []
            key = store.result_key(session_id, job_id)
            store.blobs.put(key, text.encode("utf-8"))
            if store.complete_job(job_id, attempt, jsonable(report), "; ".join(quality_warnings)[:1000]):
                return "succeeded"
        # Not ours any more: cancelled (or the session is gone) -> drop the bytes; another attempt owns
        # the job -> leave them, that attempt writes the same key whole before it says succeeded.
        if (store.get_job_any(job_id) or {}).get("status") in (None, "cancelled", "failed"):
            store.blobs.delete(key)
        return "cancelled"
    except JobCancelled:
        return "cancelled"
    except time_limit:
        fail(time_limit_reason)
    except ClipMissing as error:
        fail(str(error))
    except user_errors() as error:
        fail(str(error))
    except MemoryError:
        fail(memory_limit_message(memory_limit_mb) if memory_limit_mb else "the job ran out of memory")
        return "over-memory"
    except Exception as error:  # a bug: log it fully, answer without a traceback
        log.exception("job %s (%s) failed", job_id, kind)
        fail(f"the job failed unexpectedly ({type(error).__name__}); the error is in the server log")
    return "failed"


def serve_jobs(connection, parent_pid: int, nice: int, settings: Settings, limits: dict,
               memory_limit_mb: int) -> None:
    """Main loop of a job worker process: run the job ids the supervisor sends, one at a time,
    and answer each with its final status. Leaves when the pipe closes or after a job went over
    its memory limit (a fresh process then takes this one's place)."""
    init_worker(parent_pid, nice)
    warm_up()
    store = Store(settings, pool_size=1)
    connection.send(("ready",))
    while True:
        try:
            message = connection.recv()
        except (EOFError, OSError):
            return
        if message[0] != "run":
            return
        job_id = message[1]
        try:
            status = run_job(store, job_id, limits, memory_limit_mb)
        except Exception:  # a failure around the job (the store, say): the supervisor settles the row
            log.exception("job %s could not run", job_id)
            status = "crashed"
        connection.send(("done", job_id, status))
        if status in ("over-memory", "crashed"):
            return
