"""Request media types: a body the route cannot read is a 415 problem naming what it takes."""
from __future__ import annotations

from fastapi import Request

from .problems import ApiError

JSON = "application/json"
MULTIPART = "multipart/form-data"
# A raw BVH body: BVH has no registered media type, so the generic ones (and none at all) are taken.
RAW_BVH = ("application/octet-stream", "text/plain", "application/x-bvh", "text/x-bvh")
CLIP_BODIES = (MULTIPART, *RAW_BVH, JSON)


def media_type(request: Request) -> str:
    """The body's media type without parameters, lower case ("" when there is no Content-Type)."""
    return request.headers.get("content-type", "").split(";", 1)[0].strip().lower()


def unsupported(found: str, accepted: tuple[str, ...], header: str = "Accept-Post") -> ApiError:
    return ApiError("unsupported-media-type", f"the body is {found or 'of no declared media type'}; this route "
                    f"reads {', '.join(accepted)}", headers={header: ", ".join(accepted)})


def check_clip_body(request: Request) -> str:
    """The media type of a clip upload, or a 415 problem when it is none the route reads."""
    found = media_type(request)
    if found and found not in CLIP_BODIES:
        raise unsupported(found, CLIP_BODIES)
    return found


def require_json(request: Request) -> None:
    """A dependency for routes with a JSON body: any other declared media type is a 415 problem."""
    found = media_type(request)
    if found and found != JSON and not found.endswith("+json"):
        raise unsupported(found, (JSON,), "Accept-Patch" if request.method == "PATCH" else "Accept-Post")
