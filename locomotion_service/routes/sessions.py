"""Sessions: POST /v1/sessions (a session, its token and the example library), GET and DELETE one."""
from __future__ import annotations

import time
from typing import Annotated

from fastapi import APIRouter, Query, Request, Response

from ..deps import Context, Ctx, SessionRow
from ..http.problems import ApiError
from ..models import SessionCreated, SessionInfo
from ..storage.store import new_id
from .openapi import LOCATION, ok, problems
from .responses import timestamp

router = APIRouter(prefix="/v1", tags=["sessions"])


@router.post("/sessions", status_code=201, summary="Create a session",
             response_model=SessionCreated, responses={**ok(SessionCreated, 201, "The session and its token",
                                                           headers=LOCATION), **problems(422, "429-sessions")})
def create_session(request: Request, response: Response, ctx: Ctx,
                   examples: Annotated[bool, Query(description="start with the bundled example library")] = True
                   ) -> dict:
    settings, store = ctx.settings, ctx.store
    client = request.client.host if request.client else "unknown"
    wait = ctx.session_rate.retry_after(client)
    if wait:
        raise ApiError("too-many-sessions", f"this client is over the limit of {settings.session_rate_per_minute:g} "
                       f"new sessions a minute (bursts of {settings.session_burst}); retry in {wait} s",
                       headers={"Retry-After": str(wait)})
    session, token = store.create_session(settings.session_ttl_seconds)
    if examples and ctx.examples:
        _add_examples(ctx, session["id"])
    response.headers["Location"] = f"/v1/sessions/{session['id']}"
    return {"id": session["id"], "token": token, "created_at": timestamp(session["created_at"]),
            "expires_at": timestamp(session["expires_at"]), "clips": store.count_clips(session["id"])}


def _add_examples(ctx: Context, session_id: str) -> None:
    """The example library in a new session: links to the shared files, rows in one transaction."""
    store = ctx.store
    now = time.time()
    placed = [(example, new_id("c")) for example in ctx.examples]
    for example, clip_id in placed:
        store.put_example(example.path, store.clip_key(session_id, clip_id))
    with store.transaction() as db:
        for seq, (example, clip_id) in enumerate(placed):
            store.insert_clip(db, clip_id=clip_id, session_id=session_id, name=example.name,
                              origin="example", size=example.size, info=example.info,
                              analysis=example.analysis, created_at=now, seq=seq)


@router.get("/sessions/{sid}", summary="Get a session", response_model=SessionInfo,
            responses={**ok(SessionInfo), **problems(401, 404, 422)})
def get_session(ctx: Ctx, session: SessionRow) -> dict:
    clips, jobs = ctx.store.session_counts(session["id"])
    return {"id": session["id"], "created_at": timestamp(session["created_at"]),
            "expires_at": timestamp(session["expires_at"]), "clips": clips, "jobs": jobs}


@router.delete("/sessions/{sid}", status_code=204, summary="Delete a session",
               description="Deletes the session's clips, jobs and results; jobs in flight are cancelled.",
               response_class=Response, responses={204: {"description": "Deleted"}, **problems(401, 404, 422)})
def delete_session(ctx: Ctx, session: SessionRow) -> Response:
    for job_id in ctx.store.delete_session(session["id"]):
        ctx.runner.cancel(job_id)
    return Response(status_code=204)
