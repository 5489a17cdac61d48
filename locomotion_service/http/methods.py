"""HTTP methods per resource: complete `Allow` on 405, OPTIONS answered, HEAD wherever GET is.

FastAPI registers one route per method, and Starlette's router answers a method it has no route
for with the `Allow` of the first route whose path matched (so `/clips` said `POST` alone), and
OPTIONS and HEAD with 405. This middleware looks at every route whose path matches first:
an unknown method is a 405 problem listing them all, OPTIONS is a 204 with that list, and HEAD
runs the GET route with the body dropped (the route sees `scope["head_request"]`, so a download
can skip reading its file).
"""
from __future__ import annotations

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from .problems import PROBLEM_TYPES, problem_response, problem_type

ALWAYS = ("OPTIONS",)


def flat_routes(routes):
    """The routes one by one, routers included with FastAPI >= 0.130's lazy `_IncludedRouter` opened up."""
    for route in routes:
        candidates = getattr(route, "effective_candidates", None)
        if callable(candidates):
            yield from flat_routes(candidates())
        else:
            yield route


def allowed_methods(routes, path: str) -> set[str] | None:
    """Every method some route answers at `path`; None when no route matches (or a mount decides)."""
    methods: set[str] = set()
    matched = False
    for route in flat_routes(routes):
        regex = getattr(route, "path_regex", None)
        if regex is None or not regex.match(path):
            continue
        route_methods = getattr(route, "methods", None)
        if not route_methods:
            return None  # a mount or a catch-all route: let it answer
        matched = True
        methods |= set(route_methods)
    if not matched:
        return None
    if "GET" in methods:
        methods.add("HEAD")
    return methods | set(ALWAYS)


def allow_header(methods: set[str]) -> str:
    order = ["GET", "HEAD", "POST", "PUT", "PATCH", "DELETE", "OPTIONS"]
    return ", ".join(sorted(methods, key=lambda m: (order.index(m) if m in order else len(order), m)))


class MethodsMiddleware:
    """Pure ASGI middleware over the app's router (give it `app.router.routes`, read per request)."""

    def __init__(self, app: ASGIApp, routes):
        self.app = app
        self.routes = routes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        methods = allowed_methods(self.routes, scope["path"])
        method = scope["method"]
        if methods is None or (method in methods and method not in ("OPTIONS", "HEAD")):
            await self.app(scope, receive, send)
            return
        allow = allow_header(methods)
        if method == "OPTIONS":
            if "OPTIONS" in _route_methods(self.routes, scope["path"]):
                await self.app(scope, receive, send)
                return
            await _empty(send, 204, [(b"allow", allow.encode()), (b"content-length", b"0")])
            return
        if method == "HEAD" and "GET" in methods:
            if "HEAD" in _route_methods(self.routes, scope["path"]):
                await self.app(scope, receive, send)
                return
            await self.app({**scope, "method": "GET", "head_request": True}, receive, _without_body(send))
            return
        status, title = 405, PROBLEM_TYPES["method-not-allowed"][1]
        response = problem_response(status, title, f"{scope['path']} answers {allow}, not {method}",
                                    problem_type("method-not-allowed"), instance=scope["path"],
                                    headers={"Allow": allow})
        await response(scope, receive, send)


def _route_methods(routes, path: str) -> set[str]:
    out: set[str] = set()
    for route in flat_routes(routes):
        regex = getattr(route, "path_regex", None)
        if regex is not None and regex.match(path):
            out |= set(getattr(route, "methods", None) or ())
    return out


def _without_body(send: Send) -> Send:
    async def send_headers_only(message: Message) -> None:
        if message["type"] == "http.response.body":
            if message.get("more_body", False):
                return
            message = {"type": "http.response.body", "body": b"", "more_body": False}
        await send(message)
    return send_headers_only


async def _empty(send: Send, status: int, headers: list[tuple[bytes, bytes]]) -> None:
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": b""})
