"""What the routes answer with: JSON bodies written once (no response-model round trip), timestamps
as pydantic writes them, and BVH downloads from the store."""
from __future__ import annotations

import json
from datetime import datetime, timezone
from typing import Any

from fastapi import Request, Response

from ..http.downloads import BINARY_MEDIA_TYPE, immutable_download
from ..http.problems import ApiError
from ..storage.store import BlobMissing, Store

BVH_MEDIA_TYPE = BINARY_MEDIA_TYPE  # BVH has no registered media type; clients want bytes


def timestamp(seconds: float | None) -> datetime | None:
    return None if seconds is None else datetime.fromtimestamp(seconds, tz=timezone.utc)


def iso(seconds: float | None) -> str | None:
    """UTC timestamp as pydantic writes it (2024-05-01T12:00:00.123456Z)."""
    return None if seconds is None else timestamp(seconds).isoformat().replace("+00:00", "Z")


def loads(text: str | None) -> Any:
    return json.loads(text) if text else None


def json_response(body: bytes | dict, status: int = 200, headers: dict | None = None) -> Response:
    if isinstance(body, dict):
        body = json.dumps(body, separators=(",", ":")).encode()
    return Response(body, status_code=status, headers=headers, media_type="application/json")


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
