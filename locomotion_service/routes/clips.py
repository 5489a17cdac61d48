"""The clip library of a session: upload a BVH (or add a job's result), list, get with its analysis,
download in a layout, override its key times, delete."""
from __future__ import annotations

import json
import re
import unicodedata
from functools import partial
from typing import Annotated, Any, Mapping

from fastapi import APIRouter, Body, Depends, Query, Request, Response
from fastapi.exceptions import RequestValidationError
from pydantic import ValidationError
from starlette.concurrency import run_in_threadpool
from starlette.datastructures import UploadFile

from ..deps import BvhLayout, ClipRow, Context, Ctx, IdempotencyKey, SessionRow, clip_row
from ..http.downloads import immutable_download
from ..http.idempotency import fingerprint, idempotent
from ..http.media import check_clip_body, require_json
from ..http.pagination import DEFAULT_PAGE_SIZE, LINK_HEADER, MAX_PAGE_SIZE, Limit, Offset, page_response
from ..http.problems import ApiError, invalid
from ..models import Clip, ClipFromJob, ClipList, KeytimesPatch
from ..storage.store import BlobMissing, LimitReached, SessionGone, new_id
from .openapi import LOCATION, UPLOAD_BODY, bvh_response, ok, problems
from .responses import BVH_MEDIA_TYPE, bvh_file, iso, json_response, loads

router = APIRouter(prefix="/v1", tags=["clips"])


def clean_name(raw: str | None, fallback: str = "clip") -> str:
    """A clip name from a file name: no folders, no .bvh, no control characters, at most 200 chars."""
    name = (raw or "").replace("\\", "/").rsplit("/", 1)[-1]
    name = re.sub(r"\.bvh$", "", name, flags=re.IGNORECASE)
    name = "".join(ch for ch in name if unicodedata.category(ch)[0] != "C").strip()
    return name[:200] or fallback


def parse_roles(raw: str | dict | None) -> dict[str, str] | None:
    """Rig role overrides from a JSON object (role -> joint name)."""
    if raw in (None, "", {}):
        return None
    try:
        roles = json.loads(raw) if isinstance(raw, str) else raw
    except json.JSONDecodeError as error:
        raise invalid(["roles"], f"roles must be a JSON object (role -> joint name): {error.msg}") from None
    if not isinstance(roles, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in roles.items()):
        raise invalid(["roles"], "roles must be a JSON object mapping role names to joint names")
    return roles


def clip_summary(row: Mapping) -> dict:
    info = json.loads(row["info"])
    return {"id": row["id"], "name": row["name"], "origin": row["origin"], "created_at": iso(row["created_at"]),
            "size": row["size"], "frames": info.get("frames", 0), "fps": info.get("fps", 0.0),
            "duration": info.get("duration", 0.0), "joints": info.get("joints", 0), "source_job": row["source_job"],
            "keytimes_overridden": bool(row["overridden"] if "overridden" in row.keys() else row["stances"])}


def clip_json(row: Mapping) -> bytes:
    """The Clip document; the stored info and analysis JSON go in verbatim (reads are the hot path)."""
    head = json.dumps({**clip_summary(row), "roles": loads(row["roles"])}, separators=(",", ":"))
    return f'{head[:-1]},"info":{row["info"]},"analysis":{row["analysis"]}}}'.encode()


def clip_limit_error(ctx: Context, count: int) -> ApiError:
    return ApiError("clip-limit", f"the session holds {count} clips, the limit is "
                    f"{ctx.settings.max_clips_per_session}: delete some first")


def check_clip_room(ctx: Context, session_id: str) -> None:
    """An early answer before the analysis; the insert checks again, atomically."""
    count = ctx.store.count_clips(session_id)
    if count >= ctx.settings.max_clips_per_session:
        raise clip_limit_error(ctx, count)


async def store_clip(ctx: Context, session_id: str, data: bytes, name: str, roles: dict | None, origin: str,
                     source_job: str | None = None) -> tuple[str, bytes]:
    """Parse and analyse a clip in the upload workers (off the event loop), then keep it."""
    check_clip_room(ctx, session_id)
    info, analysis, packed = await ctx.analyser.describe(data, name, roles)
    return await run_in_threadpool(keep_clip, ctx, session_id, data, name, roles, origin, source_job, info, analysis,
                                   packed)


def keep_clip(ctx: Context, session_id: str, data: bytes, name: str, roles: dict | None, origin: str,
              source_job: str | None, info: dict, analysis: dict, packed: bytes) -> tuple[str, bytes]:
    store = ctx.store
    clip_id = new_id("c")
    key = store.clip_key(session_id, clip_id)
    store.blobs.put(key, data)  # bytes first, then the row: a row never names missing bytes
    # The analysis the clip's jobs read instead of analysing it again (a job without it analyses the BVH).
    store.blobs.put(store.analysis_key(session_id, clip_id), packed)
    try:
        store.add_clip(ctx.settings.max_clips_per_session, clip_id=clip_id, session_id=session_id, name=name,
                       origin=origin, size=len(data), info=info, analysis=analysis, roles=roles,
                       source_job=source_job)
    except SessionGone:
        store.delete_clip_blobs(session_id, clip_id)
        raise ApiError("not-found", f"no session {session_id}") from None
    except LimitReached as error:
        store.delete_clip_blobs(session_id, clip_id)
        raise clip_limit_error(ctx, error.count) from None
    except BaseException:
        store.delete_clip_blobs(session_id, clip_id)
        raise
    return clip_id, clip_json(store.get_clip(session_id, clip_id))


def job_result(ctx: Context, session_id: str, request: ClipFromJob) -> tuple[bytes, str, str]:
    """A succeeded job's result BVH, the clip name it gets and the job id."""
    store = ctx.store
    job = store.get_job(session_id, request.from_job)
    if job is None:
        raise ApiError("not-found", f"no job {request.from_job} in this session")
    data = None
    if job["status"] == "succeeded":
        try:
            data = store.blobs.get(store.result_key(session_id, job["id"]))
        except BlobMissing:
            pass
    if data is None:
        raise ApiError("job-not-finished", f"job {job['id']} is {job['status']}: only a succeeded job's "
                       "result can become a clip")
    name = clean_name(request.name or job["result_name"], fallback=job["id"])
    return data, name, job["id"]


async def clip_from_job(ctx: Context, session_id: str, payload: ClipFromJob) -> tuple[str, bytes]:
    data, name, job_id = await run_in_threadpool(job_result, ctx, session_id, payload)
    return await store_clip(ctx, session_id, data, name, None, "job", source_job=job_id)


async def _upload(request: Request, media_type: str, name: str | None, roles: str | None
                  ) -> tuple[bytes, str, dict[str, str] | None]:
    """(BVH bytes, clip name, rig roles) of a multipart or raw upload."""
    if media_type == "multipart/form-data":
        form = await request.form(max_files=2, max_fields=16)
        if len(form.getlist("file")) > 1:
            raise invalid(["body", "file"], "the upload has more than one 'file' part; send one clip per request")
        upload = form.get("file")
        if not isinstance(upload, UploadFile):
            raise invalid(["body", "file"], "a multipart upload needs the BVH file in the field 'file'")
        data = await upload.read()
        name = clean_name(name or _text(form.get("name")) or upload.filename, fallback="upload")
        roles = roles or _text(form.get("roles"))
    else:
        data = await request.body()
        if not name:
            raise invalid(["query", "name"], "a raw BVH body needs the clip name as ?name=")
        name = clean_name(name)
    return data, name, parse_roles(roles)


@router.post("/sessions/{sid}/clips", status_code=201, summary="Add a clip to the library",
             description="Upload a BVH file (multipart field `file`, or the raw body with `?name=`), or add a "
                         "finished job's result (`{\"from_job\": \"<job id>\"}`). The answer holds the clip's "
                         "metadata and analysis. Parse errors are 422 problems naming the line.",
             response_model=Clip, openapi_extra={"requestBody": UPLOAD_BODY},
             responses={**ok(Clip, 201, "The stored clip with its analysis", headers=LOCATION),
                        **problems(400, 401, 404, 409, 413, 415, 422, 503)})
async def add_clip(request: Request, ctx: Ctx, session: SessionRow, idempotency_key: IdempotencyKey = None,
                   name: Annotated[str | None, Query(max_length=200, description="clip name (raw uploads "
                                                                                  "need it)")] = None,
                   roles: Annotated[str | None, Query(max_length=10000, description="JSON object: rig role "
                                                                                     "-> joint name")] = None
                   ) -> Response:
    media_type = check_clip_body(request)
    ctx.analyser.check_room()  # a full upload queue answers 503 before the body is read
    if media_type == "application/json":
        try:
            payload = ClipFromJob.model_validate_json(await request.body())
        except ValidationError as error:
            raise RequestValidationError([{**e, "loc": ("body", *e["loc"])} for e in error.errors()]) from None
        work, request_print = partial(clip_from_job, ctx, session["id"], payload), fingerprint(payload.model_dump())
    else:
        data, name, role_map = await _upload(request, media_type, name, roles)
        work = partial(store_clip, ctx, session["id"], data, name, role_map, "upload")
        request_print = fingerprint("upload", name, role_map, data)
    with idempotent(ctx.store, session["id"], "clips", idempotency_key, request_print) as slot:
        if slot.replay is not None:
            return slot.replay
        clip_id, document = await work()
        return slot.keep(json_response(document, 201, headers={
            "Location": f"/v1/sessions/{session['id']}/clips/{clip_id}"}))


@router.get("/sessions/{sid}/clips", summary="List the clips", response_model=ClipList,
            description=f"Oldest first, {DEFAULT_PAGE_SIZE} per page unless `limit` says (at most "
                        f"{MAX_PAGE_SIZE}); `next` is the URL of the next page.",
            responses={**ok(ClipList, headers=LINK_HEADER), **problems(401, 404, 422)})
async def list_clips(request: Request, ctx: Ctx, session: SessionRow, limit: Limit = DEFAULT_PAGE_SIZE,
                     offset: Offset = 0) -> Response:
    rows = ctx.store.list_clips(session["id"], limit + 1, offset)
    return page_response(request, [clip_summary(row) for row in rows], limit, offset)


@router.get("/sessions/{sid}/clips/{cid}", summary="Get a clip with its analysis",
            response_model=Clip, responses={**ok(Clip), **problems(401, 404, 422)})
async def get_clip(clip: ClipRow) -> Response:
    return json_response(clip_json(clip))


@router.get("/sessions/{sid}/clips/{cid}/bvh", summary="Download a clip's BVH",
            response_class=Response, responses={**bvh_response("The BVH file"), **problems(401, 404, 422)})
async def get_clip_bvh(request: Request, ctx: Ctx, session: SessionRow, cid: str,
                       layout: BvhLayout = "source") -> Response:
    store = ctx.store
    row = clip_row(ctx, session["id"], cid)  # after the layout's check: a bad layout is a 422 first
    name = f"{row['name']}.bvh"
    if layout == "source":
        return bvh_file(request, store, store.clip_key(session["id"], cid), name, row["created_at"])
    path = await ctx.derived.bvh_in_layout(store.clip_path(session["id"], cid), session["id"], cid, row["name"],
                                           layout)
    return immutable_download(request, path, filename=name, media_type=BVH_MEDIA_TYPE)


@router.patch("/sessions/{sid}/clips/{cid}/keytimes", summary="Override a clip's key times",
              description="Replace the detected stances (SS, MS, ES per foot, in frames); the phases and the "
                          "loop cycle are recomputed from them. `{\"stances\": null}` goes back to detection.",
              response_model=Clip, responses={**ok(Clip), **problems(401, 404, 415, 422, 503)})
async def patch_keytimes(ctx: Ctx, session: SessionRow, _: Annotated[None, Depends(require_json)], cid: str,
                         patch: Annotated[KeytimesPatch, Body()]) -> Response:
    store = ctx.store
    row = clip_row(ctx, session["id"], cid)  # after the body's check: an invalid body is a 422 first
    stances = None if patch.stances is None else [s.model_dump(exclude_none=True) for s in patch.stances]
    frames = json.loads(row["info"]).get("frames", 0)
    for index, stance in enumerate(stances or []):
        if stance["es"] > frames:
            raise invalid(["body", "stances", str(index), "es"],
                          f"frame {stance['es']} is past the end of the clip ({frames} frames)")
    try:
        data = await run_in_threadpool(store.blobs.get, store.clip_key(session["id"], cid))
    except BlobMissing:
        raise ApiError("not-found", f"the BVH file of clip {cid} is missing from the store") from None
    _, analysis, packed = await ctx.analyser.describe(data, row["name"], loads(row["roles"]), stances)
    # The stored analysis first: one made for the old key times no longer serves (stored_analysis checks).
    await run_in_threadpool(store.blobs.put, store.analysis_key(session["id"], cid), packed)
    await run_in_threadpool(store.update_clip_analysis, session["id"], cid, analysis, stances)
    return json_response(clip_json(clip_row(ctx, session["id"], cid)))


@router.delete("/sessions/{sid}/clips/{cid}", status_code=204, summary="Delete a clip",
               response_class=Response, responses={204: {"description": "Deleted"}, **problems(401, 404, 422)})
def delete_clip(ctx: Ctx, clip: ClipRow) -> Response:
    ctx.store.delete_clip(clip["session_id"], clip["id"])
    ctx.derived.forget(clip["session_id"], clip["id"])
    return Response(status_code=204)


def _text(value: Any) -> str | None:
    return value if isinstance(value, str) and value else None
