"""GET /healthz: the liveness check (and a few figures)."""
from __future__ import annotations

from fastapi import APIRouter

from .. import __version__
from ..deps import Ctx
from ..models import Health
from .openapi import ok

router = APIRouter(tags=["service"])


@router.get("/healthz", summary="Liveness check", response_model=Health, responses=ok(Health))
def healthz(ctx: Ctx) -> dict:
    running = ctx.store.count_running()
    return {"status": "ok", "version": __version__, "workers": ctx.settings.workers, "jobs_running": running,
            "examples": len(ctx.examples)}
