"""CORS: let pages from the configured origins (LOCOMOTION_CORS_ORIGINS) call the API."""
from __future__ import annotations

from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware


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
