"""The FastAPI app: sessions, the clip library, jobs. A thin layer over `locomotion`.

`create_app(settings)` has no side effects; opening the data directory, generating the
example library and starting the job pool happen in the lifespan (server start-up).
"""

import asyncio
import contextlib
import fcntl
import json
import logging
import re
import shutil
import time
import unicodedata
from functools import partial
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Annotated, Any, Literal, Mapping

from fastapi import APIRouter, Body, Depends, FastAPI, Header, Query, Request, Response
from fastapi.exceptions import RequestValidationError
from fastapi.openapi.utils import get_openapi
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from pydantic import ValidationError
from starlette.concurrency import run_in_threadpool
from starlette.datastructures import UploadFile

from . import __version__
from .library import bvh_limits, pipeline
from .jobs.budget import JobBudget, OverBudget, check_job
from .config import Settings
from .jobs.cpus import one_thread_per_process
from .http.downloads import BINARY_MEDIA_TYPE, download_responses, immutable_download
from .examples import ExampleClip, adopt_examples, ensure_examples
from .jobs.runner import Runner, make_runner
from .http.limits import BodyLimitMiddleware, HeaderLimitMiddleware
from .http.idempotency import HEADER_DESCRIPTION, fingerprint, idempotent
from .http.media import check_clip_body, require_json
from .http.methods import MethodsMiddleware
from .http.pagination import DEFAULT_PAGE_SIZE, LINK_HEADER, MAX_PAGE_SIZE, Limit, Offset, page_response
from . import problem_pages
from .derived import DerivedFiles
from .plots import plot_routes
from .preview import install_cors, install_pages
from .models import (Clip, ClipFromJob, ClipList, Health, Job, JobAccepted, JobList, JobReport,
                     JobRequest, KeytimesPatch, Problem, SessionCreated, SessionInfo)
from .http.problems import PROBLEM_MEDIA_TYPE, ApiError, install_handlers
from .http.ratelimit import RateLimit
from .storage.store import IN_FLIGHT, BlobMissing, LimitReached, SessionGone, Store, new_id
from .upload_pool import UploadAnalyser

log = logging.getLogger("service")
BVH_MEDIA_TYPE = BINARY_MEDIA_TYPE  # BVH has no registered media type; clients want bytes
BvhLayout = Annotated[Literal["source", "rotations"], Query(
    description="source: the channels as stored; rotations: the root with 6 channels and OFFSET 0, the other joints "
                "with rotations only (what three.js's BVHLoader, Blender and bvhio all read alike)")]
_BVH_EXAMPLE = ("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 90 0\n  CHANNELS 6 Xposition Yposition Zposition Zrotation "
                "Xrotation Yrotation\n  ...\n}\nMOTION\nFrames: 120\nFrame Time: 0.0333333\n0 90 0 0 0 0 ...\n")


# --- OpenAPI helpers ----------------------------------------------------------------------------
_PROBLEM_EXAMPLES = {
    400: ("The request could not be read (for example a malformed multipart body)",
          {"type": "/problems/bad-request", "title": "The request could not be read", "status": 400,
           "detail": "There was an error parsing the body"}),
    401: ("No bearer token, or a token that is not valid (or whose session expired)",
          {"type": "/problems/unauthorized", "title": "Missing or invalid bearer token", "status": 401,
           "detail": "send the session token as 'Authorization: Bearer <token>'"}),
    404: ("The session, clip or job is not there (or is not the caller's)",
          {"type": "/problems/not-found", "title": "Not found", "status": 404,
           "detail": "no clip c_3f9a01b2c4d5e6f7 in this session"}),
    409: ("The request conflicts with the object's state or a limit (or its Idempotency-Key is in use)",
          {"type": "/problems/job-not-finished", "title": "The job has no result", "status": 409,
           "detail": "job j_9c8b7a6f5e4d3c2b is running: its result is there once it succeeded"}),
    413: ("The request body is over the upload limit",
          {"type": "/problems/payload-too-large", "title": "The request body is too large", "status": 413,
           "detail": "the request body is over the limit of 33554432 bytes"}),
    422: ("The request (or the BVH) is not valid; parse errors name the line",
          Problem.model_config["json_schema_extra"]["examples"][0]),
    415: ("The body is of a media type the route does not read (Accept-Post / Accept-Patch list them)",
          {"type": "/problems/unsupported-media-type", "title": "Unsupported media type", "status": 415,
           "detail": "the body is text/csv; this route reads application/json"}),
    416: ("The Range asks for bytes outside the download (Content-Range gives its size)",
          {"type": "/problems/range-not-satisfiable", "title": "Range not satisfiable", "status": 416,
           "detail": "the content is 5210 bytes long; the range asked for is outside it"}),
    429: ("Too many jobs in flight for this session; retry after the seconds in Retry-After",
          {"type": "/problems/too-many-jobs", "title": "Too many jobs in flight", "status": 429,
           "detail": "the session has 8 jobs queued or running (the limit); wait for one to finish"}),
    "429-sessions": ("Too many new sessions from this client; retry after the seconds in Retry-After",
                     {"type": "/problems/too-many-sessions", "title": "Too many new sessions from this client",
                      "status": 429, "detail": "this client is over the limit of 60 new sessions a minute "
                                               "(bursts of 60); retry in 1 s"}),
    503: ("The upload queue is full; retry after the seconds in Retry-After",
          {"type": "/problems/service-busy", "title": "The server is busy", "status": 503,
           "detail": "16 uploads are being analysed or waiting (the limit is 16); send it again in a moment"}),
}


def problems(*statuses: int | str) -> dict:
    """OpenAPI responses for the problem documents a route can answer with."""
    out = {}
    for status in statuses:
        description, example = _PROBLEM_EXAMPLES[status]
        out[example["status"]] = {"description": description, "content": {PROBLEM_MEDIA_TYPE: {
            "schema": {"$ref": "#/components/schemas/Problem"}, "example": example}}}
    return out


def ok(model, status: int = 200, description: str = "Success", headers: dict | None = None) -> dict:
    """OpenAPI response for a JSON success, with the model's first example."""
    example = model.model_config["json_schema_extra"]["examples"][0]
    response: dict = {"description": description, "content": {"application/json": {"example": example}}}
    if headers:
        response["headers"] = headers
    return {status: response}


def bvh_response(description: str) -> dict:
    return {**download_responses(description, _BVH_EXAMPLE, BVH_MEDIA_TYPE), **problems(416)}


_LOCATION = {"Location": {"description": "URL of the new object", "schema": {"type": "string"}}}
IdempotencyKey = Annotated[str | None, Header(alias="Idempotency-Key", max_length=255,
                                              description=HEADER_DESCRIPTION)]

_UPLOAD_BODY = {
    "required": True,
    "description": "The BVH file as multipart field `file`, or the raw BVH as the body (application/octet-stream; "
                   "text/plain, application/x-bvh and text/x-bvh are read too) with ?name=, or JSON "
                   "`{\"from_job\": ...}` to add a job's result to the library. Other media types are a 415.",
    "content": {
        "multipart/form-data": {"schema": {
            "type": "object", "required": ["file"],
            "properties": {"file": {"type": "string", "format": "binary", "description": "the BVH file"},
                           "name": {"type": "string", "maxLength": 200, "description": "clip name (default: "
                                    "the file name)"},
                           "roles": {"type": "string", "description": "JSON object: rig role -> joint name"}}}},
        "application/octet-stream": {"schema": {"type": "string", "format": "binary"}, "example": _BVH_EXAMPLE},
        "application/json": {"schema": ClipFromJob.model_json_schema(),
                             "example": ClipFromJob.model_config["json_schema_extra"]["examples"][0]},
    },
}


SERVERS = [{"url": "/", "description": "the server that serves this document"},
           {"url": "http://127.0.0.1:8000", "description": "`make run` / `locomotion serve` on this machine"}]


# --- helpers ------------------------------------------------------------------------------------
def timestamp(seconds: float | None) -> datetime | None:
    return None if seconds is None else datetime.fromtimestamp(seconds, tz=timezone.utc)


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
        raise _invalid(["roles"], f"roles must be a JSON object (role -> joint name): {error.msg}") from None
    if not isinstance(roles, dict) or not all(isinstance(k, str) and isinstance(v, str) for k, v in roles.items()):
        raise _invalid(["roles"], "roles must be a JSON object mapping role names to joint names")
    return roles


def _invalid(loc: list[str], message: str) -> RequestValidationError:
    return RequestValidationError([{"loc": tuple(loc), "msg": message, "type": "value_error"}])


def _loads(text: str | None) -> Any:
    return json.loads(text) if text else None


def iso(seconds: float | None) -> str | None:
    """UTC timestamp as pydantic writes it (2024-05-01T12:00:00.123456Z)."""
    return None if seconds is None else timestamp(seconds).isoformat().replace("+00:00", "Z")


def clip_summary(row: Mapping) -> dict:
    info = json.loads(row["info"])
    return {"id": row["id"], "name": row["name"], "origin": row["origin"], "created_at": iso(row["created_at"]),
            "size": row["size"], "frames": info.get("frames", 0), "fps": info.get("fps", 0.0),
            "duration": info.get("duration", 0.0), "joints": info.get("joints", 0), "source_job": row["source_job"],
            "keytimes_overridden": bool(row["overridden"] if "overridden" in row.keys() else row["stances"])}


def clip_json(row: Mapping) -> bytes:
    """The Clip document; the stored info and analysis JSON go in verbatim (reads are the hot path)."""
    head = json.dumps({**clip_summary(row), "roles": _loads(row["roles"])}, separators=(",", ":"))
    return f'{head[:-1]},"info":{row["info"]},"analysis":{row["analysis"]}}}'.encode()


def bvh_file(request: Request, store: Store, key: str, filename: str, created_at: float) -> Response:
    """A BVH download: immutable, so cacheable (ETag), conditional (304) and resumable (Range).
    Streamed from its file when the blobs are files; else the bytes from the blob store."""
    path = store.local_file(key)
    if path is not None:
        return immutable_download(request, path, filename=filename, media_type=BVH_MEDIA_TYPE)
    try:
        data = store.blobs.get(key)
    except BlobMissing:
        raise ApiError("not-found", f"the BVH file {filename} is missing from the store") from None
    return immutable_download(request, data, filename=filename, media_type=BVH_MEDIA_TYPE, last_modified=created_at)


def json_response(body: bytes | dict, status: int = 200, headers: dict | None = None) -> Response:
    if isinstance(body, dict):
        body = json.dumps(body, separators=(",", ":")).encode()
    return Response(body, status_code=status, headers=headers, media_type="application/json")


@dataclass
class Context:
    """What the routes share: settings, store, job runner, the example library."""

    settings: Settings
    store: Store
    runner: Runner  # jobs.pool.JobRunner (in-process pool) or jobs.queue.QueueRunner (LOCOMOTION_BROKER_URL)
    examples: list[ExampleClip] = field(default_factory=list)
    lock_file: Any = None
    analyser: UploadAnalyser | None = None
    session_rate: RateLimit | None = None
    derived: Any = None  # DerivedFiles: plots and BVH layouts, made once in the render process


def create_app(settings: Settings | None = None) -> FastAPI:
    """The ASGI app for `settings` (default: from the environment)."""
    settings = settings or Settings.from_env()
    store = Store(settings)
    ctx = Context(settings, store, make_runner(settings, store))
    ctx.derived = DerivedFiles(settings, store)
    limits = bvh_limits(settings)
    ctx.analyser = UploadAnalyser(settings, limits)
    ctx.session_rate = RateLimit(settings.session_rate_per_minute, settings.session_burst)
    budget = JobBudget.from_settings(settings)

    @contextlib.asynccontextmanager
    async def lifespan(app: FastAPI):
        settings.data_dir.mkdir(parents=True, exist_ok=True)
        if not settings.shared:  # SQLite and the in-process pool: one server per data directory
            ctx.lock_file = open(settings.data_dir / "server.lock", "a")
            try:
                fcntl.flock(ctx.lock_file, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise RuntimeError(f"another server is using the data directory {settings.data_dir}") from None
        await run_in_threadpool(store.initialise)
        if not settings.shared:  # with several API processes a file may be one whose row is on its way
            await run_in_threadpool(remove_orphan_files)
        one_thread_per_process()  # before the upload, render and job processes are spawned
        warming = asyncio.ensure_future(ctx.analyser.start())
        await run_in_threadpool(pipeline)  # import the library now, not in the first upload
        if settings.examples:
            examples = await run_in_threadpool(ensure_examples, settings.example_root, limits)
            ctx.examples = await run_in_threadpool(adopt_examples, examples, settings.data_dir / "library")
        ctx.runner.start()
        await warming
        await run_in_threadpool(cleanup)
        task = asyncio.create_task(cleanup_loop())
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

    def remove_orphan_files() -> None:
        """Start-up recovery: files a killed server wrote without their row (nothing is in flight yet)."""
        orphans = store.orphan_files()
        for path in orphans:
            path.unlink(missing_ok=True)
        if orphans:
            log.info("removed %d files with no row left by an earlier server process", len(orphans))

    def cleanup() -> None:
        """Delete expired sessions (cancelling their jobs), bytes no row stands for, and this machine's
        folders of sessions that are gone. With several API processes one of them sweeps the shared rows
        and bytes at a time (the others skip that round); each sweeps its own machine's folders."""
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

    async def cleanup_loop() -> None:
        while True:
            await asyncio.sleep(settings.cleanup_interval_seconds)
            try:
                await run_in_threadpool(cleanup)
            except Exception:  # keep cleaning on the next round
                log.exception("session clean-up failed")

    app = FastAPI(
        title="locomotion",
        version=__version__,
        summary="Temporal transfer of locomotion style for BVH motion capture",
        description="Upload BVH locomotion clips into a session's library, get their foot key times and "
                    "loop cycles, re-time one clip with the timing of another, and walk cycles along a path. "
                    "Every error is an RFC 9457 problem document (application/problem+json).",
        lifespan=lifespan,
        generate_unique_id_function=lambda route: route.name,
        docs_url=None, redoc_url=None,  # served from the package by install_pages (offline)
    )
    app.add_middleware(BodyLimitMiddleware, limit=settings.max_upload_bytes)
    app.add_middleware(HeaderLimitMiddleware, limit=settings.max_header_bytes)
    app.add_middleware(MethodsMiddleware, routes=app.router.routes)
    app.include_router(problem_pages.router())
    install_cors(app, settings.cors_origins)  # added last: the outermost middleware
    install_handlers(app)
    install_pages(app)
    app.state.context = ctx
    bearer = HTTPBearer(auto_error=False, description="the `token` from POST /v1/sessions")

    async def current_session(sid: str,
                              credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)]
                              ) -> Mapping:
        # On the event loop: one indexed SQLite read is cheaper than a hop to the thread pool.
        if credentials is None or not credentials.credentials:
            raise ApiError("unauthorized", "send the session token as 'Authorization: Bearer <token>'",
                           headers={"WWW-Authenticate": "Bearer"})
        session = store.session_for_token(credentials.credentials)
        if session is None:
            raise ApiError("unauthorized", "the token is not valid, or its session has expired",
                           headers={"WWW-Authenticate": 'Bearer error="invalid_token"'})
        if session["id"] != sid:
            raise ApiError("not-found", f"no session {sid}")
        return session

    SessionRow = Annotated[Mapping, Depends(current_session)]

    def clip_row(session_id: str, clip_id: str) -> Mapping:
        row = store.get_clip(session_id, clip_id)
        if row is None:
            raise ApiError("not-found", f"no clip {clip_id} in this session")
        return row

    def job_row(session_id: str, job_id: str) -> Mapping:
        row = store.get_job(session_id, job_id)
        if row is None:
            raise ApiError("not-found", f"no job {job_id} in this session")
        return row

    def job_document(row: Mapping) -> dict:
        base = f"/v1/sessions/{row['session_id']}/jobs/{row['id']}"
        succeeded = row["status"] == "succeeded"
        return {"id": row["id"], "kind": row["kind"], "status": row["status"],
                "progress": min(max(float(row["progress"]), 0.0), 1.0), "message": row["message"] or "",
                "error": row["error"], "created_at": iso(row["created_at"]),
                "started_at": iso(row["started_at"]), "finished_at": iso(row["finished_at"]),
                "params": json.loads(row["params"])["request"],
                "result": f"{base}/result" if succeeded else None, "report": f"{base}/report" if succeeded else None}

    def clip_limit_error(count: int) -> ApiError:
        return ApiError("clip-limit", f"the session holds {count} clips, the limit is "
                        f"{settings.max_clips_per_session}: delete some first")

    def check_clip_room(session_id: str) -> None:
        """An early answer before the analysis; the insert checks again, atomically."""
        count = store.count_clips(session_id)
        if count >= settings.max_clips_per_session:
            raise clip_limit_error(count)

    async def store_clip(session_id: str, data: bytes, name: str, roles: dict | None, origin: str,
                         source_job: str | None = None) -> tuple[str, bytes]:
        """Parse and analyse a clip in the upload workers (off the event loop), then keep it."""
        check_clip_room(session_id)
        info, analysis = await ctx.analyser.describe(data, name, roles)
        return await run_in_threadpool(keep_clip, session_id, data, name, roles, origin, source_job, info, analysis)

    def keep_clip(session_id: str, data: bytes, name: str, roles: dict | None, origin: str,
                  source_job: str | None, info: dict, analysis: dict) -> tuple[str, bytes]:
        clip_id = new_id("c")
        key = store.clip_key(session_id, clip_id)
        store.blobs.put(key, data)  # bytes first, then the row: a row never names missing bytes
        try:
            store.add_clip(settings.max_clips_per_session, clip_id=clip_id, session_id=session_id, name=name,
                           origin=origin, size=len(data), info=info, analysis=analysis, roles=roles,
                           source_job=source_job)
        except SessionGone:
            store.blobs.delete(key)
            raise ApiError("not-found", f"no session {session_id}") from None
        except LimitReached as error:
            store.blobs.delete(key)
            raise clip_limit_error(error.count) from None
        except BaseException:
            store.blobs.delete(key)
            raise
        return clip_id, clip_json(store.get_clip(session_id, clip_id))

    def job_result(session_id: str, request: ClipFromJob) -> tuple[bytes, str, str]:
        """A succeeded job's result BVH, the clip name it gets and the job id."""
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

    # --- routes ---------------------------------------------------------------------------------
    @app.get("/healthz", tags=["service"], summary="Liveness check", response_model=Health, responses=ok(Health))
    def healthz() -> dict:
        running = store.count_running()
        return {"status": "ok", "version": __version__, "workers": settings.workers, "jobs_running": running,
                "examples": len(ctx.examples)}

    api = APIRouter(prefix="/v1")

    @api.post("/sessions", tags=["sessions"], status_code=201, summary="Create a session",
              response_model=SessionCreated, responses={**ok(SessionCreated, 201, "The session and its token",
                                                            headers=_LOCATION), **problems(422, "429-sessions")})
    def create_session(request: Request, response: Response,
                       examples: Annotated[bool, Query(description="start with the bundled example library")] = True
                       ) -> dict:
        client = request.client.host if request.client else "unknown"
        wait = ctx.session_rate.retry_after(client)
        if wait:
            raise ApiError("too-many-sessions", f"this client is over the limit of {settings.session_rate_per_minute:g} "
                           f"new sessions a minute (bursts of {settings.session_burst}); retry in {wait} s",
                           headers={"Retry-After": str(wait)})
        session, token = store.create_session(settings.session_ttl_seconds)
        if examples and ctx.examples:
            now = time.time()
            placed = [(example, new_id("c")) for example in ctx.examples]
            for example, clip_id in placed:
                store.put_example(example.path, store.clip_key(session["id"], clip_id))
            with store.transaction() as db:
                for seq, (example, clip_id) in enumerate(placed):
                    store.insert_clip(db, clip_id=clip_id, session_id=session["id"], name=example.name,
                                      origin="example", size=example.size, info=example.info,
                                      analysis=example.analysis, created_at=now, seq=seq)
        response.headers["Location"] = f"/v1/sessions/{session['id']}"
        return {"id": session["id"], "token": token, "created_at": timestamp(session["created_at"]),
                "expires_at": timestamp(session["expires_at"]), "clips": store.count_clips(session["id"])}

    @api.get("/sessions/{sid}", tags=["sessions"], summary="Get a session", response_model=SessionInfo,
             responses={**ok(SessionInfo), **problems(401, 404, 422)})
    def get_session(session: SessionRow) -> dict:
        clips, jobs = store.session_counts(session["id"])
        return {"id": session["id"], "created_at": timestamp(session["created_at"]),
                "expires_at": timestamp(session["expires_at"]), "clips": clips, "jobs": jobs}

    @api.delete("/sessions/{sid}", tags=["sessions"], status_code=204, summary="Delete a session",
                description="Deletes the session's clips, jobs and results; jobs in flight are cancelled.",
                response_class=Response, responses={204: {"description": "Deleted"}, **problems(401, 404, 422)})
    def delete_session(session: SessionRow) -> Response:
        for job_id in store.delete_session(session["id"]):
            ctx.runner.cancel(job_id)
        return Response(status_code=204)

    @api.post("/sessions/{sid}/clips", tags=["clips"], status_code=201, summary="Add a clip to the library",
              description="Upload a BVH file (multipart field `file`, or the raw body with `?name=`), or add a "
                          "finished job's result (`{\"from_job\": \"<job id>\"}`). The answer holds the clip's "
                          "metadata and analysis. Parse errors are 422 problems naming the line.",
              response_model=Clip, openapi_extra={"requestBody": _UPLOAD_BODY},
              responses={**ok(Clip, 201, "The stored clip with its analysis", headers=_LOCATION),
                         **problems(400, 401, 404, 409, 413, 415, 422, 503)})
    async def add_clip(request: Request, session: SessionRow, idempotency_key: IdempotencyKey = None,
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
            async def from_job() -> tuple[str, bytes]:
                data, name, job_id = await run_in_threadpool(job_result, session["id"], payload)
                return await store_clip(session["id"], data, name, None, "job", source_job=job_id)

            work, request_print = from_job, fingerprint(payload.model_dump())
        else:
            if media_type == "multipart/form-data":
                form = await request.form(max_files=2, max_fields=16)
                if len(form.getlist("file")) > 1:
                    raise _invalid(["body", "file"], "the upload has more than one 'file' part; send one clip "
                                                     "per request")
                upload = form.get("file")
                if not isinstance(upload, UploadFile):
                    raise _invalid(["body", "file"], "a multipart upload needs the BVH file in the field 'file'")
                data = await upload.read()
                name = clean_name(name or _text(form.get("name")) or upload.filename, fallback="upload")
                roles = roles or _text(form.get("roles"))
            else:
                data = await request.body()
                if not name:
                    raise _invalid(["query", "name"], "a raw BVH body needs the clip name as ?name=")
                name = clean_name(name)
            role_map = parse_roles(roles)
            work = partial(store_clip, session["id"], data, name, role_map, "upload")
            request_print = fingerprint("upload", name, role_map, data)
        with idempotent(store, session["id"], "clips", idempotency_key, request_print) as slot:
            if slot.replay is not None:
                return slot.replay
            clip_id, document = await work()
            return slot.keep(json_response(document, 201, headers={
                "Location": f"/v1/sessions/{session['id']}/clips/{clip_id}"}))

    @api.get("/sessions/{sid}/clips", tags=["clips"], summary="List the clips", response_model=ClipList,
             description=f"Oldest first, {DEFAULT_PAGE_SIZE} per page unless `limit` says (at most "
                         f"{MAX_PAGE_SIZE}); `next` is the URL of the next page.",
             responses={**ok(ClipList, headers=LINK_HEADER), **problems(401, 404, 422)})
    async def list_clips(request: Request, session: SessionRow, limit: Limit = DEFAULT_PAGE_SIZE,
                         offset: Offset = 0) -> Response:
        rows = store.list_clips(session["id"], limit + 1, offset)
        return page_response(request, [clip_summary(row) for row in rows], limit, offset)

    @api.get("/sessions/{sid}/clips/{cid}", tags=["clips"], summary="Get a clip with its analysis",
             response_model=Clip, responses={**ok(Clip), **problems(401, 404, 422)})
    async def get_clip(session: SessionRow, cid: str) -> Response:
        return json_response(clip_json(clip_row(session["id"], cid)))

    @api.get("/sessions/{sid}/clips/{cid}/bvh", tags=["clips"], summary="Download a clip's BVH",
             response_class=Response, responses={**bvh_response("The BVH file"), **problems(401, 404, 422)})
    async def get_clip_bvh(request: Request, session: SessionRow, cid: str, layout: BvhLayout = "source") -> Response:
        row = clip_row(session["id"], cid)
        name = f"{row['name']}.bvh"
        if layout == "source":
            return bvh_file(request, store, store.clip_key(session["id"], cid), name, row["created_at"])
        path = await ctx.derived.bvh_in_layout(store.clip_path(session["id"], cid), session["id"], cid, row["name"],
                                               layout)
        return immutable_download(request, path, filename=name, media_type=BVH_MEDIA_TYPE)

    @api.patch("/sessions/{sid}/clips/{cid}/keytimes", tags=["clips"], summary="Override a clip's key times",
               description="Replace the detected stances (SS, MS, ES per foot, in frames); the phases and the "
                           "loop cycle are recomputed from them. `{\"stances\": null}` goes back to detection.",
               response_model=Clip, responses={**ok(Clip), **problems(401, 404, 415, 422, 503)})
    async def patch_keytimes(session: SessionRow, _: Annotated[None, Depends(require_json)], cid: str,
                             patch: Annotated[KeytimesPatch, Body()]) -> Response:
        row = clip_row(session["id"], cid)
        stances = None if patch.stances is None else [s.model_dump(exclude_none=True) for s in patch.stances]
        frames = json.loads(row["info"]).get("frames", 0)
        for index, stance in enumerate(stances or []):
            if stance["es"] > frames:
                raise _invalid(["body", "stances", str(index), "es"],
                               f"frame {stance['es']} is past the end of the clip ({frames} frames)")
        try:
            data = await run_in_threadpool(store.blobs.get, store.clip_key(session["id"], cid))
        except BlobMissing:
            raise ApiError("not-found", f"the BVH file of clip {cid} is missing from the store") from None
        _, analysis = await ctx.analyser.describe(data, row["name"], _loads(row["roles"]), stances)
        await run_in_threadpool(store.update_clip_analysis, session["id"], cid, analysis, stances)
        return json_response(clip_json(clip_row(session["id"], cid)))

    @api.delete("/sessions/{sid}/clips/{cid}", tags=["clips"], status_code=204, summary="Delete a clip",
                response_class=Response, responses={204: {"description": "Deleted"}, **problems(401, 404, 422)})
    def delete_clip(session: SessionRow, cid: str) -> Response:
        clip_row(session["id"], cid)
        store.delete_clip(session["id"], cid)
        ctx.derived.forget(session["id"], cid)
        return Response(status_code=204)

    @api.post("/sessions/{sid}/jobs", tags=["jobs"], status_code=202, summary="Start a job",
              description="Starts a `cycle`, `transfer` or `synthesize` job on clips of the session (named by "
                          "id). Poll the job at the URL in `Location`. Every parameter and the job's budget (output "
                          "frames, path length and points, schedule cycles, stretch factors, blend sources) are "
                          "checked first: a job past a limit, or one its clips cannot run (no loop cycle), is a 422 "
                          "naming the figure and the limit. A running job has a wall-time and a memory limit.",
              response_model=JobAccepted,
              responses={**ok(JobAccepted, 202, "Queued", headers={"Location": {
                  "description": "URL of the job", "schema": {"type": "string"}}}),
                  **problems(401, 404, 409, 415, 422, 429)})
    def create_job(session: SessionRow, _: Annotated[None, Depends(require_json)],
                   job: Annotated[JobRequest, Body()], idempotency_key: IdempotencyKey = None) -> Response:
        request_print = fingerprint(job.model_dump(mode="json", exclude_none=True))
        with idempotent(store, session["id"], "jobs", idempotency_key, request_print) as slot:
            return slot.replay or slot.keep(start_job(session["id"], job))

    def start_job(session_id: str, job: JobRequest) -> Response:
        """Check the job's clips and the session's limit, queue it; the 202 answer."""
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
        named = [job.input] + [s["clip"] for s in sources] + run.get("timing_clips", [])
        rows = {clip_id: clip_row(session_id, clip_id) for clip_id in dict.fromkeys(named)}
        try:  # every parameter and the job's cost are checked now: a job past its budget is never queued
            check_job(job, sources, rows, budget)
        except OverBudget as error:
            raise _invalid(error.loc, str(error)) from None
        input_name = rows[job.input]["name"]
        job_id = new_id("j")
        try:  # counted and inserted in one transaction with the session row locked: holds across API processes
            store.add_job(settings.max_jobs_in_flight, job_id=job_id, session_id=session_id, kind=job.kind,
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

    @api.get("/sessions/{sid}/jobs", tags=["jobs"], summary="List the jobs", response_model=JobList,
             description=f"Oldest first, {DEFAULT_PAGE_SIZE} per page unless `limit` says (at most "
                         f"{MAX_PAGE_SIZE}); `next` is the URL of the next page.",
             responses={**ok(JobList, headers=LINK_HEADER), **problems(401, 404, 422)})
    def list_jobs(request: Request, session: SessionRow, limit: Limit = DEFAULT_PAGE_SIZE,
                  offset: Offset = 0) -> Response:
        rows = store.list_jobs(session["id"], limit + 1, offset)
        return page_response(request, [job_document(row) for row in rows], limit, offset)

    @api.get("/sessions/{sid}/jobs/{jid}", tags=["jobs"], summary="Get a job's status and progress",
             response_model=Job, responses={**ok(Job), **problems(401, 404, 422)})
    async def get_job(session: SessionRow, jid: str) -> Response:
        return json_response(job_document(job_row(session["id"], jid)))

    def finished_job(session_id: str, job_id: str) -> Mapping:
        row = job_row(session_id, job_id)
        if row["status"] != "succeeded":
            state = f"failed: {row['error']}" if row["status"] == "failed" else row["status"]
            raise ApiError("job-not-finished", f"job {job_id} is {state}; the result is there once it succeeded")
        return row

    @api.get("/sessions/{sid}/jobs/{jid}/result", tags=["jobs"], summary="Download a job's result BVH",
             response_class=Response, responses={**bvh_response("The result BVH"), **problems(401, 404, 409, 422)})
    async def get_job_result(request: Request, session: SessionRow, jid: str, layout: BvhLayout = "source") -> Response:
        row = finished_job(session["id"], jid)
        name = f"{row['result_name'] or jid}.bvh"
        if layout == "source":
            return bvh_file(request, store, store.result_key(session["id"], jid), name,
                            row["finished_at"] or row["created_at"])
        path = store.result_path(session["id"], jid)
        if not path.is_file():
            raise ApiError("not-found", f"the result file of job {jid} is missing")
        path = await ctx.derived.bvh_in_layout(path, session["id"], jid, row["result_name"] or jid, layout)
        return immutable_download(request, path, filename=name, media_type=BVH_MEDIA_TYPE)

    @api.get("/sessions/{sid}/jobs/{jid}/report", tags=["jobs"], summary="Get a job's report",
             response_model=JobReport, responses={**ok(JobReport), **problems(401, 404, 409, 422)})
    def get_job_report(session: SessionRow, jid: str) -> dict:
        return _loads(finished_job(session["id"], jid)["report"]) or {}

    @api.delete("/sessions/{sid}/jobs/{jid}", tags=["jobs"], summary="Cancel a job",
                description="Cancels a queued or running job (a running job stops at its next progress step, "
                            "or its worker process is stopped within a second; its result is discarded). "
                            "Cancelling a cancelled job is a no-op; a finished job gives 409.",
                response_model=Job, responses={**ok(Job), **problems(401, 404, 409, 422)})
    def cancel_job(session: SessionRow, jid: str) -> dict:
        row = job_row(session["id"], jid)
        if row["status"] in IN_FLIGHT and store.finish_job(jid, "cancelled"):
            ctx.runner.cancel(jid)
        row = job_row(session["id"], jid)
        if row["status"] in ("succeeded", "failed"):
            raise ApiError("job-finished", f"job {jid} already {row['status']}: there is nothing to cancel")
        return job_document(row)

    app.include_router(api)
    app.include_router(plot_routes(ctx, SessionRow, problems))

    def openapi() -> dict:
        if app.openapi_schema is None:
            schema = get_openapi(title=app.title, version=app.version, summary=app.summary,
                                 description=app.description, routes=app.routes, servers=SERVERS)
            components = schema.setdefault("components", {}).setdefault("schemas", {})
            components["Problem"] = Problem.model_json_schema(ref_template="#/components/schemas/{model}")
            app.openapi_schema = schema
        return app.openapi_schema

    app.openapi = openapi
    return app


def _text(value: Any) -> str | None:
    return value if isinstance(value, str) and value else None
