"""Starting the service: `serve(host, port, data_dir)` (what `locomotion serve` calls)."""
from __future__ import annotations

import fcntl
import logging
import os

import uvicorn
from uvicorn.protocols.http.httptools_impl import HttpToolsProtocol

from .app import create_app
from .config import MissingExtra, Settings

HEAD_SLACK = 4  # the protocol stops reading a head this many times over the header limit


def bounded_head_protocol(max_header_bytes: int) -> type:
    """uvicorn's httptools protocol, closing a connection whose request head (request line and
    headers) passes HEAD_SLACK x the header limit before it is complete: a 10 MB header is not
    read into memory. Smaller heads over the limit get the app's 431 problem document."""
    cap = HEAD_SLACK * max_header_bytes

    class BoundedHeadProtocol(HttpToolsProtocol):
        _head_bytes = 0
        _in_head = True

        def on_message_begin(self) -> None:
            super().on_message_begin()
            self._in_head = True

        def on_headers_complete(self) -> None:
            self._in_head = False
            self._head_bytes = 0
            super().on_headers_complete()

        def data_received(self, data: bytes) -> None:
            if self._in_head:
                # Count what was fed before this chunk: the chunk that completes a head may carry a body.
                if self._head_bytes > cap:
                    message = b"request head too large"
                    self.transport.write(b"HTTP/1.1 431 Request Header Fields Too Large\r\ncontent-type: "
                                         b"text/plain\r\nconnection: close\r\ncontent-length: "
                                         + str(len(message)).encode() + b"\r\n\r\n" + message)
                    self.transport.close()
                    return
                self._head_bytes += len(data)
            super().data_received(data)

    return BoundedHeadProtocol


def serve(host: str = "127.0.0.1", port: int = 8000, data_dir: str | os.PathLike | None = None) -> None:
    """Run the API with uvicorn until interrupted; `data_dir` falls back to LOCOMOTION_DATA_DIR, then ./var."""
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    try:
        settings = Settings.from_env(data_dir=data_dir)
    except ValueError as error:  # a LOCOMOTION_* variable that is not a number
        raise SystemExit(f"locomotion serve: {error}") from None
    if not settings.shared:
        _check_data_dir(settings)
    # One process: the job pool, the SQLite writer and the data-directory lock belong to it. With a shared
    # database, start more `locomotion serve` processes (on any machines) instead.
    try:
        app = create_app(settings)
    except MissingExtra as error:  # PostgreSQL or a broker configured without the distributed extra
        raise SystemExit(f"locomotion serve: {error}") from None
    uvicorn.run(app, host=host, port=int(port), workers=1, proxy_headers=False,
                server_header=False, timeout_graceful_shutdown=3,
                http=bounded_head_protocol(settings.max_header_bytes))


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
