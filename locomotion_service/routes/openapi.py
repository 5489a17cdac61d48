"""The OpenAPI side of the routes: the documented problem answers (`problems()`), JSON successes
(`ok()`), BVH downloads (`bvh_response()`), the examples, and the app's document (`openapi_document`,
with the Problem schema and the servers)."""
from __future__ import annotations

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi

from ..http.downloads import download_responses
from ..http.problems import PROBLEM_MEDIA_TYPE
from ..models import ClipFromJob, Problem
from .responses import BVH_MEDIA_TYPE

BVH_EXAMPLE = ("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 90 0\n  CHANNELS 6 Xposition Yposition Zposition Zrotation "
               "Xrotation Yrotation\n  ...\n}\nMOTION\nFrames: 120\nFrame Time: 0.0333333\n0 90 0 0 0 0 ...\n")

PROBLEM_EXAMPLES = {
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
        description, example = PROBLEM_EXAMPLES[status]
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
    return {**download_responses(description, BVH_EXAMPLE, BVH_MEDIA_TYPE), **problems(416)}


LOCATION = {"Location": {"description": "URL of the new object", "schema": {"type": "string"}}}

UPLOAD_BODY = {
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
        "application/octet-stream": {"schema": {"type": "string", "format": "binary"}, "example": BVH_EXAMPLE},
        "application/json": {"schema": ClipFromJob.model_json_schema(),
                             "example": ClipFromJob.model_config["json_schema_extra"]["examples"][0]},
    },
}


SERVERS = [{"url": "/", "description": "the server that serves this document"},
           {"url": "http://127.0.0.1:8000", "description": "`make run` / `locomotion serve` on this machine"}]


def openapi_document(app: FastAPI) -> dict:
    """The app's OpenAPI document (made once): its routes, the servers and the Problem schema."""
    if app.openapi_schema is None:
        schema = get_openapi(title=app.title, version=app.version, summary=app.summary,
                             description=app.description, routes=app.routes, servers=SERVERS)
        components = schema.setdefault("components", {}).setdefault("schemas", {})
        components["Problem"] = Problem.model_json_schema(ref_template="#/components/schemas/{model}")
        app.openapi_schema = schema
    return app.openapi_schema
