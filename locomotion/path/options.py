"""SynthesisOptions: every choice of a walk along a path, defined once and validated once.

The path and the schedule are the synthesis's data (geometry.py, schedule.py); these are the
choices about how to walk them. Each field's metadata carries its help text (`field_help`,
`FIELDS`), as TransferOptions' do, for the CLI and the service's schema to read.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any

from locomotion.errors import PathError
from locomotion.path._json import finite_number

ENDS = ("finish", "trim")


def _help(text: str, **more: Any) -> dict:
    return {"help": text, **more}


@dataclass(frozen=True)
class SynthesisOptions:
    """How to walk a clip along a path (see `synthesize`)."""

    foot_lock: bool = field(default=True, metadata=_help(
        "lock planted feet with leg IK: each foot held where, and at the yaw, it landed"))
    end: str = field(default="finish", metadata=_help(
        "finish the last cycle (finish), or end at the stance boundary nearest the path's end (trim)", choices=ENDS))
    handover: float = field(default=0.25, metadata=_help(
        "blend window between timing sources, seconds", minimum=0))
    mirror_half: bool = field(default=False, metadata=_help(
        "where a clip holds only half a gait cycle, loop it with its left-right mirror (the report warns: the gait "
        "becomes symmetric)"))

    def __post_init__(self) -> None:
        for name in ("foot_lock", "mirror_half"):
            if not isinstance(getattr(self, name), bool):
                raise PathError(f"{name} must be true or false, got {getattr(self, name)!r}")
        if self.end not in ENDS:
            raise PathError(f"end must be 'finish' or 'trim', got {self.end!r}")
        if not (finite_number(self.handover) and self.handover >= 0):
            raise PathError(f"handover must be a non-negative number of seconds, got {self.handover!r}")
        object.__setattr__(self, "handover", float(self.handover))

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any] | None) -> "SynthesisOptions":
        """Options from a JSON-like mapping (a job's parameters; a None value means the default); unknown keys
        are an error that lists the known ones."""
        values = dict(values or {})
        known = [f.name for f in fields(cls)]
        unknown = sorted(set(values) - set(known))
        if unknown:
            raise PathError(f"unknown synthesis parameter(s) {unknown}; known: {sorted(known)}")
        return cls(**{k: v for k, v in values.items() if v is not None})

    def to_dict(self) -> dict[str, Any]:
        """The options as plain JSON (what a report records)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def with_(self, **changes: Any) -> "SynthesisOptions":
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)


FIELDS = {f.name: f for f in fields(SynthesisOptions)}


def field_help(name: str) -> str:
    """The help text of one SynthesisOptions field (for the CLI and the service's schema)."""
    return FIELDS[name].metadata["help"]
