from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from locomotion.core.skeleton import Motion
from locomotion.gait.cycle import Cycle, KeyTime
from locomotion.timing.warp import speed_range


@dataclass(frozen=True)
class Correspondence:
    """Matched key times: labels (input naming), frames in the input and the source cycle, each (K,)."""

    labels: tuple[str, ...]
    input_frames: np.ndarray
    source_frames: np.ndarray
    mirrored: bool = False
    dropped_input: tuple[str, ...] = ()
    dropped_source: tuple[str, ...] = ()
    reordered: tuple[str, ...] = ()   # key times whose order differs in the source: they meet halfway


@dataclass(frozen=True)
class TimingResult:
    """The re-timed loop cycle and its bookkeeping (phase lengths in frames of each clip's own fps).

    phase i runs from key time `labels[i]` to `labels[i + 1]` (the last one wraps to the cycle end).
    warp: (N_out + 1,) input-cycle time of every output frame (the last entry is the wrap).
    """

    motion: Motion
    cycle: Cycle
    labels: tuple[str, ...]
    keytimes: list[KeyTime]
    target_times: np.ndarray
    input_phases: np.ndarray
    source_phases: np.ndarray | None
    target_phases: np.ndarray
    warp: np.ndarray
    method: str
    source_frames: int | None
    input_fps: float
    mirrored: bool = False
    dropped: tuple[str, ...] = ()
    measured: dict = field(default_factory=dict)
    warp_kind: str = "linear"
    reordered: tuple[str, ...] = ()
    warnings: tuple[str, ...] = ()
    guard: tuple = (None, 0.0)   # (phase bound, pace share) the pop guard settled on (see warp.GUARD_STEPS)
    rhythm: dict = field(default_factory=dict)   # method "rhythm": the candidate chosen and its predicted rhythm
    leg_warps: dict = field(default_factory=dict)   # side -> (N_out + 1,) each leg's own warp (contact.py), if any
    contact: dict | None = None   # the feet's contact spans: input, planned and reached (contact.py)

    def report(self) -> dict:
        """JSON-ready summary: phases, frame counts, and key times measured on the output."""
        def rounded(values):
            return None if values is None else [round(float(v), 4) for v in values]
        measured = self.measured or {}
        return {"method": self.method, "labels": list(self.labels), "mirrored": self.mirrored,
                "dropped_keytimes": list(self.dropped), "reordered_keytimes": list(self.reordered),
                "input_phases": rounded(self.input_phases), "source_phases": rounded(self.source_phases),
                "target_phases": rounded(self.target_phases),
                "target_keytimes": rounded(self.target_times),
                "output_phases": measured.get("phases"), "output_keytimes": measured.get("keytimes"),
                "output_reordered_keytimes": measured.get("reordered"),
                "output_keytime_errors": measured.get("errors"),
                "expected_keytimes": measured.get("expected_keytimes"),
                "expected_keytime_errors": measured.get("errors_expected"),
                "output_frames": self.motion.frame_count, "source_frames": self.source_frames,
                "output_fps": round(self.motion.fps, 6),
                "warp": {"kind": self.warp_kind, "phase_bound": self.guard[0],
                         "pace_share": self.guard[1] if self.warp_kind == "paced" else None,
                         "speed_range": [round(v, 4) for v in speed_range(self.warp)]},
                "timing_warnings": list(self.warnings), "rhythm": self.rhythm or None, "contact": self.contact}

    def phase_factors(self) -> dict[str, float]:
        """Output phase length over input phase length (in seconds), by the label each phase starts at."""
        out_fps = self.motion.fps
        factors = {}
        for label, out, given in zip(self.labels, self.target_phases, self.input_phases):
            factors[label] = float(out / out_fps / max(given / self.input_fps, 1e-12))
        return factors


@dataclass(frozen=True)
class UpperBodyResult:
    """The cycle after the upper-body step and one report row per pair."""

    motion: Motion
    cycle: Cycle
    report: list[dict]


