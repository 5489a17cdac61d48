"""Plot routes: GET .../clips/{cid}/plots/{kind}.{png,svg} and .../jobs/{jid}/plots/{kind}.{png,svg}.

A plot is rendered once in the render process (locomotion_service.derived), kept with the clip or job and
served with an ETag; `If-None-Match` gets a 304. `locomotion.plots` (matplotlib) is imported by
the render process only, so the kinds are listed here and checked against the library by a test.
"""
from __future__ import annotations

import json
from typing import Annotated, Literal, Mapping

from fastapi import APIRouter, Query, Request, Response

from .. import __version__ as library_version
from .. import derived_worker
from ..deps import Context, Ctx, SessionRow
from ..derived import etag_matches, version_of
from ..http.problems import ApiError
from .openapi import problems

CLIP_KINDS = ("gait", "curves", "path")
REPORT_KINDS = ("gait", "curves", "phases", "upper-body", "warp", "path", "quality")
REPORT_ONLY = tuple(kind for kind in REPORT_KINDS if kind not in CLIP_KINDS)
MEDIA_TYPES = {"png": "image/png", "svg": "image/svg+xml"}
KEEP_PER_KIND = 8  # plot files kept per clip or job and kind (sizes, formats, key-time versions); older ones go
Format = Literal["png", "svg"]
Width = Annotated[int, Query(ge=200, le=4000, description="image width in pixels")]
Height = Annotated[int, Query(ge=200, le=4000, description="image height in pixels")]

router = APIRouter(prefix="/v1", tags=["plots"])


def _image_responses() -> dict:
    svg = '<svg xmlns="http://www.w3.org/2000/svg" width="1000" height="600" viewBox="0 0 720 432">...</svg>'
    return {200: {"description": "The plot", "content": {
                      "image/png": {"schema": {"type": "string", "format": "binary"}, "example": "(PNG image bytes)"},
                      "image/svg+xml": {"schema": {"type": "string"}, "example": svg}},
                  "headers": {"ETag": {"description": "the plot's entity tag", "schema": {"type": "string"}}}},
            304: {"description": "Not modified (the If-None-Match tag is current)"}}


def _image(path, etag: str, fmt: str) -> Response:
    return Response(path.read_bytes(), media_type=MEDIA_TYPES[fmt],
                    headers={"ETag": etag, "Cache-Control": "private, no-cache"})


def clip_spec(ctx: Context, session_id: str, clip_id: str) -> dict | None:
    """What the render process needs of a clip (its file, the analysis stored at upload, name, roles and key
    times); None when it is gone."""
    store = ctx.store
    row = store.get_clip(session_id, clip_id)
    path = store.clip_path(session_id, clip_id)
    if row is None or not path.is_file():
        return None
    return {"path": str(path), "analysis": str(store.file_for(store.analysis_key(session_id, clip_id))),
            "name": row["name"], "roles": json.loads(row["roles"]) if row["roles"] else None,
            "stances": json.loads(row["stances"]) if row["stances"] else None}


async def serve_plot(ctx: Context, request: Request, session_id: str, owner_id: str, kind: str, fmt: str,
                     size: tuple[int, int], depends_on: tuple, render: tuple) -> Response:
    """The plot's file (rendered once), or a 304 when the client's If-None-Match names it."""
    version = version_of(library_version, kind, fmt, size, *depends_on)
    etag = f'"{owner_id}-{kind}-{version}"'
    target = ctx.derived.folder(session_id, owner_id) / f"plot-{kind}-{size[0]}x{size[1]}-{version}.{fmt}"
    if etag_matches(request.headers.get("if-none-match"), etag) and target.is_file():
        return Response(status_code=304, headers={"ETag": etag, "Cache-Control": "private, no-cache"})
    if target.is_file():
        return _image(target, etag, fmt)
    path = await ctx.derived.make(target, *render)
    response = _image(path, etag, fmt)
    ctx.derived.trim(target.parent, f"plot-{kind}-", KEEP_PER_KIND)
    return response


@router.get("/sessions/{sid}/clips/{cid}/plots/{kind}.{fmt}", summary="A plot of a clip's analysis",
            description=f"Kinds: {', '.join(CLIP_KINDS)} (gait diagram; ankle and toe heights and speeds "
                        "with the key times; the path from above with the footprints). The kinds drawn from a "
                        f"job's report ({', '.join(REPORT_ONLY)}) are under .../jobs/{{jid}}/plots/. Rendered "
                        "once and kept; send the ETag back as If-None-Match for a 304.",
            response_class=Response, responses={**_image_responses(), **problems(401, 404, 422)})
async def clip_plot(request: Request, ctx: Ctx, row: SessionRow, cid: str, kind: str, fmt: Format,
                    width: Width = 1000, height: Height = 600) -> Response:
    session_id = row["id"]
    if kind in REPORT_ONLY:
        raise ApiError("plot-needs-report", f"the {kind!r} plot is drawn from a transfer or synthesize report: "
                       f"ask for /v1/sessions/{session_id}/jobs/<job id>/plots/{kind}.{fmt}")
    if kind not in CLIP_KINDS:
        raise ApiError("unknown-plot", f"no plot kind {kind!r} for a clip; the kinds are {', '.join(CLIP_KINDS)}")
    clip = ctx.store.get_clip(session_id, cid)
    spec = clip_spec(ctx, session_id, cid)
    if clip is None or spec is None:
        raise ApiError("not-found", f"no clip {cid} in this session")
    return await serve_plot(ctx, request, session_id, cid, kind, fmt, (width, height),
                            (clip["analysis"], clip["roles"], clip["stances"]),
                            (derived_worker.render_clip_plot, spec, kind, fmt, (width, height)))


@router.get("/sessions/{sid}/jobs/{jid}/plots/{kind}.{fmt}", summary="A plot of a job's result",
            description=f"Kinds: {', '.join(REPORT_KINDS)}, from the job's report and its clips: the output's "
                        "gait diagram and foot curves over its loop; phase shares of input, source and output; "
                        "upper-body rotation curves with shift and scale; output time against input time; the "
                        "path from above; the naturalness measures. A kind the report cannot draw (phases of a "
                        "synthesis, quality of a report without it) is a 422. Rendered once and kept; ETag'd.",
            response_class=Response, responses={**_image_responses(), **problems(401, 404, 409, 422)})
async def job_plot(request: Request, ctx: Ctx, row: SessionRow, jid: str, kind: str, fmt: Format,
                   width: Width = 1000, height: Height = 600) -> Response:
    session_id = row["id"]
    store = ctx.store
    if kind not in REPORT_KINDS:
        raise ApiError("unknown-plot", f"no plot kind {kind!r} for a job; the kinds are {', '.join(REPORT_KINDS)}")
    job = _finished(ctx, session_id, jid)
    output = {"path": str(store.result_path(session_id, jid)), "name": job["result_name"] or jid,
              "roles": None, "stances": None}
    if not store.result_path(session_id, jid).is_file():
        raise ApiError("not-found", f"the result file of job {jid} is missing")
    report = json.loads(job["report"] or "{}")
    render = (derived_worker.render_report_plot, report, job_clips(ctx, session_id, job, output), kind, fmt,
              (width, height))
    return await serve_plot(ctx, request, session_id, jid, kind, fmt, (width, height), (jid,), render)


def _finished(ctx: Context, session_id: str, job_id: str) -> Mapping:
    job = ctx.store.get_job(session_id, job_id)
    if job is None:
        raise ApiError("not-found", f"no job {job_id} in this session")
    if job["status"] != "succeeded":
        raise ApiError("job-not-finished", f"job {job_id} is {job['status']}; its plots are there once it "
                       "succeeded")
    return job


def job_clips(ctx: Context, session_id: str, job: Mapping, output: dict) -> dict[str, dict]:
    """The clips of a job's report by role: input, source0, source1, ... (its timing sources), output;
    clips deleted since are left out (a plot that needs one says so)."""
    run = json.loads(job["params"])["run"]
    sources = [entry["clip"] for entry in run.get("timing", [])] + list(run.get("timing_clips", []))
    clips = {"input": clip_spec(ctx, session_id, run["input"]), "output": output}
    clips.update({f"source{k}": clip_spec(ctx, session_id, clip_id) for k, clip_id in enumerate(sources)})
    return {role: spec for role, spec in clips.items() if spec is not None}
