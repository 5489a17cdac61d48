from __future__ import annotations

from locomotion.gait.cycle import Cycle
from locomotion.gait.rig import SIDES
from locomotion.quality.measures import RANGE_MARGIN_DEG, make_reference, measures

POP_LIMIT = 1.5          # output frame change ratio at most this times the larger of input's and sources'


ARM_LIMIT = 0.7          # arm-leg correlation a real walk keeps


HEAD_WARN_SLACK_DEG = 3.0   # warned past: head range more than the larger of input's and sources' plus this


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
    return warnings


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
