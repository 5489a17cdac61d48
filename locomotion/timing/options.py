"""TransferOptions: every choice of a timing transfer, defined once and validated once.

The CLI's `transfer` options and the service's transfer job read their names, defaults, choices,
bounds and help from the fields here (`field_help`, `FIELDS`), so the three never drift apart.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from typing import Any

from locomotion.errors import TransferError

METHODS = ("rhythm", "shares", "ratio", "arclength")
LEG_METHODS = ("rhythm", "shares")   # the methods whose legs carry the source's contact timing (legs.py)
WARPS = ("paced", "smooth", "linear")
SUCCESSION_METHODS = ("natural", "paper")
MAX_CYCLES = 100
MAX_FPS = 1000.0
MAX_STRETCH = 100.0


def _help(text: str, **more: Any) -> dict:
    return {"help": text, **more}


@dataclass(frozen=True)
class TransferOptions:
    """How to re-time a clip with the timing of others (see `transfer`).

    Library-only fields (`measure`, `lock`) are for speed runs and studies; the CLI and the service
    always measure and lock.
    """

    method: str = field(default="rhythm", metadata=_help(
        "global timing transfer: the blend of the source's phase shares and phase ratios whose predicted rhythm "
        "(stance shares, pelvis-speed variation) is most the source's (rhythm), the source's phase shares (shares), "
        "phase ratios (ratio, the paper's Eq. 1), or the arc-length baseline (arclength)", choices=METHODS))
    succession: str = field(default="natural", metadata=_help(
        "upper-body step: each joint's phase relative to the gait cycle made the source's, amplitudes bounded, head "
        "steadied (natural), or the paper's Eq. 3-4 read literally (paper)", choices=SUCCESSION_METHODS))
    warp: str = field(default="paced", metadata=_help(
        "time warp: monotone C1 with each phase's share kept within a bound, paced inside each phase by the "
        "source's pelvis speed (paced) or not (smooth), or piecewise linear (linear)", choices=WARPS))
    leg_timing: bool = field(default=True, metadata=_help(
        "methods rhythm and shares: each leg on a time warp of its own, so each foot's ground contact takes the "
        "source's share and place (false: one warp for the whole body)"))
    pelvis: bool = field(default=True, metadata=_help(
        "methods rhythm and shares: time the pelvis as the source does: its forward progress follows the shape of "
        "the source's speed profile at the input's stride, its bob and sway peak where the source's do (false: the "
        "input's pelvis path played on the time warp)"))
    shift: bool = field(default=True, metadata=_help("transfer the upper-body peak shifts"))
    scale: bool = field(default=True, metadata=_help("transfer the upper-body amplitude ratios"))
    cycles: int = field(default=1, metadata=_help("how many loop cycles the output holds, laid end to end",
                                                  minimum=1, maximum=MAX_CYCLES))
    stretch: Mapping[str, float] | None = field(default=None, metadata=_help(
        "phase edits: phase span -> duration factor, e.g. {\"MS-ES\": 1.5} (a kind without a foot means each foot)",
        exclusive_minimum=0, maximum=MAX_STRETCH))
    fps: float | None = field(default=None, metadata=_help(
        "output frame rate (default: the input's)", exclusive_minimum=0, maximum=MAX_FPS))
    mirror_half: bool = field(default=False, metadata=_help(
        "where a clip holds only half a gait cycle, loop it with its left-right mirror (the report warns: the gait "
        "becomes symmetric)"))
    measure: bool = field(default=True, metadata=_help(
        "measure the output (its key times and quality block); off only for speed runs", library_only=True))
    lock: bool = field(default=True, metadata=_help("hold planted feet with IK", library_only=True))

    def __post_init__(self) -> None:
        for name, choices in (("method", METHODS), ("succession", SUCCESSION_METHODS), ("warp", WARPS)):
            value = getattr(self, name)
            if value not in choices:
                raise TransferError(f"unknown {name} {value!r}; use one of {', '.join(choices)}")
        for name in ("leg_timing", "pelvis", "shift", "scale", "mirror_half", "measure", "lock"):
            if not isinstance(getattr(self, name), bool):
                raise TransferError(f"{name} must be true or false, got {getattr(self, name)!r}")
        if isinstance(self.cycles, bool) or not isinstance(self.cycles, int) or not 1 <= self.cycles <= MAX_CYCLES:
            raise TransferError(f"cycles must be a whole number from 1 to {MAX_CYCLES}, got {self.cycles!r}")
        if self.fps is not None and not (_number(self.fps) and 0 < self.fps <= MAX_FPS):
            raise TransferError(f"fps must be a positive number up to {MAX_FPS:g}, got {self.fps!r}")
        if self.stretch is not None:
            if not isinstance(self.stretch, Mapping):
                raise TransferError(f"stretch must map phase spans to factors, e.g. {{'MS-ES': 1.5}}, "
                                    f"got {self.stretch!r}")
            for span, factor in self.stretch.items():
                if not (_number(factor) and 0 < factor <= MAX_STRETCH):
                    raise TransferError(f"phase edit {span!r}: factor must be a positive number up to "
                                        f"{MAX_STRETCH:g}, got {factor!r}")
            object.__setattr__(self, "stretch", dict(self.stretch) or None)

    @property
    def legs_on_own_warps(self) -> bool:
        """Whether each leg may take a warp of its own: not under phase edits (the caller's own timing), nor
        with the linear warp, nor unlocked, and only for the methods that carry the source's contact shares."""
        return self.leg_timing and self.lock and self.method in LEG_METHODS and self.warp != "linear" \
            and not self.stretch

    @property
    def pelvis_rhythm(self) -> bool:
        """Whether the pelvis takes the sources' rhythm (pelvis.py): for the methods that carry the sources'
        contact shares, not under phase edits (the caller's own timing)."""
        return self.pelvis and self.method in LEG_METHODS and not self.stretch

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any] | None, *, public_only: bool = True) -> "TransferOptions":
        """Options from a JSON-like mapping (a job's parameters); unknown keys are an error that lists the
        known ones. `public_only`: the library-only fields are unknown too."""
        values = dict(values or {})
        known = [f.name for f in fields(cls) if not (public_only and f.metadata.get("library_only"))]
        unknown = sorted(set(values) - set(known))
        if unknown:
            raise TransferError(f"unknown transfer parameter(s) {unknown}; known: {sorted(known)}")
        return cls(**{k: v for k, v in values.items() if v is not None})

    def to_dict(self, *, public_only: bool = True) -> dict[str, Any]:
        """The options as plain JSON (what a report records)."""
        return {f.name: getattr(self, f.name) for f in fields(self)
                if not (public_only and f.metadata.get("library_only"))}

    def with_(self, **changes: Any) -> "TransferOptions":
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


FIELDS = {f.name: f for f in fields(TransferOptions)}


def field_help(name: str) -> str:
    """The help text of one TransferOptions field (for the CLI and the service's schema)."""
    return FIELDS[name].metadata["help"]
