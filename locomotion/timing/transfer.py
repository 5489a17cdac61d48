"""The timing transfer, whole: analyse, re-time, legs, foot lock, upper body, measure, report (paper IV).

`transfer(input, sources, options)` takes Motions or Analyses (an Analysis made once, at upload or for
a preview slider, is reused as it is) and a `TransferOptions`; it returns the re-timed Motion and its
JSON-ready report.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

from locomotion.core.skeleton import Motion
from locomotion.errors import CycleError
from locomotion.gait.analysis import Analysis, analyse
from locomotion.gait.cycle import repeat
from locomotion.gait.footlock import lock_feet
from locomotion.quality.report import quality_of_transfer
from locomotion.timing.legs import legs_locked
from locomotion.timing.measure import detected_events
from locomotion.timing.measure import measure_output
from locomotion.timing.options import TransferOptions
from locomotion.timing.pelvis import pelvis_rhythm
from locomotion.timing.retime import retime
from locomotion.timing.snaps import ease_snaps
from locomotion.timing.types import TimingResult, UpperBodyResult
from locomotion.timing.upper_body import upper_body

Clip = Motion | Analysis
Progress = Callable[[float, str], None]


def _analysed_sources(sources: Sequence[tuple[Clip, float]], foot: str, mirror_half: bool,
                      tell: Progress) -> list[tuple[Analysis, float]]:
    """Each timing source's analysis, its cycle on the input's starting foot where it has one there (else on
    the other foot: the feet are then mirrored in the correspondence)."""
    analysed = []
    for k, (clip, weight) in enumerate(sources):
        tell(0.1 + 0.4 * k / max(len(sources), 1), f"analysing timing source {k + 1}")
        what = f"timing source {k + 1}"
        try:
            found = analyse(clip, foot=foot, mirror_half=mirror_half, require_cycle=True, what=what)
        except CycleError:
            found = analyse(clip, mirror_half=mirror_half, require_cycle=True, what=what)
        analysed.append((found, weight))
    return analysed


def transfer(input: Clip, sources: Sequence[tuple[Clip, float]], options: TransferOptions | None = None, *,
             progress: Progress | None = None, **changes: Any) -> tuple[Motion, dict]:
    """Re-time `input` with the weighted timing of `sources`: global then upper-body transfer, repeated.

    `input` and each source are a Motion or an Analysis (reused as it is: nothing is detected again).
    `options` (TransferOptions; `changes` override single fields, e.g. `cycles=3`) say how: method and
    warp (see retime), succession "natural" (upper_body.py) or "paper" (succession.py, Eq. 3-4 read
    literally), leg_timing (each leg on a warp of its own so each foot's contact takes the sources'
    share, legs.py), mirror_half (clips without a whole gait cycle loop a half cycle and its mirror,
    with a warning). The report's `quality` block judges the output (None unless `options.measure`).
    """
    options = options or TransferOptions()
    if changes:
        options = options.with_(**changes)

    def tell(fraction: float, message: str) -> None:
        if progress is not None:
            progress(fraction, message)

    tell(0.0, "analysing the input")
    target = analyse(input, mirror_half=options.mirror_half, require_cycle=True, what="input")
    analysed = _analysed_sources(sources, target.cycle.foot, options.mirror_half, tell)
    tell(0.5, "global timing transfer")
    result = retime(target.cycle, target.rig, target.body, [(a.cycle, a.rig, a.body, w) for a, w in analysed],
                    method=options.method, stretch=options.stretch, fps=options.fps, warp=options.warp,
                    pelvis_follows=options.pelvis_rhythm)
    pelvis = None
    if options.pelvis_rhythm and analysed:
        result, pelvis = pelvis_rhythm(result, target, analysed)
    result, unlocked, foot_lock, plans = _locked(result, target, analysed, options, tell)
    snaps = None
    if analysed and options.lock:
        result, snaps = ease_snaps(result, target, analysed)
    tell(0.7, "upper-body timing transfer")
    upper = upper_body(result, target, analysed, method=options.succession, shift=options.shift,
                       scale=options.scale)
    global_errors = None
    if options.measure:
        tell(0.85, "measuring the output")
        result, global_errors = _measured(result, unlocked, target, lock=options.lock and plans is None)
    cycle = upper.cycle
    output = repeat(cycle, options.cycles) if options.cycles > 1 else cycle.motion
    report = _report(result, upper, target, analysed, options, global_errors, foot_lock)
    report["pelvis"] = pelvis
    report["eased_snaps"] = snaps
    tell(1.0, "done")
    return output, report


def _locked(result: TimingResult, target: Analysis, analysed: list[tuple[Analysis, float]], options: TransferOptions,
            tell: Progress) -> tuple[TimingResult, TimingResult, dict | None, dict | None]:
    """The re-timed cycle with its planted feet held (each leg first on a warp of its own where the options
    allow), the result before the lock, the lock's report and the feet's plans (None: one warp)."""
    if analysed and options.legs_on_own_warps and result.warp_kind != "linear":
        tell(0.6, "re-timing the legs and locking planted feet")
        return legs_locked(result, target, analysed)
    if not options.lock:
        return result, result, None, None
    tell(0.6, "locking planted feet")
    locked, foot_lock = lock_feet(result.cycle, target.rig, target.body)
    return replace(result, motion=locked, cycle=replace(result.cycle, motion=locked)), result, foot_lock, None


def _measured(result: TimingResult, unlocked: TimingResult, target: Analysis, lock: bool
              ) -> tuple[TimingResult, list | None]:
    """The result with the key times detected on its output, and the time warp's own key-time errors."""
    rig, body = target.rig, target.body
    try:
        input_events = detected_events(target.cycle, rig, body)
        measured = measure_output(result, target.cycle, rig, body, input_events)
        # The foot lock holds ankles still, which can move where the detector sees a foot lift: the time warp
        # itself is judged before it, unless the legs are on warps of their own, which only the lock makes whole.
        global_errors = (measure_output(unlocked, target.cycle, rig, body, input_events)["errors"] if lock
                         else measured["errors"])
    except (ValueError, IndexError) as error:
        measured, global_errors = {"keytimes": None, "phases": None, "error": str(error)}, None
    return replace(result, measured=measured), global_errors


def _report(result: TimingResult, upper: UpperBodyResult, target: Analysis, analysed: list[tuple[Analysis, float]],
            options: TransferOptions, global_errors: list | None, foot_lock: dict | None) -> dict:
    """The transfer's JSON report (see README: the transfer report)."""
    cycle = upper.cycle
    input_motion = target.motion
    report = result.report()
    report["upper_body"] = upper.report
    report["succession"] = options.succession
    # The quality block measures the output like the key times do: measure=False (speed runs) skips both.
    report["quality"] = (quality_of_transfer(target, [a for a, _ in analysed], cycle, result.phase_factors(),
                                             list(result.warnings)) if options.measure else None)
    report["global_keytime_errors"] = global_errors
    report["cycles"] = options.cycles
    report["foot_lock"] = foot_lock
    report["input_cycle"] = target.cycle.to_dict()
    report["source_cycles"] = [a.cycle.to_dict() for a, _ in analysed]
    report["weights"] = [float(w) for _, w in analysed]
    # For plots: the clips' frame rates, the input-cycle frame every output frame samples (+ the wrap),
    # and the output cycle's ground transform (to lay copies of it end to end).
    report["input_fps"] = round(input_motion.fps, 6)
    report["source_fps"] = [round(a.motion.fps, 6) for a, _ in analysed]
    report["time_warp"] = [round(float(v), 4) for v in result.warp]
    # Each leg's own warp (legs.py), the same way: the input-cycle time its joints play at every output frame.
    report["leg_warps"] = {side: [round(float(v), 4) for v in warp] for side, warp in result.leg_warps.items()} or None
    report["loop_transform"] = {"root_joint": input_motion.skeleton.names[cycle.root_joint],
                                "rotation_vector": [round(float(v), 8) for v in cycle.transform.rotation.as_rotvec()],
                                "pivot": [round(float(v), 6) for v in cycle.transform.pivot],
                                "shift": [round(float(v), 6) for v in cycle.transform.shift]}
    report["warnings"] = [f"{what}: {c.reason}" for what, c in
                          [("input", target.cycle)] + [(f"timing source {k + 1}", a.cycle)
                                                       for k, (a, _) in enumerate(analysed)] if c.mirrored]
    return report
