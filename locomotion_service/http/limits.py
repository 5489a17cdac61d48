"""Request body limit: 413 from Content-Length before any of the body is read, or as soon as a
streamed (chunked) body passes the limit."""
from __future__ import annotations

from starlette.exceptions import HTTPException
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from .problems import PROBLEM_TYPES, problem_response, problem_type


def _too_large(limit: int) -> str:
    return f"the request body is over the limit of {limit} bytes"


class BodyLimitMiddleware:
    """Pure ASGI middleware, so it sees the body as it arrives (nothing is buffered here)."""

    def __init__(self, app: ASGIApp, limit: int):
        self.app = app
        self.limit = limit

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = None
        for key, value in scope["headers"]:
            if key == b"content-length":
                try:
                    declared = int(value)
                except ValueError:
                    declared = None
        if declared is not None and declared > self.limit:
            status, title = 413, PROBLEM_TYPES["payload-too-large"][1]
            response = problem_response(status, title, _too_large(self.limit), problem_type("payload-too-large"),
                                        instance=scope.get("path"), headers={"Connection": "close"})
            await response(scope, receive, send)
            return
        received = 0

        async def limited_receive() -> Message:
            nonlocal received
            message = await receive()
            if message["type"] == "http.request":
                received += len(message.get("body", b""))
                if received > self.limit:
                    # Starlette/FastAPI re-raise HTTPException from body reading; the handler makes it a problem.
                    raise HTTPException(413, _too_large(self.limit))
            return message

        await self.app(scope, limited_receive, send)


class HeaderLimitMiddleware:
    """431 when the request's headers together pass `limit` bytes, before any route reads (or hashes) them.

    The server's protocol (locomotion_service.server) stops reading a head far past the limit; this answers
    the ones that arrived with a problem document."""

    def __init__(self, app: ASGIApp, limit: int):
        self.app = app
        self.limit = limit

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] == "http":
            size = sum(len(name) + len(value) + 4 for name, value in scope["headers"])
            if size > self.limit:
                response = problem_response(431, PROBLEM_TYPES["headers-too-large"][1],
                                            f"the request headers are {size} bytes, over the limit of {self.limit}",
                                            problem_type("headers-too-large"), instance=scope.get("path"),
                                            headers={"Connection": "close"})
                await response(scope, receive, send)
                return
        await self.app(scope, receive, send)
