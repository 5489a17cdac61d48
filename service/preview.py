"""The browser side of the service: the preview page, its static files, offline /docs and /redoc, CORS.

Everything the page and the docs load ships in `service/static/` (the vendored three.js,
Swagger UI and ReDoc are listed with their versions and hashes in `static/vendor/VENDORED*.json`),
so they work on a machine with no internet.
"""
from __future__ import annotations

from pathlib import Path

from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.responses import FileResponse, HTMLResponse, RedirectResponse
from fastapi.staticfiles import StaticFiles

STATIC_DIR = Path(__file__).resolve().parent / "static"
PAGE = STATIC_DIR / "preview" / "index.html"
VENDOR = "/static/vendor-docs"


def cors_origins(raw: str) -> list[str]:
    """Allowed origins from LOCOMOTION_CORS_ORIGINS: comma-separated, or '*'; empty means CORS off."""
    return [origin.strip().rstrip("/") for origin in raw.split(",") if origin.strip()]


def install_cors(app: FastAPI, raw_origins: str) -> None:
    """Let pages from these origins call the API (bearer tokens, no cookies); nothing when empty."""
    origins = cors_origins(raw_origins)
    if origins:
        app.add_middleware(CORSMiddleware, allow_origins=origins, allow_methods=["*"],
                           allow_headers=["Authorization", "Content-Type", "If-None-Match", "Range"],
                           expose_headers=["Location", "ETag", "Content-Disposition", "Retry-After"],
                           allow_credentials=False, max_age=600)


def install_pages(app: FastAPI) -> None:
    """Mount /static and add the preview page (/ and /app) and the offline /docs and /redoc pages."""
    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")

    @app.get("/", include_in_schema=False)
    def preview_page() -> FileResponse:
        return FileResponse(PAGE, media_type="text/html; charset=utf-8", headers={"Cache-Control": "no-cache"})

    @app.get("/app", include_in_schema=False)
    def preview_app() -> RedirectResponse:
        return RedirectResponse("/", status_code=308)

    @app.get("/docs", include_in_schema=False)
    def swagger_ui() -> HTMLResponse:
        return get_swagger_ui_html(openapi_url=app.openapi_url, title=f"{app.title} - API docs",
                                   swagger_js_url=f"{VENDOR}/swagger-ui/swagger-ui-bundle.js",
                                   swagger_css_url=f"{VENDOR}/swagger-ui/swagger-ui.css",
                                   swagger_favicon_url=f"{VENDOR}/swagger-ui/favicon-32x32.png")

    @app.get("/redoc", include_in_schema=False)
    def redoc() -> HTMLResponse:
        return get_redoc_html(openapi_url=app.openapi_url, title=f"{app.title} - ReDoc",
                              redoc_js_url=f"{VENDOR}/redoc/redoc.standalone.js",
                              redoc_favicon_url=f"{VENDOR}/swagger-ui/favicon-32x32.png", with_google_fonts=False)
