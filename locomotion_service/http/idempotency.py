"""Idempotency-Key on creating routes: a retry with the same key and request gets the first answer.

The key is scoped to the session and the route. The first request claims it (a row without an
answer); its answer is stored when it succeeds, and a later request with the same key and the
same request (by `fingerprint`) gets that answer again, marked `Idempotent-Replayed: true`. The
same key with another request is a 422 problem; while the first request is still being processed
a retry gets a 409 problem. A request that fails frees its key, so it can be retried. Keys live as
long as their session (the rows go with it). A claim left by a server killed mid-request is
taken over after ABANDONED_SECONDS.
"""
from __future__ import annotations

import hashlib
import json
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator

from sqlalchemy import delete, insert, select, update
from starlette.responses import Response

from ..storage.db import idempotency_keys as keys
from .problems import ApiError
from ..storage.store import Store

MAX_KEY_LENGTH = 255
ABANDONED_SECONDS = 600.0
KEPT_HEADERS = ("location", "content-type")
HEADER_DESCRIPTION = ("Any unique string (a UUID) of at most 255 characters: a retry with the same key and the "
                      "same request gets the first answer (with `Idempotent-Replayed: true`) instead of creating "
                      "a second object; the same key with another request is a 422 problem. Keys are kept for "
                      "the session's lifetime.")


def fingerprint(*parts: Any) -> str:
    """A hash naming a request by what it means (bytes by their hash; JSON with sorted keys)."""
    digest = hashlib.sha256()
    for part in parts:
        if isinstance(part, (bytes, bytearray, memoryview)):
            digest.update(b"b" + hashlib.sha256(part).digest())
        else:
            digest.update(b"j" + json.dumps(part, sort_keys=True, separators=(",", ":")).encode())
    return digest.hexdigest()


@dataclass
class Slot:
    """What the route does with a key: answer `replay` as it is, or `keep` its own answer."""

    replay: Response | None = None
    _keep: Callable[[Response], None] | None = field(default=None, repr=False)
    kept: bool = False

    def keep(self, response: Response) -> Response:
        if self._keep is not None:
            self._keep(response)
            self.kept = True
        return response


def _check_key(key: str) -> None:
    if not key or len(key) > MAX_KEY_LENGTH or not key.isprintable() or not key.isascii():
        raise ApiError("validation-error", f"Idempotency-Key must be 1 to {MAX_KEY_LENGTH} printable ASCII "
                       "characters", errors=[{"loc": ["header", "Idempotency-Key"], "msg": "not a valid key",
                                              "type": "value_error"}])


@contextmanager
def idempotent(store: Store, session_id: str, scope: str, key: str | None, request_print: str) -> Iterator[Slot]:
    """Claim `key` for this request (see the module docstring); without a key, a no-op slot."""
    if key is None:
        yield Slot()
        return
    _check_key(key)
    now = time.time()
    this = (keys.c.session_id == session_id, keys.c.scope == scope, keys.c.key == key)
    with store.transaction() as db:
        store.lock_session(db, session_id)  # two API processes claiming the same key take turns
        found = db.execute(select(keys.c.fingerprint, keys.c.status, keys.c.headers, keys.c.body,
                                  keys.c.created_at).where(*this)).first()
        row = None if found is None else found._mapping
        abandoned = row is not None and row["status"] is None and now - row["created_at"] > ABANDONED_SECONDS
        if row is None or abandoned:
            db.execute(delete(keys).where(*this))
            db.execute(insert(keys).values(session_id=session_id, scope=scope, key=key, fingerprint=request_print,
                                           created_at=now))
    if row is not None and not abandoned:
        if row["fingerprint"] != request_print:
            raise ApiError("idempotency-key-reused", f"the Idempotency-Key {key!r} was used for another request "
                           "in this session; a retry must repeat the request exactly, a new request needs a new key")
        if row["status"] is None:
            raise ApiError("idempotency-key-in-use", f"a request with the Idempotency-Key {key!r} is still being "
                           "processed; retry in a moment", headers={"Retry-After": "1"})
        headers = {**json.loads(row["headers"]), "Idempotent-Replayed": "true"}
        yield Slot(replay=Response(row["body"], status_code=row["status"], headers=headers))
        return

    def keep(response: Response) -> None:
        kept = {k: v for k, v in response.headers.items() if k in KEPT_HEADERS}
        store.run(update(keys).where(*this).values(status=response.status_code, headers=json.dumps(kept),
                                                   body=bytes(response.body)))

    slot = Slot(_keep=keep)
    try:
        yield slot
    finally:
        if not slot.kept:  # the request failed (or answered without keeping): free the key for a retry
            store.run(delete(keys).where(*this, keys.c.status.is_(None)))
