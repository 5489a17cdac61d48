"""Downloads of immutable content (a stored file or bytes made once): cacheable, conditional, resumable.

`immutable_download(request, content, filename=...)` answers with ETag, Last-Modified,
Cache-Control and Content-Disposition; If-None-Match / If-Modified-Since give 304, a single
`Range: bytes=...` gives 206 (an unsatisfiable one a 416 problem), If-Range is honoured, and a
HEAD request gets the headers alone. Content at these URLs never changes (ids are never reused),
so the answer may be cached for a year by the caller's own cache (`private`: the routes need a token).
"""
from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from datetime import datetime, timezone
from email.utils import format_datetime, parsedate_to_datetime
from pathlib import Path
from urllib.parse import quote

import anyio
from starlette.requests import Request
from starlette.responses import Response, StreamingResponse

from .problems import ApiError

BINARY_MEDIA_TYPE = "application/octet-stream"
CACHE_CONTROL = "private, max-age=31536000, immutable"
CHUNK = 256 * 1024
SMALL_FILE = 1 << 20  # files up to this size are read at once; bigger ones are streamed from a thread


def content_disposition(filename: str) -> str:
    """`attachment` with the file name; non-ASCII names go in RFC 6266 `filename*` (with an ASCII fallback)."""
    quoted = quote(filename)
    if quoted == filename:
        return f'attachment; filename="{filename}"'
    fallback = "".join(ch if ch.isascii() and ch.isprintable() and ch not in '"\\' else "_" for ch in filename)
    return f"attachment; filename=\"{fallback}\"; filename*=utf-8''{quoted}"


@dataclass(frozen=True)
class _Validators:
    size: int
    etag: str
    modified: float


def _validators(content: Path | bytes, etag: str | None, modified: float | None) -> _Validators:
    if isinstance(content, (bytes, bytearray, memoryview)):
        tag = etag or hashlib.sha256(content).hexdigest()[:32]
        return _Validators(len(content), f'"{tag}"', modified if modified is not None else 0.0)
    try:
        stat = os.stat(content)
    except FileNotFoundError:
        raise ApiError("not-found", f"the file {Path(content).name} is missing from the data directory") from None
    # Files are written once (temporary file + rename), so inode, size and mtime name the content.
    tag = etag or f"{stat.st_ino:x}-{stat.st_size:x}-{stat.st_mtime_ns:x}"
    return _Validators(stat.st_size, f'"{tag}"', modified if modified is not None else stat.st_mtime)


def _etag_matches(header: str, etag: str) -> bool:
    """If-None-Match uses the weak comparison: W/"x" matches "x"."""
    if header.strip() == "*":
        return True
    bare = etag.removeprefix("W/")
    return any(candidate.strip().removeprefix("W/") == bare for candidate in header.split(","))


def _not_modified_since(header: str, modified: float) -> bool:
    try:
        since = parsedate_to_datetime(header).timestamp()
    except (TypeError, ValueError, IndexError):
        return False
    return int(modified) <= since


def _range(header: str, size: int) -> tuple[int, int] | None:
    """The single byte range asked for, as (first, last) inclusive; None means 'send it all'.

    Several ranges, or a range in another unit, are answered with the whole content (RFC 9110
    lets a server ignore Range); a well-formed range that starts past the end is a 416."""
    unit, _, spec = header.partition("=")
    if unit.strip().lower() != "bytes" or "," in spec:
        return None
    first_text, dash, last_text = spec.strip().partition("-")
    if not dash:
        return None
    try:
        if first_text == "":  # suffix range: the last N bytes
            length = int(last_text)
            if length <= 0:
                raise _unsatisfiable(size)
            return max(size - length, 0), size - 1
        first = int(first_text)
        last = int(last_text) if last_text else None
    except ValueError:
        return None
    if first < 0 or (last is not None and last < first):
        return None  # not a valid range: ignored
    if first >= size:
        raise _unsatisfiable(size)
    return first, size - 1 if last is None else min(last, size - 1)


def _unsatisfiable(size: int) -> ApiError:
    return ApiError("range-not-satisfiable", f"the content is {size} bytes long; the range asked for is "
                    "outside it", headers={"Content-Range": f"bytes */{size}"})


def _if_range_holds(header: str | None, validators: _Validators) -> bool:
    if header is None:
        return True
    header = header.strip()
    if header.startswith(('"', "W/")):
        return not header.startswith("W/") and header == validators.etag  # If-Range needs a strong match
    return _not_modified_since(header, validators.modified) and not _not_modified_since(
        header, validators.modified + 1)  # the date must be the exact Last-Modified


async def _file_chunks(path: Path, first: int, length: int):
    async with await anyio.open_file(path, "rb") as handle:
        await handle.seek(first)
        remaining = length
        while remaining > 0:
            chunk = await handle.read(min(CHUNK, remaining))
            if not chunk:
                break
            remaining -= len(chunk)
            yield chunk


def immutable_download(request: Request, content: Path | bytes, *, filename: str,
                       media_type: str = BINARY_MEDIA_TYPE, etag: str | None = None,
                       last_modified: float | None = None) -> Response:
    """Serve `content` (a file path or the bytes themselves) as a cacheable, resumable attachment.

    `etag` (without quotes) and `last_modified` (epoch seconds) default to the file's identity and
    mtime, or to a hash of the bytes; give them when the caller knows better (e.g. a plot's inputs)."""
    validators = _validators(content, etag, last_modified)
    headers = {"ETag": validators.etag, "Cache-Control": CACHE_CONTROL, "Accept-Ranges": "bytes",
               "Content-Disposition": content_disposition(filename)}
    if validators.modified:
        headers["Last-Modified"] = format_datetime(_utc(validators.modified), usegmt=True)
    if_none_match = request.headers.get("if-none-match")
    if if_none_match is not None:
        if _etag_matches(if_none_match, validators.etag):
            return Response(status_code=304, headers=headers)
    elif validators.modified and _not_modified_since(request.headers.get("if-modified-since") or "",
                                                     validators.modified):
        return Response(status_code=304, headers=headers)
    first, last, status = 0, validators.size - 1, 200
    range_header = request.headers.get("range")
    if range_header and validators.size > 0 and _if_range_holds(request.headers.get("if-range"), validators):
        chosen = _range(range_header, validators.size)
        if chosen is not None:
            first, last = chosen
            status = 206
            headers["Content-Range"] = f"bytes {first}-{last}/{validators.size}"
    length = max(last - first + 1, 0)
    headers["Content-Length"] = str(length)
    if request.method == "HEAD" or request.scope.get("head_request"):
        return Response(status_code=status, headers=headers, media_type=media_type)
    if isinstance(content, (bytes, bytearray, memoryview)):
        return Response(bytes(content[first:last + 1]), status_code=status, headers=headers, media_type=media_type)
    if length <= SMALL_FILE:
        with open(content, "rb") as handle:
            handle.seek(first)
            return Response(handle.read(length), status_code=status, headers=headers, media_type=media_type)
    return StreamingResponse(_file_chunks(Path(content), first, length), status_code=status, headers=headers,
                             media_type=media_type)


def _utc(seconds: float) -> datetime:
    return datetime.fromtimestamp(int(seconds), tz=timezone.utc)


def download_responses(description: str, example: str | bytes, media_type: str = BINARY_MEDIA_TYPE) -> dict:
    """OpenAPI responses of an immutable download: 200 (binary), 206 (a byte range) and 304."""
    text = example.decode() if isinstance(example, bytes) else example
    common = {name: {"description": what, "schema": {"type": "string"}} for name, what in (
        ("ETag", "strong validator of the content (send it back as If-None-Match or If-Range)"),
        ("Last-Modified", "when the content was made"),
        ("Cache-Control", CACHE_CONTROL),
        ("Accept-Ranges", "bytes"),
        ("Content-Disposition", 'attachment; filename="<name>"'))}
    body = {media_type: {"schema": {"type": "string", "format": "binary"}, "example": text}}
    return {
        200: {"description": description, "content": body, "headers": common},
        206: {"description": "The byte range asked for with `Range: bytes=first-last`", "content": body,
              "headers": {**common, "Content-Range": {"description": "bytes first-last/size",
                                                       "schema": {"type": "string"}}}},
        304: {"description": "Not modified: the If-None-Match ETag (or If-Modified-Since date) is current",
              "headers": {"ETag": common["ETag"], "Cache-Control": common["Cache-Control"]}},
    }
