"""RFC 9457 problem documents for every error the API gives (no stack traces in answers)."""
from __future__ import annotations

import logging
from http import HTTPStatus

from fastapi import FastAPI, Request
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

PROBLEM_MEDIA_TYPE = "application/problem+json"
log = logging.getLogger("locomotion_service")

# Problem type slug -> (status, title). Types are URI references relative to the API host.
PROBLEM_TYPES: dict[str, tuple[int, str]] = {
    "invalid-bvh": (422, "The upload is not valid BVH"),
    "analysis-failed": (422, "The clip cannot be analysed"),
    "validation-error": (422, "The request is not valid"),
    "unauthorized": (401, "Missing or invalid bearer token"),
    "not-found": (404, "Not found"),
    "payload-too-large": (413, "The request body is too large"),
    "unsupported-media-type": (415, "Unsupported media type"),
    "too-many-jobs": (429, "Too many jobs in flight"),
    "too-many-sessions": (429, "Too many new sessions from this client"),
    "headers-too-large": (431, "The request headers are too large"),
    "service-busy": (503, "The server is busy"),
    "clip-limit": (409, "The session holds the maximum number of clips"),
    "job-not-finished": (409, "The job has no result"),
    "job-finished": (409, "The job has already finished"),
    "unknown-plot": (404, "No such plot kind"),
    "plot-needs-report": (422, "This plot needs a job's report"),
    "plot-unavailable": (422, "The plot cannot be made"),
    "internal-error": (500, "Internal server error"),
    "bad-request": (400, "The request could not be read"),
    "method-not-allowed": (405, "Method not allowed"),
    "range-not-satisfiable": (416, "Range not satisfiable"),
    "idempotency-key-reused": (422, "The Idempotency-Key was used for another request"),
    "idempotency-key-in-use": (409, "A request with this Idempotency-Key is in progress"),
    "http-error": (400, "HTTP error"),
}
# The type of a framework error (Starlette/FastAPI HTTPException) by status; others are `http-error`.
STATUS_TYPES = {400: "bad-request", 401: "unauthorized", 404: "not-found", 405: "method-not-allowed",
                413: "payload-too-large", 415: "unsupported-media-type", 416: "range-not-satisfiable",
                500: "internal-error"}


def problem_type(slug: str) -> str:
    """The type URI: a reference relative to the API's base URL, where GET gives the page explaining it."""
    return f"/problems/{slug}"


class ApiError(Exception):
    """An error answered as a problem document; `extra` members are added to the document."""

    def __init__(self, slug: str, detail: str, status: int | None = None, headers: dict | None = None,
                 **extra):
        default_status, title = PROBLEM_TYPES[slug]
        self.slug = slug
        self.status = status or default_status
        self.title = title
        self.detail = detail
        self.headers = headers or {}
        self.extra = extra
        super().__init__(detail)


def problem_response(status: int, title: str, detail: str, type_: str = problem_type("http-error"),
                     instance: str | None = None, headers: dict | None = None, **extra) -> JSONResponse:
    body = {"type": type_, "title": title, "status": status, "detail": detail}
    if instance:
        body["instance"] = instance
    body.update({k: v for k, v in extra.items() if v is not None})
    return JSONResponse(jsonable_encoder(body), status_code=status, headers=headers,
                        media_type=PROBLEM_MEDIA_TYPE)


def _status_title(status: int) -> str:
    try:
        return HTTPStatus(status).phrase
    except ValueError:
        return "Error"


def _validation_errors(error: RequestValidationError) -> list[dict]:
    out = []
    for item in error.errors():
        out.append({"loc": [str(part) for part in item.get("loc", ())], "msg": str(item.get("msg", "")),
                    "type": str(item.get("type", ""))})
    return out


def invalid(loc: list[str], message: str) -> RequestValidationError:
    """A 422 validation problem at `loc` (["body", "stances", "0", "es"]) found by a route itself."""
    return RequestValidationError([{"loc": tuple(loc), "msg": message, "type": "value_error"}])


def install_handlers(app: FastAPI) -> None:
    """Route every error (ours, FastAPI's, BvhError, unexpected ones) to a problem document."""

    @app.exception_handler(ApiError)
    async def _api_error(request: Request, error: ApiError):
        return problem_response(error.status, error.title, error.detail, problem_type(error.slug),
                                instance=request.url.path, headers=error.headers, **error.extra)

    @app.exception_handler(StarletteHTTPException)
    async def _http_error(request: Request, error: StarletteHTTPException):
        slug = STATUS_TYPES.get(error.status_code)
        title = PROBLEM_TYPES[slug][1] if slug else _status_title(error.status_code)
        detail = error.detail if isinstance(error.detail, str) else title
        if error.status_code == 404 and detail == "Not Found":
            detail = f"no route {request.method} {request.url.path}"
        return problem_response(error.status_code, title, detail, problem_type(slug or "http-error"),
                                instance=request.url.path, headers=getattr(error, "headers", None))

    @app.exception_handler(RequestValidationError)
    async def _validation_error(request: Request, error: RequestValidationError):
        errors = _validation_errors(error)
        first = errors[0] if errors else {"loc": [], "msg": "invalid request"}
        where = ".".join(first["loc"]) or "request"
        detail = f"{where}: {first['msg']}" + (f" (and {len(errors) - 1} more)" if len(errors) > 1 else "")
        return problem_response(422, PROBLEM_TYPES["validation-error"][1], detail,
                                problem_type("validation-error"), instance=request.url.path, errors=errors)

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, error: Exception):
        log.exception("unhandled error on %s %s", request.method, request.url.path)
        return problem_response(500, PROBLEM_TYPES["internal-error"][1],
                                "the server failed to handle the request; the error is logged",
                                problem_type("internal-error"), instance=request.url.path)
