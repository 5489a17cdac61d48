"""Method "rhythm": rhythm features by hand, the choice among blends, and its prediction checked against
the output it makes (synthetic walks and the shared real walks)."""
from __future__ import annotations

import numpy as np
import pytest

from locomotion.io.bvh import read_bvh
from locomotion.timing.rhythm import BLENDS, PACE_SHARES, blend, cycle_rhythm, preference, rhythm
from locomotion.samples.synth import synth_walk
from locomotion.gait.analysis import analyse
from locomotion.timing.transfer import transfer
from locomotion.timing.phases import cumulative_arc
from locomotion.timing.retime import retime


def test_rhythm_reads_stance_shares_across_the_cycle_end_and_the_pelvis_speed_variation():
    labels = ["SS_L", "MS_L", "ES_R", "SS_R", "MS_R", "ES_L"]
    knots = np.array([0.0, 5.0, 8.0, 20.0, 25.0, 32.0, 40.0])
    steady = np.linspace(0.0, 2.0, 41)
    features = rhythm(labels, knots, steady)
    assert features[0] == pytest.approx(32 / 40)            # SS_L 0 -> ES_L 32
    assert features[1] == pytest.approx((8 - 20) % 40 / 40)  # SS_R 20 -> ES_R 8 of the next cycle
    assert features[2] == pytest.approx(0.0, abs=1e-12)     # constant pelvis speed
    surging = np.concatenate([[0.0], np.cumsum(np.tile([0.01, 0.03], 20))])
    assert rhythm(labels, knots, surging)[2] == pytest.approx(0.5)   # speeds 1 and 3: std 1 over mean 2
    assert np.isnan(rhythm(["SS_L", "MS_L"], np.array([0.0, 4.0, 40.0]), steady)[:2]).all()


def test_preference_favours_the_source_side_and_blends_run_from_ratio_to_shares():
    source, given = np.array([0.6, 0.6, 0.3]), np.array([0.4, 0.4, 0.1])
    assert preference(source, source, given) < 0 < preference(given, source, given)
    assert preference(np.array([0.6, np.nan, 0.3]), source, given) < 0   # a missing foot is left out
    shares, ratio = np.array([10.0, 20.0, 10.0]), np.array([5.0, 5.0, 10.0])
    np.testing.assert_allclose(blend(shares, ratio, 1.0), shares)
    np.testing.assert_allclose(blend(shares, ratio, 0.0), ratio * 2.0)   # Eq. (1)'s shape, the shares' length
    middle = blend(shares, ratio, 0.5)
    np.testing.assert_allclose(middle, np.sqrt(shares * ratio) * shares.sum() / np.sqrt(shares * ratio).sum())


@pytest.fixture(scope="module")
def synthetic():
    walks = {name: synth_walk(name, cycles=3, fps=30, noise=0.0).motion for name in ("basic", "tired", "bouncy")}
    return {name: analyse(motion) for name, motion in walks.items()}


def _score(result, a, b) -> float:
    """The rhythm preference of a result, as the chooser computes it."""
    arc = cumulative_arc(a.cycle, a.rig, a.body)
    predicted = rhythm(result.labels, np.append(result.target_times, result.motion.frame_count),
                       np.interp(result.warp, np.arange(arc.size, dtype=float), arc))
    source = cycle_rhythm(b.cycle, cumulative_arc(b.cycle, b.rig, b.body), a.cycle.foot != b.cycle.foot)
    return preference(predicted, source, cycle_rhythm(a.cycle, arc))


def _predicted_cv(result, a) -> float:
    arc = cumulative_arc(a.cycle, a.rig, a.body)
    return float(rhythm(result.labels, np.append(result.target_times, result.motion.frame_count),
                        np.interp(result.warp, np.arange(arc.size, dtype=float), arc))[2])


@pytest.mark.parametrize("pair", [("basic", "tired"), ("tired", "bouncy"), ("bouncy", "basic")])
def test_rhythm_is_never_less_the_source_s_than_shares_or_ratio(synthetic, pair):
    a, b = (synthetic[name] for name in pair)
    sources = [(b.cycle, b.rig, b.body, 1.0)]
    chosen = retime(a.cycle, a.rig, a.body, sources)
    assert chosen.method == "rhythm" and chosen.rhythm["blend"] in {name for name, _ in BLENDS}
    assert chosen.rhythm["pace"] in PACE_SHARES
    # "shares" and "ratio" with the default pacing are among the candidates: the choice is at least as good.
    for method in ("shares", "ratio"):
        other = retime(a.cycle, a.rig, a.body, sources, method=method)
        assert _score(chosen, a, b) <= _score(other, a, b) + 1e-9, method
    # The report's entry is the chosen warp's prediction.
    assert chosen.rhythm["output"][2] == pytest.approx(_predicted_cv(chosen, a), abs=1e-4)


@pytest.fixture(scope="module")
def real(shared_data):
    names = ("walk_normal_001", "walk_sad_001", "walk_masculinity_001", "walk_not-confident_001")
    return {name: read_bvh(shared_data / "bandai" / f"{name}.bvh") for name in names}


@pytest.mark.parametrize("pair", [("walk_normal_001", "walk_sad_001"),
                                  ("walk_masculinity_001", "walk_not-confident_001"),
                                  ("walk_sad_001", "walk_normal_001")])
def test_the_predicted_rhythm_is_the_output_s_on_real_walks(real, pair):
    output, report = transfer(real[pair[0]], [(real[pair[1]], 1.0)], cycles=3, shift=False, scale=False,
                              lock=False)
    chosen = report["rhythm"]
    assert chosen is not None and report["method"] == "rhythm"
    # The pelvis speed variation measured on the output itself is the one the choice predicted.
    out = analyse(output)
    measured = cycle_rhythm(out.cycle, cumulative_arc(out.cycle, out.rig, out.body))
    assert measured[2] == pytest.approx(chosen["output"][2], abs=0.02), (measured, chosen)
    # It moved the rhythm toward the source: nearer the source's than the input's.
    assert preference(np.array(chosen["output"], dtype=float), np.array(chosen["source"], dtype=float),
                      np.array(chosen["input"], dtype=float)) < 0, chosen
