"""The clean-up of a running server: at start, files a killed server left without their row; then every
LOCOMOTION_CLEANUP_INTERVAL_SECONDS, expired sessions, bytes no row stands for and folders of sessions
that are gone."""
from __future__ import annotations

import asyncio
import logging
import shutil

from starlette.concurrency import run_in_threadpool

from .deps import Context

log = logging.getLogger("locomotion_service")


def remove_orphan_files(ctx: Context) -> None:
    """Start-up recovery: files a killed server wrote without their row (nothing is in flight yet)."""
    orphans = ctx.store.orphan_files()
    for path in orphans:
        path.unlink(missing_ok=True)
    if orphans:
        log.info("removed %d files with no row left by an earlier server process", len(orphans))


def cleanup(ctx: Context) -> None:
    """Delete expired sessions (cancelling their jobs), bytes no row stands for, and this machine's
    folders of sessions that are gone. With several API processes one of them sweeps the shared rows
    and bytes at a time (the others skip that round); each sweeps its own machine's folders."""
    store, settings = ctx.store, ctx.settings
    with store.installation_lock("sweep") as ours:
        if ours:
            for session_id in store.expired_sessions():
                for job_id in store.delete_session(session_id):
                    ctx.runner.cancel(job_id)
                log.info("session %s expired and was deleted", session_id)
            orphans = store.orphan_blobs(settings.orphan_min_age_seconds)
            for key in orphans:
                store.blobs.delete(key)
            if orphans:
                log.info("removed %d stored files no row stands for (failed uploads, results of jobs that "
                         "did not succeed, killed writes)", len(orphans))
    for folder in store.orphan_session_dirs(min(60.0, settings.orphan_min_age_seconds)):
        shutil.rmtree(folder, ignore_errors=True)


async def cleanup_loop(ctx: Context) -> None:
    while True:
        await asyncio.sleep(ctx.settings.cleanup_interval_seconds)
        try:
            await run_in_threadpool(cleanup, ctx)
        except Exception:  # keep cleaning on the next round
            log.exception("session clean-up failed")
