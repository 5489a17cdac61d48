"""Job budgets: what a job would cost, worked out at submit from its parameters and the stored
analysis of its clips, so that a job past a limit is a 422 naming the figure and the limit
instead of a worker that runs away (and a job that cannot run is never accepted).

The figures are upper bounds from the loop cycles the clips' analysis found: output frames
(cycles x the longest cycle x the largest phase stretch x the output fps), path length in leg
lengths and path points, schedule cycles and segments, phase stretch factors, blend sources.
"""
from __future__ import annotations

import json
import math
import sqlite3
from dataclasses import dataclass

import numpy as np

from ..config import Settings
from ..library import PathError, ScheduleError, Segment, TransferError, parse_schedule, parse_stretch, path_points


@dataclass(frozen=True)
class JobBudget:
    """The limits every job is checked against (LOCOMOTION_* settings of the same names)."""

    max_output_frames: int = 200_000
    max_path_leg_lengths: float = 1000.0
    max_path_points: int = 1000
    max_schedule_segments: int = 100
    max_schedule_cycles: float = 1000.0
    max_stretch: float = 10.0
    max_blend_sources: int = 8

    @classmethod
    def from_settings(cls, settings: Settings) -> "JobBudget":
        return cls(**{name: getattr(settings, name) for name in cls.__dataclass_fields__})


class OverBudget(ValueError):
    """A job past its budget (or with parameters it cannot run with); `loc` is where in the body."""

    def __init__(self, loc: list[str], message: str):
        self.loc = loc
        super().__init__(message)


@dataclass(frozen=True)
class ClipFacts:
    """What the budget needs of a clip: its frame rate, leg length and loop cycle (from the stored row)."""

    clip_id: str
    fps: float
    leg_length: float
    cycle: dict | None
    cycle_error: str | None
    stances: int
    frames: int = 0

    @classmethod
    def from_row(cls, row: sqlite3.Row) -> "ClipFacts":
        info, analysis = json.loads(row["info"]), json.loads(row["analysis"])
        return cls(row["id"], float(info.get("fps") or 0.0), float(info.get("leg_length") or 0.0),
                   analysis.get("cycle"), analysis.get("cycle_error"), len(analysis.get("stances") or []),
                   int(info.get("frames") or 0))

    def needs_cycle(self, loc: list[str], what: str, mirror: bool = False) -> dict | None:
        """The clip's loop cycle; None where it has none but the job may loop half a cycle mirrored."""
        if not self.cycle or not self.cycle.get("frames"):
            if mirror:
                return None
            reason = self.cycle_error or "no loop cycle was found"
            raise OverBudget(loc, f"{what} {self.clip_id} has no loop cycle, which the job needs: {reason}")
        return self.cycle

    def cycle_seconds(self, loc: list[str], what: str, mirror: bool = False) -> float:
        """Seconds of one loop cycle (a mirrored half cycle: at most twice the clip)."""
        cycle = self.needs_cycle(loc, what, mirror)
        return (cycle["frames"] if cycle else 2 * self.frames) / self.fps

    def labels(self) -> list[str]:
        return [f"{k['kind']}_{k['foot'][0].upper()}" for k in (self.cycle or {}).get("keytimes", [])]

    def stride_legs(self) -> float:
        """How far one loop cycle travels, in leg lengths (half a leg length where the clip has no cycle)."""
        if not self.cycle:
            return 0.5
        displacement = np.asarray((self.cycle or {}).get("displacement") or [0.0], dtype=float)
        return float(np.linalg.norm(displacement)) / self.leg_length if self.leg_length > 0 else 0.0


def _figure(value: float) -> str:
    return f"{value:,.0f}" if 100 <= value < 1e12 else f"{value:.3g}"


def _over(loc: list[str], what: str, value: float, limit: float, setting: str) -> OverBudget:
    return OverBudget(loc, f"{what} is {_figure(value)}, over the limit of {_figure(limit)} "
                           f"(LOCOMOTION_{setting.upper()})")


class BudgetCheck:
    """Checks one job request (a CycleJob, TransferJob or SynthesizeJob) against a budget."""

    def __init__(self, budget: JobBudget, clips: dict[str, ClipFacts]):
        self.budget = budget
        self.clips = clips

    def output_frames(self, frames: float, loc: list[str]) -> None:
        if not frames <= self.budget.max_output_frames:
            raise _over(loc, "the output would be about this many frames:", frames, self.budget.max_output_frames,
                        "max_output_frames")

    def stretch(self, stretch: dict | None, labels: list[str], loc: list[str]) -> float:
        """The largest phase factor of a stretch (1 without one); each factor within the limit."""
        if not stretch:
            return 1.0
        if not labels:  # no stored cycle (a mirrored half cycle): bound by every span overlapping
            values = np.array([float(v) for v in stretch.values()])
            factors = np.array([np.prod(np.maximum(values, 1.0)), np.prod(np.minimum(values, 1.0))])
        else:
            try:
                factors = parse_stretch(stretch, labels)
            except (TransferError, OverflowError) as error:
                raise OverBudget(loc, str(error)) from None
        largest, smallest = float(factors.max()), float(factors.min())
        limit = self.budget.max_stretch
        if largest > limit:
            raise _over(loc, "the largest phase stretch factor", largest, limit, "max_stretch")
        if smallest < 1.0 / limit:
            raise OverBudget(loc, f"the smallest phase stretch factor is {smallest:.3g}, under the limit of "
                                  f"{1 / limit:.3g} (1 / LOCOMOTION_MAX_STRETCH)")
        return max(largest, 1.0)

    def cycle(self, job) -> None:
        clip = self.clips[job.input]
        mirror = bool(getattr(job, "mirror_half", False))
        cycle = clip.needs_cycle(["body", "input"], "clip", mirror)
        if cycle and job.start_stance is not None and job.start_stance >= clip.stances:
            raise OverBudget(["body", "start_stance"], f"start_stance {job.start_stance}: clip {job.input} has "
                                                       f"{clip.stances} stances (0 to {clip.stances - 1})")
        frames = cycle["frames"] if cycle else 2 * clip.frames
        self.output_frames(frames * job.repeat, ["body", "repeat"])

    def transfer(self, job, sources: list[dict]) -> None:
        clip = self.clips[job.input]
        mirror = bool(getattr(job, "mirror_half", False))
        seconds = clip.cycle_seconds(["body", "input"], "clip", mirror)
        if len(sources) > self.budget.max_blend_sources:
            raise _over(["body", "timing"], "the number of blend sources", len(sources),
                        self.budget.max_blend_sources, "max_blend_sources")
        if sources:
            seconds = max(self.clips[s["clip"]].cycle_seconds(["body", "timing", str(k)], "timing source", mirror)
                          for k, s in enumerate(sources))
        factor = self.stretch(job.stretch, clip.labels(), ["body", "stretch"])
        fps = job.fps or clip.fps
        self.output_frames(job.cycles * seconds * factor * fps, ["body", "cycles"])

    def synthesize(self, job) -> list[Segment]:
        clip = self.clips[job.input]
        mirror = bool(getattr(job, "mirror_half", False))
        clip.needs_cycle(["body", "input"], "clip", mirror)
        legs = self.path_legs(job.path, clip)
        segments = self.schedule(job.schedule)
        seconds = max(self.clips[c].cycle_seconds(["body", "schedule", str(k), "timing"], "timing clip", mirror)
                      for k, s in enumerate(segments) for c, _ in s.timing)
        factor = max(self.stretch(s.stretch, clip.labels(), ["body", "schedule", str(k), "stretch"])
                     for k, s in enumerate(segments))
        cycles = sum(s.cycles or 0.0 for s in segments) + legs / max(clip.stride_legs(), 1e-3) + 2
        self.output_frames(cycles * seconds * factor * clip.fps, ["body", "path"])
        return segments

    def path_legs(self, spec, clip: ClipFacts) -> float:
        """The path's length in leg lengths, after checking its points."""
        loc = ["body", "path"]
        points = spec.get("points") if isinstance(spec, dict) else None
        if isinstance(points, list) and len(points) > self.budget.max_path_points:
            raise _over(loc, "the number of path points", len(points), self.budget.max_path_points,
                        "max_path_points")
        try:
            raw, units, _ = path_points(spec)
        except PathError as error:
            raise OverBudget(loc, str(error)) from None
        with np.errstate(over="ignore", invalid="ignore"):
            length = float(np.sum(np.hypot(*np.diff(raw, axis=0).T)))
        legs = length if units == "leg" else length / clip.leg_length if clip.leg_length > 0 else math.inf
        if not legs <= self.budget.max_path_leg_lengths:
            raise _over(loc, "the path length in leg lengths", legs, self.budget.max_path_leg_lengths,
                        "max_path_leg_lengths")
        if legs <= 0:
            raise OverBudget(loc, "path has zero length: all points coincide")
        return legs

    def schedule(self, spec) -> list[Segment]:
        loc = ["body", "schedule"]
        rows = spec.get("segments", spec) if isinstance(spec, dict) else spec
        if isinstance(rows, list) and len(rows) > self.budget.max_schedule_segments:
            raise _over(loc, "the number of schedule segments", len(rows), self.budget.max_schedule_segments,
                        "max_schedule_segments")
        try:
            segments = parse_schedule(spec)
        except ScheduleError as error:
            raise OverBudget(loc, str(error)) from None
        for k, segment in enumerate(segments):
            if len(segment.timing) > self.budget.max_blend_sources:
                raise _over([*loc, str(k), "timing"], "the number of blend sources", len(segment.timing),
                            self.budget.max_blend_sources, "max_blend_sources")
        cycles = sum(s.cycles or 0.0 for s in segments)
        if cycles > self.budget.max_schedule_cycles:
            raise _over(loc, "the schedule's cycles", cycles, self.budget.max_schedule_cycles, "max_schedule_cycles")
        return segments


def check_job(job, sources: list[dict], rows: dict[str, sqlite3.Row], budget: JobBudget) -> None:
    """Raise OverBudget unless the job (a JobRequest model) fits the budget and can run on these clips."""
    check = BudgetCheck(budget, {clip_id: ClipFacts.from_row(row) for clip_id, row in rows.items()})
    if job.kind == "cycle":
        check.cycle(job)
    elif job.kind == "transfer":
        check.transfer(job, sources)
    else:
        check.synthesize(job)
