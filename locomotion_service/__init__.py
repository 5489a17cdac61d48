"""The REST service over `locomotion`: `locomotion_service.app.create_app`, started by
`locomotion_service.server.serve` (`locomotion serve`)."""
from __future__ import annotations

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("locomotion")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0.0.0"
