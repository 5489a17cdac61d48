"""What the routes share, as FastAPI dependencies (fastapi's full-stack template's api/deps.py):
the app's Context, the caller's session, a clip or job of that session, and the request parameters
several routes take. Each is an `Annotated[..., Depends(...)]` alias a route names in its signature."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, Any, Literal, Mapping

from fastapi import Depends, Header, Query, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from .config import Settings
from .derived import DerivedFiles
from .examples import ExampleClip
from .http.idempotency import HEADER_DESCRIPTION
from .http.problems import ApiError
from .http.ratelimit import RateLimit
from .jobs.budget import JobBudget
from .jobs.runner import Runner, make_runner
from .library import BvhLimits, bvh_limits
from .storage.store import Store
from .upload_pool import UploadAnalyser


@dataclass
class Context:
    """What the routes share: settings, store, job runner, the example library, the worker pools."""

    settings: Settings
    store: Store
    runner: Runner  # jobs.pool.JobRunner (in-process pool) or jobs.queue.QueueRunner (LOCOMOTION_BROKER_URL)
    examples: list[ExampleClip] = field(default_factory=list)
    lock_file: Any = None
    analyser: UploadAnalyser | None = None
    session_rate: RateLimit | None = None
    derived: DerivedFiles | None = None  # plots and BVH layouts, made once in the render process
    limits: BvhLimits | None = None
    budget: JobBudget | None = None

    @classmethod
    def create(cls, settings: Settings) -> "Context":
        """The context of an app on `settings`; nothing is opened or started (that is the lifespan's)."""
        store = Store(settings)
        ctx = cls(settings, store, make_runner(settings, store))
        ctx.derived = DerivedFiles(settings, store)
        ctx.limits = bvh_limits(settings)
        ctx.analyser = UploadAnalyser(settings, ctx.limits)
        ctx.session_rate = RateLimit(settings.session_rate_per_minute, settings.session_burst)
        ctx.budget = JobBudget.from_settings(settings)
        return ctx


async def get_context(request: Request) -> Context:
    return request.app.state.context


Ctx = Annotated[Context, Depends(get_context)]

bearer = HTTPBearer(auto_error=False, description="the `token` from POST /v1/sessions")


async def current_session(sid: str, ctx: Ctx,
                          credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)]) -> Mapping:
    """The session the bearer token opens, which must be the one the path names."""
    # On the event loop: one indexed SQLite read is cheaper than a hop to the thread pool.
    if credentials is None or not credentials.credentials:
        raise ApiError("unauthorized", "send the session token as 'Authorization: Bearer <token>'",
                       headers={"WWW-Authenticate": "Bearer"})
    session = ctx.store.session_for_token(credentials.credentials)
    if session is None:
        raise ApiError("unauthorized", "the token is not valid, or its session has expired",
                       headers={"WWW-Authenticate": 'Bearer error="invalid_token"'})
    if session["id"] != sid:
        raise ApiError("not-found", f"no session {sid}")
    return session


SessionRow = Annotated[Mapping, Depends(current_session)]


def clip_row(ctx: Context, session_id: str, clip_id: str) -> Mapping:
    """A clip of the session, or the 404 problem."""
    row = ctx.store.get_clip(session_id, clip_id)
    if row is None:
        raise ApiError("not-found", f"no clip {clip_id} in this session")
    return row


def job_row(ctx: Context, session_id: str, job_id: str) -> Mapping:
    """A job of the session, or the 404 problem."""
    row = ctx.store.get_job(session_id, job_id)
    if row is None:
        raise ApiError("not-found", f"no job {job_id} in this session")
    return row


async def session_clip(ctx: Ctx, session: SessionRow, cid: str) -> Mapping:
    return clip_row(ctx, session["id"], cid)


async def session_job(ctx: Ctx, session: SessionRow, jid: str) -> Mapping:
    return job_row(ctx, session["id"], jid)


# The clip {cid} / job {jid} of the session {sid}, for routes whose first step is to look it up (a route
# that validates a query or a body first calls clip_row / job_row itself, so its 422 still comes first).
ClipRow = Annotated[Mapping, Depends(session_clip)]
JobRow = Annotated[Mapping, Depends(session_job)]

IdempotencyKey = Annotated[str | None, Header(alias="Idempotency-Key", max_length=255,
                                              description=HEADER_DESCRIPTION)]
BvhLayout = Annotated[Literal["source", "rotations"], Query(
    description="source: the channels as stored; rotations: the root with 6 channels and OFFSET 0, the other joints "
                "with rotations only (what three.js's BVHLoader, Blender and bvhio all read alike)")]
