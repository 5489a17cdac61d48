"""Limit/offset pages of the list routes, with the next page's URL in `next` and a `Link` header."""
from __future__ import annotations

import json
from typing import Annotated, Any
from urllib.parse import urlencode

from fastapi import Query
from starlette.requests import Request
from starlette.responses import Response

MAX_PAGE_SIZE = 1000
DEFAULT_PAGE_SIZE = 100

Limit = Annotated[int, Query(ge=1, le=MAX_PAGE_SIZE, description=f"items per page (at most {MAX_PAGE_SIZE})")]
Offset = Annotated[int, Query(ge=0, le=10_000_000, description="items to skip: the next page's offset is in `next`")]
LINK_HEADER = {"Link": {"description": "`<next page URL>; rel=\"next\"` when there is a next page",
                        "schema": {"type": "string"}}}


def page_response(request: Request, items: list[Any], limit: int, offset: int) -> Response:
    """`items` were read with limit + 1 rows: the page is the first `limit`, and a next page exists if more came."""
    body: dict[str, Any] = {"items": items[:limit]}
    headers = {}
    if len(items) > limit:
        query = {**request.query_params, "limit": str(limit), "offset": str(offset + limit)}
        body["next"] = f"{request.url.path}?{urlencode(query)}"
        headers["Link"] = f'<{body["next"]}>; rel="next"'
    return Response(json.dumps(body, separators=(",", ":")).encode(), headers=headers, media_type="application/json")
