"""A per-client token bucket (for session creation): `rate` per minute, up to `burst` at once."""
from __future__ import annotations

import math
import threading
import time


class RateLimit:
    """`retry_after(client)` takes a token and returns 0, or the seconds until one is there (none taken)."""

    def __init__(self, rate_per_minute: float, burst: int, max_clients: int = 10000):
        self.rate = rate_per_minute / 60.0
        self.burst = max(1, burst)
        self.max_clients = max_clients
        self._buckets: dict[str, tuple[float, float]] = {}  # client -> (tokens, at)
        self._lock = threading.Lock()

    def retry_after(self, client: str, now: float | None = None) -> int:
        now = time.monotonic() if now is None else now
        with self._lock:
            tokens, at = self._buckets.get(client, (float(self.burst), now))
            tokens = min(float(self.burst), tokens + (now - at) * self.rate)
            if tokens >= 1.0:
                self._buckets[client] = (tokens - 1.0, now)
                if len(self._buckets) > self.max_clients:
                    self._forget_full(now)
                return 0
            self._buckets[client] = (tokens, now)
            return max(1, math.ceil((1.0 - tokens) / self.rate)) if self.rate > 0 else 3600

    def _forget_full(self, now: float) -> None:
        """Drop the clients whose bucket has refilled (they are as if never seen), bounding memory."""
        for client, (tokens, at) in list(self._buckets.items()):
            if tokens + (now - at) * self.rate >= self.burst:
                del self._buckets[client]
