"""Starting the service: `serve(host, port, data_dir)` (what `locomotion serve` calls)."""
from __future__ import annotations

import fcntl
import logging
import os

import uvicorn

from .app import create_app
from .config import Settings


def serve(host: str = "127.0.0.1", port: int = 8000, data_dir: str | os.PathLike | None = None) -> None:
    """Run the API with uvicorn until interrupted; `data_dir` falls back to LOCOMOTION_DATA_DIR, then ./var."""
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        settings = Settings.from_env(data_dir=data_dir)
    except ValueError as error:  # a LOCOMOTION_* variable that is not a number
        raise SystemExit(f"locomotion serve: {error}") from None
    _check_data_dir(settings)
    # One process: the job pool, the SQLite writer and the data-directory lock belong to it.
    uvicorn.run(create_app(settings), host=host, port=int(port), workers=1, proxy_headers=False,
                server_header=False, timeout_graceful_shutdown=5)


def _check_data_dir(settings: Settings) -> None:
    """Fail with one clear line when the data directory cannot be used (the app takes the lock itself)."""
    try:
        settings.data_dir.mkdir(parents=True, exist_ok=True)
        with open(settings.data_dir / "server.lock", "a") as lock:
            try:
                fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                raise SystemExit(f"locomotion serve: another server is using the data directory "
                                 f"{settings.data_dir}") from None
            fcntl.flock(lock, fcntl.LOCK_UN)
    except OSError as error:
        raise SystemExit(f"locomotion serve: cannot use the data directory {settings.data_dir}: "
                         f"{error.strerror}") from None
