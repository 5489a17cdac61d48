"""The REST service over `locomotion`: `service.app.create_app`, started by `service.server.serve`."""
from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

# `service` is a generic top-level name: `locomotion serve` checks this marker, so another
# distribution's `service` package on the path is named in an error instead of being started.
DISTRIBUTION = "locomotion"

try:
    __version__ = version("locomotion")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0"
