"""Upload analysis off the event loop: parsing and analysing a clip runs in its own worker
processes (not the API process, whose event loop must keep answering reads), behind a bounded
queue. Past the queue the answer is 503 with Retry-After; an upload worker that dies is replaced
and the uploads it had are answered 503 too (they can be sent again)."""
from __future__ import annotations

import asyncio
import logging
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool

from .config import Settings
from .http.problems import ApiError
from .jobs.process import address_space_limit, init_worker, warm_up
from .library import BvhLimits, analysed_clip

log = logging.getLogger("locomotion_service.uploads")
UPLOAD_NICE = 2  # below the API process, above the job workers: uploads answer before jobs finish
RETRY_AFTER = "2"


def analyse_upload(data: bytes, name: str, roles: dict | None, stances: list[dict] | None, limits: BvhLimits,
                   memory_limit_mb: int) -> tuple:
    """Parse and analyse an uploaded clip (in an upload worker process): ("ok", info, analysis, the packed
    Analysis the clip's jobs read), or ("error", problem slug, detail, line) for the API process to answer."""
    try:
        with address_space_limit(memory_limit_mb):
            info, analysis, packed = analysed_clip(data, name, roles, stances, limits)
        return ("ok", info, analysis, packed)
    except ApiError as error:
        return ("error", error.slug, error.detail, error.extra.get("line"))
    except MemoryError:
        return ("error", "analysis-failed", f"{name}: the clip needs more memory to analyse than the limit "
                f"({memory_limit_mb} MB)", None)


class UploadAnalyser:
    """`await describe(...)` gives a clip's (info, analysis, packed Analysis) or raises the ApiError the
    upload answers."""

    def __init__(self, settings: Settings, limits: BvhLimits):
        self.settings = settings
        self.limits = limits
        self._pool: ProcessPoolExecutor | None = None
        self._pending = 0  # uploads analysing or waiting; only touched on the event loop

    def _new_pool(self) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(max_workers=max(1, self.settings.upload_workers),
                                   mp_context=multiprocessing.get_context("spawn"),
                                   initializer=init_worker, initargs=(os.getpid(), UPLOAD_NICE))

    async def start(self) -> None:
        """Start the upload workers and wait until they have imported the pipeline (the first upload
        then costs what any other does)."""
        self._pool = self._new_pool()
        await asyncio.gather(*(asyncio.wrap_future(self._pool.submit(warm_up))
                               for _ in range(max(1, self.settings.upload_workers))))

    @property
    def pending(self) -> int:
        return self._pending

    def check_room(self) -> None:
        """Raise the 503 an upload gets when the queue is full (or the workers are not there)."""
        if self._pool is None:
            raise ApiError("service-busy", "the server is starting or stopping; send the upload again",
                           headers={"Retry-After": RETRY_AFTER})
        if self._pending >= self.settings.upload_queue:
            raise ApiError("service-busy", f"{self._pending} uploads are being analysed or waiting (the limit is "
                           f"{self.settings.upload_queue}); send it again in a moment",
                           headers={"Retry-After": RETRY_AFTER})

    async def describe(self, data: bytes, name: str, roles: dict | None,
                       stances: list[dict] | None = None) -> tuple[dict, dict, bytes]:
        self.check_room()
        self._pending += 1
        pool = self._pool
        try:
            future = pool.submit(analyse_upload, data, name, roles, stances, self.limits,
                                 self.settings.upload_memory_limit_mb)
            outcome = await asyncio.wrap_future(future)
        except BrokenProcessPool:
            if self._pool is pool:
                log.warning("an upload worker died; starting new ones")
                self._pool = self._new_pool()
                pool.shutdown(wait=False)
            raise ApiError("service-busy", "the process analysing the upload stopped; send it again",
                           headers={"Retry-After": RETRY_AFTER}) from None
        except asyncio.CancelledError:
            # The server is stopping (uvicorn cancels requests past its graceful timeout): answer
            # 503 rather than the 500 a cancelled request would get.
            future.cancel()
            raise ApiError("service-busy", "the server is stopping; send the upload again",
                           headers={"Retry-After": RETRY_AFTER}) from None
        finally:
            self._pending -= 1
        if outcome[0] == "error":
            _, slug, detail, line = outcome
            raise ApiError(slug, detail, line=line) if slug == "invalid-bvh" else ApiError(slug, detail)
        return outcome[1], outcome[2], outcome[3]

    def shutdown(self) -> None:
        """Stop the upload workers now (an analysis in flight is abandoned; its request is gone)."""
        pool, self._pool = self._pool, None
        if pool is None:
            return
        processes = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for process in processes:
            if process.is_alive():
                process.kill()
        for process in processes:
            process.join(timeout=5)
