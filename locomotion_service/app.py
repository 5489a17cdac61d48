"""The FastAPI app: sessions, the clip library, jobs. A thin layer over `locomotion`.

`create_app(settings)` has no side effects; opening the data directory, generating the
example library and starting the job pool happen in the lifespan (server start-up). The routes
are in routes/ (one router per resource), what they share in deps.py.
"""

import asyncio
import contextlib
import fcntl
import logging
from functools import partial

from fastapi import FastAPI
from starlette.concurrency import run_in_threadpool

from . import __version__
from .cleanup import cleanup, cleanup_loop, remove_orphan_files
from .config import Settings
from .deps import Context
from .examples import adopt_examples, ensure_examples
from .http.cors import install_cors
from .http.limits import BodyLimitMiddleware, HeaderLimitMiddleware
from .http.methods import MethodsMiddleware
from .http.problems import install_handlers
from .jobs.cpus import one_thread_per_process
from .library import pipeline
from .routes import clips, health, jobs, pages, plots, sessions
from .routes.openapi import openapi_document

log = logging.getLogger("locomotion_service")


@contextlib.asynccontextmanager
async def lifespan(app: FastAPI):
    """Server start-up and shut-down: the data directory and its lock, the schema, the example library,
    the upload, render and job processes, the clean-up loop."""
    ctx: Context = app.state.context
    settings, store = ctx.settings, ctx.store
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    if not settings.shared:  # SQLite and the in-process pool: one server per data directory
        ctx.lock_file = open(settings.data_dir / "server.lock", "a")
        try:
            fcntl.flock(ctx.lock_file, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise RuntimeError(f"another server is using the data directory {settings.data_dir}") from None
    await run_in_threadpool(store.initialise)
    if not settings.shared:  # with several API processes a file may be one whose row is on its way
        await run_in_threadpool(remove_orphan_files, ctx)
    one_thread_per_process()  # before the upload, render and job processes are spawned
    warming = asyncio.ensure_future(ctx.analyser.start())
    await run_in_threadpool(pipeline)  # import the library now, not in the first upload
    if settings.examples:
        examples = await run_in_threadpool(ensure_examples, settings.example_root, ctx.limits)
        ctx.examples = await run_in_threadpool(adopt_examples, examples, settings.data_dir / "library")
    ctx.runner.start()
    await warming
    await run_in_threadpool(cleanup, ctx)
    task = asyncio.create_task(cleanup_loop(ctx))
    log.info("serving data directory %s (%d job workers, %d example clips)", settings.data_dir,
             settings.workers, len(ctx.examples))
    try:
        yield
    finally:
        task.cancel()
        ctx.analyser.shutdown()
        ctx.runner.shutdown()
        ctx.derived.shutdown()
        if ctx.lock_file is not None:
            ctx.lock_file.close()
        store.close()


def create_app(settings: Settings | None = None) -> FastAPI:
    """The ASGI app for `settings` (default: from the environment)."""
    settings = settings or Settings.from_env()
    ctx = Context.create(settings)
    app = FastAPI(
        title="locomotion",
        version=__version__,
        summary="Temporal transfer of locomotion style for BVH motion capture",
        description="Upload BVH locomotion clips into a session's library, get their foot key times and "
                    "loop cycles, re-time one clip with the timing of another, and walk cycles along a path. "
                    "Every error is an RFC 9457 problem document (application/problem+json).",
        lifespan=lifespan,
        generate_unique_id_function=lambda route: route.name,
        docs_url=None, redoc_url=None,  # served from the package by routes/pages.py (offline)
    )
    app.add_middleware(BodyLimitMiddleware, limit=settings.max_upload_bytes)
    app.add_middleware(HeaderLimitMiddleware, limit=settings.max_header_bytes)
    app.add_middleware(MethodsMiddleware, routes=app.router.routes)
    app.include_router(pages.problem_router)
    install_cors(app, settings.cors_origins)  # added last: the outermost middleware
    install_handlers(app)
    pages.mount_static(app)
    app.include_router(pages.preview_router)
    app.state.context = ctx
    # The routes, in the order of the OpenAPI document.
    for router in (health.router, sessions.router, clips.router, jobs.router, plots.router):
        app.include_router(router)
    app.openapi = partial(openapi_document, app)
    return app
