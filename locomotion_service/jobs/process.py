"""The processes that run jobs, uploads and plots: their start (priority, Ctrl-C, leaving with the
server, warm imports) and their memory limits (RLIMIT_AS, giving the heap back, resident size).

Used by the in-process job pool (jobs.pool), the Celery pool processes (jobs.queue), the upload
workers (upload_pool) and the render process (derived).
"""
from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import gc
import os
import resource
import signal
import threading
import time

import numpy as np

from ..library import pipeline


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
    """Import the pipeline in a fresh worker, so the first job does not pay for it, and let OpenBLAS
    allocate its buffers now: under a job's address-space limit it would abort the process instead
    of raising MemoryError."""
    pipeline()
    np.ones((256, 256)) @ np.ones((256, 256))
    np.linalg.svd(np.ones((64, 64)))


def memory_limit_message(megabytes: int) -> str:
    return f"over the memory limit ({megabytes} MB)"


def _statm_bytes(field: int) -> int:
    """A size of this process from /proc/self/statm in bytes (field 0: VmSize, 1: VmRSS)."""
    with open("/proc/self/statm") as statm:
        return int(statm.read().split()[field]) * os.sysconf("SC_PAGE_SIZE")


def _address_space() -> int:
    """This process's virtual memory size in bytes (VmSize), the figure RLIMIT_AS bounds."""
    return _statm_bytes(0)


def resident_kb() -> int:
    """This process's resident set size in KiB (VmRSS); 0 where /proc cannot tell."""
    try:
        return _statm_bytes(1) // 1024
    except (OSError, ValueError, IndexError):
        return 0


def release_heap() -> None:
    """Give the memory a failed allocation left behind back to the system (cycles collected, then
    glibc's free lists trimmed), so the process can take the next job at its normal size."""
    gc.collect()
    name = ctypes.util.find_library("c")
    try:
        ctypes.CDLL(name).malloc_trim(0)
    except (OSError, AttributeError, TypeError):  # not glibc: the collection alone
        pass


@contextlib.contextmanager
def address_space_limit(megabytes: int):
    """Let the block add at most `megabytes` to the process's address space (RLIMIT_AS, soft limit):
    past it allocations fail with MemoryError. The limit is lifted again afterwards."""
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    try:
        wanted = _address_space() + megabytes * 1024 * 1024
    except (OSError, ValueError):  # no /proc: run without the limit rather than not at all
        yield
        return
    if hard != resource.RLIM_INFINITY:
        wanted = min(wanted, hard)
    resource.setrlimit(resource.RLIMIT_AS, (wanted, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


def time_limit_message(seconds: float) -> str:
    return f"over the time limit ({seconds:g} s)"
