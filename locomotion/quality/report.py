from __future__ import annotations

from locomotion.gait.cycle import Cycle
from locomotion.gait.rig import SIDES
from locomotion.quality.measures import RANGE_MARGIN_DEG, make_reference, measures

POP_LIMIT = 1.5          # output frame change ratio at most this times the larger of input's and sources'


ARM_LIMIT = 0.7          # arm-leg correlation a real walk keeps


HEAD_WARN_SLACK_DEG = 3.0   # warned past: head range more than the larger of input's and sources' plus this
SURGE_PEAK = 1.2            # pelvis peak ground speed at most this times the larger of input's and sources'
SURGE_VARIATION_SLACK = 0.1  # pelvis speed variation at most the larger of input's and sources' plus this
SNAP_LIMIT = 1.5            # a knee's or elbow's largest angular acceleration at most this times theirs
KNEE_SLACK_DEG = 6.0        # each knee at its straightest bent at most this more than in input or a source
LIMP_SLACK = 0.06           # the feet's stance shares differ at most this more than in input or a source
ARM_COORDINATION_SLACK = 0.2  # a swinging arm's coordination at most this much worse than in all of them
ARM_SWING_SLACK = 1.1       # an arm swings at most this times the largest swing of input and sources
SWINGING = 0.05             # leg lengths of wrist swing below which an arm counts as hanging still


def _largest(values: list) -> float | None:
    known = [v for v in values if v is not None]
    return max(known) if known else None


def gait_warnings(input_m: dict, source_ms: list[dict], output_m: dict) -> list[str]:
    """Warnings for what re-timing alone brings into a walk: pelvis surges, snaps, knees that stay bent, a limp,
    and arms out of step where one clip barely swings. Measures absent from older reports are skipped."""
    given = [input_m] + source_ms
    if any("pelvis_speed" not in m for m in given + [output_m]):
        return []
    warnings = []
    name = output_m["name"]
    peak = max(m["pelvis_speed"]["peak"] for m in given)
    variation = max(m["pelvis_speed"]["variation"] for m in given)
    out = output_m["pelvis_speed"]
    if out["peak"] > SURGE_PEAK * peak or out["variation"] > variation + SURGE_VARIATION_SLACK:
        warnings.append(f"pelvis surge: {name}'s pelvis peaks at {out['peak']:.2f} leg lengths/s with speed variation "
                        f"{out['variation']:.2f} (input and sources at most {peak:.2f} and {variation:.2f})")
    for kind, value in output_m["largest_angular_acceleration"].items():
        theirs = _largest([m["largest_angular_acceleration"].get(kind) for m in given])
        if theirs and value > SNAP_LIMIT * theirs:
            warnings.append(f"snap: a{'n' if kind[0] in 'aeiou' else ''} {kind} accelerates at {value:.0f} degrees/s² "
                            f"(input and sources at most {theirs:.0f})")
    for side, bend in output_m["straightest_knee_deg"].items():
        theirs = _largest([m["straightest_knee_deg"].get(side) for m in given])
        if theirs is not None and bend > theirs + KNEE_SLACK_DEG:
            warnings.append(f"knees: the {side} knee is never straighter than {bend:.0f} degrees (input and sources "
                            f"straighten to {theirs:.0f} or better)")
    limp = _largest([m["limp"] for m in given])
    if output_m["limp"] is not None and limp is not None and output_m["limp"] > limp + LIMP_SLACK:
        shares = output_m["stance_share"]
        warnings.append(f"limp: the left foot is down {shares['left']:.0%} of the cycle and the right {shares['right']:.0%}"
                        f" (input and sources differ by at most {limp:.0%})")
    warnings += _arm_warnings(given, output_m)
    return warnings


def _arm_warnings(given: list[dict], output_m: dict) -> list[str]:
    warnings = []
    for side in SIDES:
        value, swing = output_m["arm_leg_correlation"].get(side), output_m["arm_swing"].get(side)
        theirs = [m["arm_leg_correlation"].get(side) for m in given]
        swings = [m["arm_swing"].get(side) for m in given]
        if value is None or swing is None or None in theirs or None in swings:
            continue
        if swing >= SWINGING and value < min(theirs) - ARM_COORDINATION_SLACK:
            warnings.append(f"arms: the {side} arm swings with the legs at {value:.2f}, more than "
                            f"{ARM_COORDINATION_SLACK:g} worse than input and sources ({min(theirs):.2f} or better)")
        if swing > ARM_SWING_SLACK * max(swings) and swing >= SWINGING:
            warnings.append(f"arms: the {side} arm swings {swing:.2f} leg lengths, more than input and sources "
                            f"(at most {max(swings):.2f})")
    return warnings


def quality_warnings(input_m: dict, source_ms: list[dict], output_m: dict) -> list[str]:
    """Plain-words warnings for each naturalness check the output fails against its input and sources."""
    warnings = []
    name = output_m["name"]
    worst_pop = max([input_m["max_frame_change_ratio"]] + [m["max_frame_change_ratio"] for m in source_ms])
    if output_m["max_frame_change_ratio"] > POP_LIMIT * worst_pop:
        warnings.append(f"pop: {name}'s largest frame change is {output_m['max_frame_change_ratio']:.2f}x its median "
                        f"(input and sources at most {worst_pop:.2f}x)")
    for side in SIDES:
        value = output_m["arm_leg_correlation"].get(side)
        given = [input_m["arm_leg_correlation"].get(side)] + [m["arm_leg_correlation"].get(side) for m in source_ms]
        if value is not None and all(g is not None and g >= ARM_LIMIT for g in given) and value < ARM_LIMIT:
            warnings.append(f"arms: the {side} arm's swing correlates {value:.2f} with the opposite leg "
                            f"(input and sources >= {ARM_LIMIT})")
    head = max([input_m["head_orientation_range_deg"]] + [m["head_orientation_range_deg"] for m in source_ms])
    if output_m["head_orientation_range_deg"] > head + HEAD_WARN_SLACK_DEG:
        warnings.append(f"head: its world orientation ranges {output_m['head_orientation_range_deg']:.1f} degrees "
                        f"(input and sources at most {head:.1f})")
    hinges = output_m["hinge_violations"]
    allowed = max([input_m["hinge_violations"]["count"]] + [m["hinge_violations"]["count"] for m in source_ms])
    if hinges["count"] > allowed:
        warnings.append(f"hinges: an elbow or knee bends backwards in {hinges['count']} frames, by up to "
                        f"{hinges['worst_deg']:.1f} degrees")
    ranges = output_m["joint_range_violations"]
    if ranges["count"]:
        warnings.append(f"joint ranges: {ranges['count']} joint axes leave the range seen in input and sources by "
                        f"more than {RANGE_MARGIN_DEG:g} degrees (worst {ranges['worst_deg']:.1f})")
    return warnings + gait_warnings(input_m, source_ms, output_m)


def quality_block(input_m: dict, source_ms: list[dict], output_m: dict, phase_factors: dict[str, float],
                  warnings: list[str]) -> dict:
    """The report's `quality` block: measures of input, sources and output, phase factors, warnings."""
    block: dict = {"input": input_m, "sources": source_ms, "output": output_m,
                   "phase_factors": {k: round(float(v), 4) for k, v in phase_factors.items()},
                   "most_compressed": None, "most_stretched": None,
                   "warnings": list(warnings) + quality_warnings(input_m, source_ms, output_m)}
    if phase_factors:
        low = min(phase_factors, key=phase_factors.get)
        high = max(phase_factors, key=phase_factors.get)
        block["most_compressed"] = {"phase": low, "factor": round(float(phase_factors[low]), 4)}
        block["most_stretched"] = {"phase": high, "factor": round(float(phase_factors[high]), 4)}
    return block


def quality_of_transfer(target, sources: list, output_cycle: Cycle, phase_factors: dict[str, float],
                        warnings: list[str]) -> dict:
    """The quality block of a transfer: `target` and `sources` are Analyses, `output_cycle` the re-timed loop."""
    reference = make_reference(target.cycle, target.rig, [a.cycle for a in sources])
    input_m = measures(f"input {target.motion.name}".strip(), target.cycle, target.rig, target.body, reference,
                       reference.hinges)
    source_ms = [measures(f"source {a.motion.name}".strip(), a.cycle, a.rig, a.body) for a in sources]
    output_m = measures(f"output {output_cycle.motion.name}".strip(), output_cycle, target.rig, target.body,
                        reference, reference.hinges)
    return quality_block(input_m, source_ms, output_m, phase_factors, warnings)


def merge_quality(blocks: list[dict]) -> dict:
    """One quality block for several re-timed cycles (a path's segments): the measures of the cycle with the
    most warnings, every cycle's warnings (numbered), and the extreme phase factors over all of them."""
    worst = max(range(len(blocks)), key=lambda k: len(blocks[k]["warnings"]))
    merged = dict(blocks[worst])
    merged["warnings"] = [w if len(blocks) == 1 else f"cycle {k + 1}: {w}"
                          for k, block in enumerate(blocks) for w in block["warnings"]]
    rated = [b for b in blocks if b["most_compressed"] is not None]
    if rated:
        merged["most_compressed"] = min((b["most_compressed"] for b in rated), key=lambda x: x["factor"])
        merged["most_stretched"] = max((b["most_stretched"] for b in rated), key=lambda x: x["factor"])
    return merged
