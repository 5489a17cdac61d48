"""Starting the service: `serve(host, port, data_dir)` (what `locomotion serve` calls)."""
from __future__ import annotations

import logging
import os

import uvicorn

from .app import create_app
from .config import Settings


def serve(host: str = "127.0.0.1", port: int = 8000, data_dir: str | os.PathLike | None = None) -> None:
    """Run the API with uvicorn until interrupted; `data_dir` falls back to LOCOMOTION_DATA_DIR, then ./var."""
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    settings = Settings.from_env(data_dir=data_dir)
    # One process: the job pool, the SQLite writer and the data-directory lock belong to it.
    uvicorn.run(create_app(settings), host=host, port=int(port), workers=1, proxy_headers=False,
                server_header=False, timeout_graceful_shutdown=5)
