"""The pages outside the API (not in the OpenAPI document, which they document or serve):
GET /problems and /problems/{name}, the pages problem `type` URIs resolve to (HTML by default, JSON
with `Accept: application/json`); the preview page (/ and /app); the offline /docs and /redoc; /static.

A problem document's `type` is `/problems/<name>`, relative to the API's base URL; these pages say
what the problem means and what to do about it. Everything the preview page and the docs load ships
in `locomotion_service/static/` (the vendored three.js, Swagger UI and ReDoc are listed with their versions and
hashes in `static/vendor/VENDORED*.json`), so they work on a machine with no internet.
"""
from __future__ import annotations

import html
from pathlib import Path

from fastapi import APIRouter, FastAPI, Request
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, RedirectResponse
from fastapi.staticfiles import StaticFiles

from ..http.problems import PROBLEM_TYPES, ApiError, problem_type

STATIC_DIR = Path(__file__).resolve().parent.parent / "static"
PAGE = STATIC_DIR / "preview" / "index.html"
VENDOR = "/static/vendor-docs"

problem_router = APIRouter(include_in_schema=False)
preview_router = APIRouter(include_in_schema=False)

# What each problem means and how to fix it (a type without an entry gets its title alone).
EXPLANATIONS: dict[str, str] = {
    "invalid-bvh": "The upload could not be read as BVH. `detail` names the file, the line (also in `line`, "
                   "1-based) and what was wrong there: an unknown channel, a wrong count of values, a number "
                   "that is not finite, a missing MOTION section. Fix the file and upload it again.",
    "analysis-failed": "The BVH was read, but the clip cannot be analysed: the rig roles (pelvis, ankles, "
                       "...) could not be found, or a role given in `roles` names a joint the skeleton does "
                       "not have. Pass `roles` (a JSON object: role -> joint name) to name the joints.",
    "validation-error": "A parameter or the JSON body is not valid. `errors` lists each one with `loc` (where: "
                        "body, query or path, then the field) and `msg` (what is wrong).",
    "unauthorized": "The route needs the session's bearer token: send `Authorization: Bearer <token>` with the "
                    "token POST /v1/sessions gave. A token stops working when its session expires or is "
                    "deleted; create a new session then.",
    "not-found": "There is no such route, or the session, clip or job is not there (or belongs to another "
                 "session: objects of other sessions are never shown).",
    "payload-too-large": "The request body is over the server's upload limit (LOCOMOTION_MAX_UPLOAD_BYTES); "
                         "`detail` gives the limit. Send a smaller file.",
    "unsupported-media-type": "The body's Content-Type is not one the route reads. Clips are uploaded as "
                              "multipart/form-data (field `file`), as the raw BVH with application/octet-stream "
                              "or text/plain (and `?name=`), or as application/json `{\"from_job\": ...}`; "
                              "jobs and key-time edits are application/json. The `Accept-Post` or "
                              "`Accept-Patch` header lists what the route takes.",
    "too-many-sessions": "This client address created sessions faster than the server allows "
                         "(LOCOMOTION_SESSION_RATE_PER_MINUTE, in bursts of LOCOMOTION_SESSION_BURST). Reuse a "
                         "session, or wait the seconds in Retry-After.",
    "headers-too-large": "The request's headers together are over LOCOMOTION_MAX_HEADER_BYTES; a head far over "
                         "it is cut off unread. Send shorter headers (a session token is 43 characters).",
    "service-busy": "The upload queue is full (LOCOMOTION_UPLOAD_QUEUE uploads are being analysed or waiting), "
                    "or the server is stopping. Send the same request again after the seconds in Retry-After.",
    "too-many-jobs": "The session already has the maximum number of jobs queued or running "
                     "(LOCOMOTION_MAX_JOBS_IN_FLIGHT). Wait for one to finish (Retry-After says how long to "
                     "wait before trying again) or cancel one.",
    "clip-limit": "The session holds the maximum number of clips (LOCOMOTION_MAX_CLIPS_PER_SESSION). Delete "
                  "clips you no longer need, or start another session.",
    "job-not-finished": "The job has no result (yet): it is queued or running, or it failed or was cancelled. "
                        "Poll the job until its status is `succeeded`; a failed job's `error` says why.",
    "job-finished": "The job has already finished (succeeded or failed), so there is nothing to cancel.",
    "internal-error": "The server failed to handle the request. The error is in the server's log; nothing "
                      "stored was lost. Retrying may help; report it if it does not.",
    "bad-request": "The request could not be read: for example a multipart body that is cut short or "
                   "malformed, or JSON that does not parse.",
    "method-not-allowed": "The resource does not answer this HTTP method. The `Allow` header lists the ones it "
                          "answers (OPTIONS gives the same list).",
    "range-not-satisfiable": "The `Range` header asks for bytes past the end of the download. `Content-Range: "
                             "bytes */<size>` gives its size; ask for a range inside it, or for the whole file.",
    "idempotency-key-reused": "The `Idempotency-Key` was already used, in this session, for a request with "
                              "another body or other parameters. A retry must repeat the request exactly; a "
                              "new request needs a new key.",
    "idempotency-key-in-use": "A request with this `Idempotency-Key` is still being processed. Wait a moment "
                              "and retry: the retry then gets that request's answer.",
    "http-error": "An HTTP-level error without a more specific type; `status` and `detail` say what it was.",
}


def explanation(slug: str) -> dict:
    status, title = PROBLEM_TYPES[slug]
    return {"type": problem_type(slug), "name": slug, "title": title, "status": status,
            "description": EXPLANATIONS.get(slug, title + ".")}


def _wants_json(request: Request) -> bool:
    accept = request.headers.get("accept", "")
    return "json" in accept and "html" not in accept


def _page(title: str, body: str) -> HTMLResponse:
    return HTMLResponse(f"<!doctype html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{title}</title>"
                        f"</head><body>\n{body}\n</body></html>\n")


@problem_router.get("/problems")
def problem_index(request: Request):
    entries = [explanation(slug) for slug in PROBLEM_TYPES]
    if _wants_json(request):
        return JSONResponse({"items": entries})
    rows = "\n".join(f"<li><a href=\"{html.escape(e['type'])}\">{html.escape(e['name'])}</a> "
                     f"({e['status']}): {html.escape(e['title'])}</li>" for e in entries)
    return _page("locomotion API problem types", f"<h1>Problem types</h1>\n<p>Every error of the locomotion "
                 f"API is an RFC 9457 problem document whose <code>type</code> is one of these.</p>\n"
                 f"<ul>\n{rows}\n</ul>")


@problem_router.get("/problems/{name}")
def problem_page(name: str, request: Request):
    if name not in PROBLEM_TYPES:
        raise ApiError("not-found", f"no problem type {name!r}; GET /problems lists them")
    entry = explanation(name)
    if _wants_json(request):
        return JSONResponse(entry)
    return _page(html.escape(entry["title"]),
                 f"<h1>{html.escape(entry['title'])}</h1>\n<p>Problem type <code>{html.escape(entry['type'])}"
                 f"</code>, HTTP status {entry['status']}.</p>\n<p>{html.escape(entry['description'])}</p>\n"
                 f"<p><a href=\"/problems\">All problem types</a></p>")


def mount_static(app: FastAPI) -> None:
    """/static: the preview page's files and the vendored scripts, from the package."""
    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")


@preview_router.get("/")
def preview_page() -> FileResponse:
    return FileResponse(PAGE, media_type="text/html; charset=utf-8", headers={"Cache-Control": "no-cache"})


@preview_router.get("/app")
def preview_app() -> RedirectResponse:
    return RedirectResponse("/", status_code=308)


@preview_router.get("/docs")
def swagger_ui(request: Request) -> HTMLResponse:
    app = request.app
    return get_swagger_ui_html(openapi_url=app.openapi_url, title=f"{app.title} - API docs",
                               swagger_js_url=f"{VENDOR}/swagger-ui/swagger-ui-bundle.js",
                               swagger_css_url=f"{VENDOR}/swagger-ui/swagger-ui.css",
                               swagger_favicon_url=f"{VENDOR}/swagger-ui/favicon-32x32.png")


@preview_router.get("/redoc")
def redoc(request: Request) -> HTMLResponse:
    app = request.app
    return get_redoc_html(openapi_url=app.openapi_url, title=f"{app.title} - ReDoc",
                          redoc_js_url=f"{VENDOR}/redoc/redoc.standalone.js",
                          redoc_favicon_url=f"{VENDOR}/swagger-ui/favicon-32x32.png", with_google_fonts=False)
