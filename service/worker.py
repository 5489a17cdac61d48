"""Code that runs inside the job worker processes.

A worker owns its job row while it runs: it marks it running, records progress,
and writes the result and the final status itself, so the API process only has to
notice workers that die. Every status change is conditional on the status the
worker expects, so a cancel (or a restart marking the job failed) always wins.
"""
from __future__ import annotations

import json
import logging
import os
import signal
import threading
import time
import warnings
from pathlib import Path

from locomotion.bvh import BvhLayoutWarning, BvhLimits, read_bvh, write_bvh
from locomotion.skeleton import Motion

from .analysis import jsonable, pipeline, user_errors, with_clip_meta
from .store import Store

log = logging.getLogger("service.worker")
PROGRESS_INTERVAL = 0.1  # seconds between progress writes (and cancel checks) when nothing changes much


class JobCancelled(Exception):
    """Raised from the progress callback once the job's row says it was cancelled."""


class ClipMissing(Exception):
    """A clip the job names was deleted between the job's creation and its start."""


def init_worker(parent_pid: int, nice: int) -> None:
    """Pool initializer: lower priority, ignore Ctrl-C, exit when the server process is gone."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if nice:
        try:
            os.nice(nice)
        except OSError:
            pass

    def watch_parent() -> None:
        # After a kill -9 of the server nobody would stop us: leave instead of computing for nobody.
        while True:
            if os.getppid() != parent_pid:
                os._exit(0)
            time.sleep(0.5)

    threading.Thread(target=watch_parent, name="parent-watch", daemon=True).start()


def warm_up() -> None:
    """Import the pipeline in a fresh worker, so the first job does not pay for it."""
    pipeline()


class Progress:
    """The `progress(fraction, message="")` callable handed to pipeline functions.

    Writes to the job row are spaced out (a pipeline may report every frame); each write
    also tells whether the job was cancelled, and then raises JobCancelled.
    """

    def __init__(self, store: Store, job_id: str, interval: float = PROGRESS_INTERVAL):
        self.store, self.job_id, self.interval = store, job_id, interval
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
        updated = self.store.db.execute(
            "UPDATE jobs SET progress = ?, message = ? WHERE id = ? AND status = 'running'",
            (self.fraction, message, self.job_id)).rowcount
        if not updated:
            raise JobCancelled()


def _load_clip(store: Store, session_id: str, clip_id: str, limits: BvhLimits):
    row = store.get_clip(session_id, clip_id)
    path = store.clip_path(session_id, clip_id)
    if row is None or not path.is_file():
        raise ClipMissing(f"clip {clip_id} was deleted before the job could read it")
    motion = read_bvh(path, limits)
    motion = Motion(motion.skeleton, motion.frame_time, motion.channels, name=row["name"])
    roles = json.loads(row["roles"]) if row["roles"] else None
    stances = json.loads(row["stances"]) if row["stances"] else None
    return with_clip_meta(motion, roles, stances)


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
    if kind == "synthesize":
        timing_clips = {clip_id: clip(clip_id) for clip_id in params["timing_clips"]}
        return module.run_synthesize(source, params["path"], params["schedule"], timing_clips, options, progress)
    raise ValueError(f"unknown job kind {kind!r}")


def run_job(db_path: str, sessions_dir: str, job_id: str, limits: dict) -> str:
    """Run one job to its end; returns the final status (also written to the job row)."""
    store = Store(Path(db_path), Path(sessions_dir))
    db = store.db
    started = db.execute("UPDATE jobs SET status = 'running', started_at = ?, progress = 0 "
                         "WHERE id = ? AND status = 'queued'", (time.time(), job_id)).rowcount
    if not started:
        return "skipped"  # cancelled (or gone) before a worker picked it up
    row = store.get_job_any(job_id)
    session_id, kind, params = row["session_id"], row["kind"], json.loads(row["params"])
    progress = Progress(store, job_id)
    try:
        motion, report = _execute(store, session_id, kind, params, progress, BvhLimits(**limits))
        with warnings.catch_warnings(record=True) as layout_notes:
            warnings.simplefilter("always", BvhLayoutWarning)
            text = write_bvh(motion, layout=params["run"].get("layout", "source"))
        if layout_notes:  # joints that keep moving position channels in the rotations layout
            report = {**report, "layout_warnings": [str(note.message) for note in layout_notes]}
        result = store.result_path(session_id, job_id)
        store.write_file(result, text.encode("utf-8"))
        # Naturalness warnings (report["quality"]) are what a user should see first: they name what failed.
        quality_warnings = (report.get("quality") or {}).get("warnings") or []
        message = "; ".join(quality_warnings)[:1000]
        done = db.execute(
            "UPDATE jobs SET status = 'succeeded', progress = 1, message = ?, report = ?, finished_at = ? "
            "WHERE id = ? AND status = 'running'",
            (message, json.dumps(jsonable(report)), time.time(), job_id)).rowcount
        if not done:
            result.unlink(missing_ok=True)
            return "cancelled"
        return "succeeded"
    except JobCancelled:
        return "cancelled"
    except ClipMissing as error:
        store.finish_job(job_id, "failed", str(error), from_statuses=("running",))
    except user_errors() as error:
        store.finish_job(job_id, "failed", str(error), from_statuses=("running",))
    except MemoryError:
        store.finish_job(job_id, "failed", "the job ran out of memory", from_statuses=("running",))
    except Exception as error:  # a bug: log it fully, answer without a traceback
        log.exception("job %s (%s) failed", job_id, kind)
        store.finish_job(job_id, "failed", f"the job failed unexpectedly ({type(error).__name__}); "
                         "the error is in the server log", from_statuses=("running",))
    return "failed"
