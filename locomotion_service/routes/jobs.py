"""Jobs of a session: start one (checked against its budget first), list, poll, download the result
in a layout, read the report, cancel."""
from __future__ import annotations

import json
from typing import Annotated, Any, Mapping

from fastapi import APIRouter, Body, Depends, Request, Response

from ..deps import BvhLayout, Context, Ctx, IdempotencyKey, JobRow, SessionRow, clip_row, job_row
from ..http.downloads import immutable_download
from ..http.idempotency import fingerprint, idempotent
from ..http.media import require_json
from ..http.pagination import DEFAULT_PAGE_SIZE, LINK_HEADER, MAX_PAGE_SIZE, Limit, Offset, page_response
from ..http.problems import ApiError, invalid
from ..jobs.budget import OverBudget, check_job
from ..library import pipeline
from ..models import Job, JobAccepted, JobList, JobReport, JobRequest
from ..storage.store import IN_FLIGHT, LimitReached, SessionGone, new_id
from .openapi import bvh_response, ok, problems
from .responses import BVH_MEDIA_TYPE, bvh_file, iso, json_response, loads

router = APIRouter(prefix="/v1", tags=["jobs"])


def job_document(row: Mapping) -> dict:
    base = f"/v1/sessions/{row['session_id']}/jobs/{row['id']}"
    succeeded = row["status"] == "succeeded"
    return {"id": row["id"], "kind": row["kind"], "status": row["status"],
            "progress": min(max(float(row["progress"]), 0.0), 1.0), "message": row["message"] or "",
            "error": row["error"], "created_at": iso(row["created_at"]),
            "started_at": iso(row["started_at"]), "finished_at": iso(row["finished_at"]),
            "params": json.loads(row["params"])["request"],
            "result": f"{base}/result" if succeeded else None, "report": f"{base}/report" if succeeded else None}


def finished_job(ctx: Context, session_id: str, job_id: str) -> Mapping:
    """A succeeded job of the session, or the 404 / 409 problem."""
    row = job_row(ctx, session_id, job_id)
    if row["status"] != "succeeded":
        state = f"failed: {row['error']}" if row["status"] == "failed" else row["status"]
        raise ApiError("job-not-finished", f"job {job_id} is {state}; the result is there once it succeeded")
    return row


@router.post("/sessions/{sid}/jobs", status_code=202, summary="Start a job",
             description="Starts a `cycle`, `transfer` or `synthesize` job on clips of the session (named by "
                         "id). Poll the job at the URL in `Location`. Every parameter and the job's budget (output "
                         "frames, path length and points, schedule cycles, stretch factors, blend sources) are "
                         "checked first: a job past a limit, or one its clips cannot run (no loop cycle), is a 422 "
                         "naming the figure and the limit. A running job has a wall-time and a memory limit.",
             response_model=JobAccepted,
             responses={**ok(JobAccepted, 202, "Queued", headers={"Location": {
                 "description": "URL of the job", "schema": {"type": "string"}}}),
                 **problems(401, 404, 409, 415, 422, 429)})
def create_job(ctx: Ctx, session: SessionRow, _: Annotated[None, Depends(require_json)],
               job: Annotated[JobRequest, Body()], idempotency_key: IdempotencyKey = None) -> Response:
    request_print = fingerprint(job.model_dump(mode="json", exclude_none=True))
    with idempotent(ctx.store, session["id"], "jobs", idempotency_key, request_print) as slot:
        return slot.replay or slot.keep(start_job(ctx, session["id"], job))


def run_plan(job: JobRequest) -> tuple[dict[str, Any], list[dict]]:
    """What the worker runs ({"input", "timing" | "path", "schedule", "timing_clips", "options", "layout"})
    and the transfer's timing sources."""
    sources: list[dict] = []
    run: dict[str, Any] = {"input": job.input}
    if job.kind == "transfer":
        sources = job.sources()
        run["timing"] = sources
    elif job.kind == "synthesize":
        run["path"] = job.path
        run["schedule"] = job.schedule
        run["timing_clips"] = [str(key) for key in pipeline().schedule_clip_keys(job.schedule)]
    run["options"] = {k: v for k, v in job.options().items() if v is not None}
    run["layout"] = job.layout or "source"
    return run, sources


def start_job(ctx: Context, session_id: str, job: JobRequest) -> Response:
    """Check the job's clips and the session's limit, queue it; the 202 answer."""
    settings = ctx.settings
    run, sources = run_plan(job)
    named = [job.input] + [s["clip"] for s in sources] + run.get("timing_clips", [])
    rows = {clip_id: clip_row(ctx, session_id, clip_id) for clip_id in dict.fromkeys(named)}
    try:  # every parameter and the job's cost are checked now: a job past its budget is never queued
        check_job(job, sources, rows, ctx.budget)
    except OverBudget as error:
        raise invalid(error.loc, str(error)) from None
    input_name = rows[job.input]["name"]
    job_id = new_id("j")
    try:  # counted and inserted in one transaction with the session row locked: holds across API processes
        ctx.store.add_job(settings.max_jobs_in_flight, job_id=job_id, session_id=session_id, kind=job.kind,
                          params={"request": job.model_dump(mode="json", exclude_none=True), "run": run},
                          result_name=f"{input_name}_{job.kind}")
    except LimitReached as error:
        raise ApiError("too-many-jobs", f"the session has {error.count} jobs queued or running (the limit "
                       f"is {settings.max_jobs_in_flight}); wait for one to finish",
                       headers={"Retry-After": "5"}) from None
    except SessionGone:
        raise ApiError("not-found", f"no session {session_id}") from None
    ctx.runner.submit(job_id)
    return json_response({"id": job_id, "status": "queued"}, 202,
                         headers={"Location": f"/v1/sessions/{session_id}/jobs/{job_id}"})


@router.get("/sessions/{sid}/jobs", summary="List the jobs", response_model=JobList,
            description=f"Oldest first, {DEFAULT_PAGE_SIZE} per page unless `limit` says (at most "
                        f"{MAX_PAGE_SIZE}); `next` is the URL of the next page.",
            responses={**ok(JobList, headers=LINK_HEADER), **problems(401, 404, 422)})
def list_jobs(request: Request, ctx: Ctx, session: SessionRow, limit: Limit = DEFAULT_PAGE_SIZE,
              offset: Offset = 0) -> Response:
    rows = ctx.store.list_jobs(session["id"], limit + 1, offset)
    return page_response(request, [job_document(row) for row in rows], limit, offset)


@router.get("/sessions/{sid}/jobs/{jid}", summary="Get a job's status and progress",
            response_model=Job, responses={**ok(Job), **problems(401, 404, 422)})
async def get_job(job: JobRow) -> Response:
    return json_response(job_document(job))


@router.get("/sessions/{sid}/jobs/{jid}/result", summary="Download a job's result BVH",
            response_class=Response, responses={**bvh_response("The result BVH"), **problems(401, 404, 409, 422)})
async def get_job_result(request: Request, ctx: Ctx, session: SessionRow, jid: str,
                         layout: BvhLayout = "source") -> Response:
    store = ctx.store
    row = finished_job(ctx, session["id"], jid)  # after the layout's check: a bad layout is a 422 first
    name = f"{row['result_name'] or jid}.bvh"
    if layout == "source":
        return bvh_file(request, store, store.result_key(session["id"], jid), name,
                        row["finished_at"] or row["created_at"])
    path = store.result_path(session["id"], jid)
    if not path.is_file():
        raise ApiError("not-found", f"the result file of job {jid} is missing")
    path = await ctx.derived.bvh_in_layout(path, session["id"], jid, row["result_name"] or jid, layout)
    return immutable_download(request, path, filename=name, media_type=BVH_MEDIA_TYPE)


@router.get("/sessions/{sid}/jobs/{jid}/report", summary="Get a job's report",
            response_model=JobReport, responses={**ok(JobReport), **problems(401, 404, 409, 422)})
def get_job_report(ctx: Ctx, session: SessionRow, jid: str) -> dict:
    return loads(finished_job(ctx, session["id"], jid)["report"]) or {}


@router.delete("/sessions/{sid}/jobs/{jid}", summary="Cancel a job",
               description="Cancels a queued or running job (a running job stops at its next progress step, "
                           "or its worker process is stopped within a second; its result is discarded). "
                           "Cancelling a cancelled job is a no-op; a finished job gives 409.",
               response_model=Job, responses={**ok(Job), **problems(401, 404, 409, 422)})
def cancel_job(ctx: Ctx, job: JobRow) -> dict:
    store, jid = ctx.store, job["id"]
    if job["status"] in IN_FLIGHT and store.finish_job(jid, "cancelled"):
        ctx.runner.cancel(jid)
    row = job_row(ctx, job["session_id"], jid)
    if row["status"] in ("succeeded", "failed"):
        raise ApiError("job-finished", f"job {jid} already {row['status']}: there is nothing to cancel")
    return job_document(row)
