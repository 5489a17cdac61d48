"""The library's errors: one root, `LocomotionError`, and a subclass per stage.

Every error a caller can cause (a bad file, a clip without a usable walk, options that do not go
together) is a `LocomotionError` whose message says what is wrong and where (file line, joint,
clip, segment, field). It subclasses ValueError, so code that caught ValueError keeps working.
"""
from __future__ import annotations


class LocomotionError(ValueError):
    """Something the caller gave cannot be used; the message says what and where."""


class BvhError(LocomotionError):
    """A malformed BVH file; `line` is the 1-based line the problem is on (if known)."""

    def __init__(self, message: str, line: int | None = None, source: str = ""):
        self.line = line
        self.source = source
        self.reason = message
        where = f"line {line}: " if line is not None else ""
        prefix = f"{source}: " if source else ""
        super().__init__(f"{prefix}{where}{message}")


class RigError(LocomotionError):
    """A role could not be found or an explicit mapping is inconsistent."""


class KeyTimeError(LocomotionError):
    """Key times given by the caller (stance overrides) are malformed; the message names the stance."""


class CycleError(LocomotionError):
    """No loop cycle can be built from this clip's stances."""


class TransferError(LocomotionError):
    """A transfer cannot be done; the message names the clip and what is wrong."""


class PathError(LocomotionError):
    """The path JSON is not usable."""


class ScheduleError(LocomotionError):
    """The schedule JSON is not usable; the message names the segment and field."""


class PlotError(LocomotionError):
    """A plot cannot be made: unknown kind or format, bad size, or data the plot needs is missing."""
