"""The schedule: which timing clips drive which part of the path.

Schedule JSON is a list of segments (or {"segments": [...]}), each {"timing": clip | [{"clip", "weight"}],
"cycles": n | "until": path fraction, optional "stretch": {span: factor}}; only the last segment may
give neither, and then runs to the path's end. `parse_schedule` validates it into Segments (a
ScheduleError names the segment and field); `schedule_clip_keys` reads the clip names it needs
before any clip is loaded.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

from locomotion.errors import ScheduleError
from locomotion.path._json import finite_number


@dataclass(frozen=True)
class Segment:
    """One schedule segment: timing clips with weights, and either `cycles` or `until` (path fraction)."""

    timing: tuple[tuple[str, float], ...]
    cycles: float | None = None
    until: float | None = None
    stretch: dict | None = None

    def label(self) -> str:
        if len(self.timing) == 1:
            return self.timing[0][0]
        return " + ".join(f"{w:g} {c}" for c, w in self.timing)


def parse_schedule(spec, clips: Sequence[str] | None = None) -> list[Segment]:
    """Validate schedule JSON (list of {"timing", "cycles"|"until", optional "stretch"}) into Segments."""
    if isinstance(spec, dict) and "segments" in spec:
        spec = spec["segments"]
    if not isinstance(spec, list) or not spec:
        raise ScheduleError("schedule must be a non-empty list of segments")
    segments = []
    last_until = 0.0
    for k, row in enumerate(spec):
        where = f"schedule segment {k}"
        if not isinstance(row, dict):
            raise ScheduleError(f"{where}: expected an object, got {type(row).__name__}")
        unknown = set(row) - {"timing", "cycles", "until", "stretch"}
        if unknown:
            raise ScheduleError(f"{where}: unknown field(s) {', '.join(sorted(map(str, unknown)))}")
        if "timing" not in row:
            raise ScheduleError(f"{where}: missing 'timing'")
        timing = row["timing"]
        if isinstance(timing, str):
            entries = [(timing, 1.0)]
        elif isinstance(timing, list) and timing:
            entries = []
            for j, item in enumerate(timing):
                if not isinstance(item, dict) or not isinstance(item.get("clip"), str):
                    raise ScheduleError(f"{where}: 'timing' blend entry {j} needs a 'clip' string")
                weight = item.get("weight", 1.0)
                if not finite_number(weight) or weight < 0:
                    raise ScheduleError(f"{where}: 'timing' blend entry {j}: 'weight' must be a non-negative "
                                        f"number, got {weight!r}")
                entries.append((item["clip"], float(weight)))
            total = sum(w for _, w in entries)
            if total <= 0:
                raise ScheduleError(f"{where}: 'timing' blend weights sum to zero")
            entries = [(c, w / total) for c, w in entries if w > 0]
        else:
            raise ScheduleError(f"{where}: 'timing' must be a clip name or a list of {{'clip', 'weight'}}")
        if clips is not None:
            for clip, _ in entries:
                if clip not in clips:
                    raise ScheduleError(f"{where}: 'timing' clip {clip!r} is not loaded "
                                        f"(have: {', '.join(sorted(clips)) or 'none'})")
        has_cycles, has_until = "cycles" in row, "until" in row
        if has_cycles and has_until:
            raise ScheduleError(f"{where}: give 'cycles' or 'until', not both")
        if not has_cycles and not has_until and k < len(spec) - 1:
            raise ScheduleError(f"{where}: needs 'cycles' or 'until' (only the last segment may omit both)")
        cycles = until = None
        if has_cycles:
            cycles = row["cycles"]
            if not finite_number(cycles) or cycles <= 0:
                raise ScheduleError(f"{where}: 'cycles' must be a positive number, got {cycles!r}")
            cycles = float(cycles)
        if has_until:
            until = row["until"]
            if not finite_number(until) or not 0 < until <= 1:
                raise ScheduleError(f"{where}: 'until' must be a fraction of the path in (0, 1], got {until!r}")
            if until <= last_until:
                raise ScheduleError(f"{where}: 'until' {until} must be later than the previous one ({last_until})")
            until = last_until = float(until)
        stretch = row.get("stretch")
        if stretch is not None and not (isinstance(stretch, dict) and all(finite_number(v) and v > 0
                                                                           for v in stretch.values())):
            raise ScheduleError(f"{where}: 'stretch' must map key-time labels to positive factors, got {stretch!r}")
        segments.append(Segment(tuple(entries), cycles, until, stretch))
    return segments


def schedule_clip_keys(schedule) -> list[str]:
    """The clip names a schedule refers to, in order of first use (for loading them)."""
    segments = schedule.get("segments", schedule) if isinstance(schedule, dict) else schedule
    keys: list[str] = []
    for row in segments if isinstance(segments, list) else []:
        timing = row.get("timing") if isinstance(row, dict) else None
        names = [timing] if isinstance(timing, str) else [t.get("clip") for t in timing or [] if isinstance(t, dict)]
        keys.extend(n for n in names if isinstance(n, str) and n not in keys)
    return keys
