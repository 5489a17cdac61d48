"""Files the service derives from a clip or a job (plots, BVH in another layout), made once and kept.

Plots are made in a small process pool of their own (never on the event loop, and not in the job
pool, so a long transfer does not hold up a plot); a BVH layout conversion (parse and write, some
15 ms for a 200-frame clip) runs in the thread pool, which starts no process. Files are written under
`sessions/<sid>/derived/<id>/` and served from there afterwards. Two requests for the same missing
file share one render.
"""
from __future__ import annotations

import asyncio
import hashlib
import json
import multiprocessing
import os
import shutil
import threading
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict
from pathlib import Path
from typing import Callable

from starlette.concurrency import run_in_threadpool

from . import derived_worker
from .config import Settings
from .library import bvh_limits
from .http.problems import ApiError
from .jobs.process import init_worker
from .storage.store import Store


def etag_matches(header: str | None, etag: str) -> bool:
    """Whether an If-None-Match header names `etag` (weak comparison, as RFC 9110 wants for GET)."""
    if not header:
        return False
    if header.strip() == "*":
        return True
    wanted = etag.removeprefix("W/")
    return any(tag.strip().removeprefix("W/") == wanted for tag in header.split(","))


def version_of(*parts) -> str:
    """A short stable hash of what a derived file depends on (part of its name and its ETag)."""
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()[:16]


class DerivedFiles:
    """The render pool and the cache folder of derived files."""

    def __init__(self, settings: Settings, store: Store, workers: int = 1):
        self.settings = settings
        self.store = store
        self.workers = workers
        self.limits = asdict(bvh_limits(settings))
        self._pool: ProcessPoolExecutor | None = None
        self._lock = threading.Lock()
        self._pending: dict[Path, asyncio.Future] = {}
        self._closed = False

    def folder(self, session_id: str, owner_id: str) -> Path:
        return self.store.session_dir(session_id) / "derived" / owner_id

    def forget(self, session_id: str, owner_id: str) -> None:
        """Drop what was derived from a deleted clip."""
        shutil.rmtree(self.folder(session_id, owner_id), ignore_errors=True)

    @staticmethod
    def trim(folder: Path, prefix: str, keep: int) -> None:
        """Keep the `keep` newest files whose names start with `prefix` (sizes and versions of one plot):
        a client asking for every size cannot fill the disk."""
        try:
            files = sorted((p for p in folder.iterdir() if p.name.startswith(prefix)),
                           key=lambda p: p.stat().st_mtime, reverse=True)
        except FileNotFoundError:  # the clip was deleted meanwhile
            return
        for stale in files[keep:]:
            stale.unlink(missing_ok=True)

    def _executor(self) -> ProcessPoolExecutor:
        with self._lock:
            if self._closed:
                raise ApiError("internal-error", "the server is shutting down", status=503)
            if self._pool is None:  # started on first use: most servers never draw a plot
                self._pool = ProcessPoolExecutor(max_workers=self.workers,
                                                 mp_context=multiprocessing.get_context("spawn"),
                                                 initializer=init_worker,
                                                 initargs=(os.getpid(), self.settings.worker_nice))
            return self._pool

    async def make(self, target: Path, function: Callable[..., str | None], *args,
                   problem: str = "plot-unavailable", in_thread: bool = False) -> Path:
        """`target`, rendering it first with function(*args, str(target), limits) when it is missing.

        A returned message is a user-facing reason the file cannot be made: a 422 `problem`.
        """
        if target.is_file():
            return target
        pending = self._pending.get(target)
        if pending is None:
            job = (run_in_threadpool(function, *args, str(target), self.limits) if in_thread
                   else self._render(target, function, args))
            pending = asyncio.ensure_future(job)
            self._pending[target] = pending
            pending.add_done_callback(lambda _: self._pending.pop(target, None))
        message = await asyncio.shield(pending)
        if message is not None:
            raise ApiError(problem, message)
        return target

    async def _render(self, target: Path, function: Callable[..., str | None], args: tuple) -> str | None:
        for attempt in (1, 2):
            pool = self._executor()
            try:
                return await asyncio.wrap_future(pool.submit(function, *args, str(target), self.limits))
            except BrokenProcessPool:  # the render process died (killed, out of memory): one fresh try
                with self._lock:
                    if self._pool is pool:
                        self._pool = None
                if attempt == 2:
                    raise ApiError("internal-error", "the render process died while making this file") from None
        return None

    async def bvh_in_layout(self, source: Path, session_id: str, owner_id: str, name: str, layout: str) -> Path:
        """The BVH file `source` in `layout`: itself for "source", else a converted copy made once."""
        if layout == "source":
            return source
        if not source.is_file():
            raise ApiError("not-found", f"the BVH file of {name} is missing from the data directory")
        target = self.folder(session_id, owner_id) / f"{layout}.bvh"
        return await self.make(target, derived_worker.convert_layout, str(source), name, layout,
                               problem="invalid-bvh", in_thread=True)

    def shutdown(self) -> None:
        with self._lock:
            self._closed = True
            pool, self._pool = self._pool, None
        if pool is not None:
            pool.shutdown(wait=True, cancel_futures=True)
