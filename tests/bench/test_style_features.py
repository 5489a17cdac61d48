"""bench/style_features.py (the timing-only style recogniser of bench_style.py) on synthetic walks with known timing."""
from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))

from style_features import FEATURES, PERIODS, StyleLDA, cycle_features, harmonic_phase, lag, wrap  # noqa: E402

from locomotion.samples.synth import PROFILES, synth_walk  # noqa: E402

I = {f: i for i, f in enumerate(FEATURES)}


@pytest.mark.parametrize("name", ["basic", "female", "sneaky", "tired"])
@pytest.mark.parametrize("fps", [30, 120])
def test_cycles_recover_the_known_cadence_stance_and_right_strike(name, fps):
    walk = synth_walk(name, cycles=6, fps=fps, noise=0.0)
    profile = walk.profile
    found = cycle_features(walk.motion)
    X = found.features
    # 6 cycles generated, the clip starts and ends in mid-swing: 5 whole left-strike-to-left-strike cycles.
    assert len(X) >= 5
    assert not np.isnan(X).any()
    assert np.allclose(X[:, I["cadence"]], 120.0 / profile.cycle, rtol=0.02)
    # Soft synthetic landings read long with a rule made for real walks (the module docstring): within 0.12.
    for foot, column in (("left", "stance_L"), ("right", "stance_R")):
        error = X[:, I[column]].mean() - profile.stance_fraction(foot)
        assert -0.02 <= error <= 0.12, (foot, error)
    # The right strike's place: both strikes are read the same way, so no bias (synth places the right contact
    # so that both double supports are equal).
    right = (profile.stance("left") + profile.cycle - profile.stance("right")) / 2 / profile.cycle
    assert abs(X[:, I["right_strike"]].mean() - right) < 0.035
    single = 1.0 - X[:, I["stance_L"]] - X[:, I["stance_R"]] + X[:, I["double_support"]]
    assert np.all(single <= 1e-9)     # a walk: at every frame at least one foot is down


def test_stance_follows_a_longer_foot_flat():
    basic = PROFILES["basic"]
    slow = replace(basic, name="slow", foot_flat=basic.foot_flat * 2.0)
    a = cycle_features(synth_walk(basic, cycles=5, fps=60).motion).features
    b = cycle_features(synth_walk(slow, cycles=5, fps=60).motion).features
    # Left stance share up, right stance share down (the same right stance in a longer cycle), by at least half
    # of what the generator did.
    for foot, column in (("left", "stance_L"), ("right", "stance_R")):
        true = slow.stance_fraction(foot) - basic.stance_fraction(foot)
        found = b[:, I[column]].mean() - a[:, I[column]].mean()
        assert abs(true) > 0.04, (foot, true)
        assert np.sign(found) == np.sign(true) and abs(found) > 0.5 * abs(true), (foot, true, found)
    assert b[:, I["cadence"]].mean() < a[:, I["cadence"]].mean() * 0.95


def test_harmonic_phase_and_lag_read_a_known_curve():
    t = np.arange(41) / 40.0                                 # one cycle, both ends
    assert harmonic_phase(np.cos(2 * np.pi * (t - 0.3)), 1) == pytest.approx(0.3, abs=1e-6)
    assert harmonic_phase(np.cos(4 * np.pi * (t - 0.1)) + 5 * t, 2) == pytest.approx(0.1, abs=1e-6)  # drift removed
    a, b = np.cos(2 * np.pi * (t - 0.95)), np.cos(2 * np.pi * (t - 0.05))
    assert lag(a, b, 1) == pytest.approx(-0.1, abs=1e-6)     # wraps: a peaks 0.1 before b
    assert np.isnan(harmonic_phase(np.full(41, 2.0), 1))


def _takes(profile, seeds, arm_lag=None):
    return [cycle_features(synth_walk(profile, cycles=5, fps=30, noise=0.004, seed=s, arm_lag=arm_lag).motion).features
            for s in seeds]


def test_lda_tells_two_synthetic_timings_apart_on_held_out_takes():
    basic = PROFILES["basic"]
    # Same poses, other timing: longer foot flat, shorter push-off, a later arm.
    other = replace(basic, name="other", foot_flat=basic.foot_flat * 1.5, push_off=basic.push_off * 0.8,
                    right_foot_flat=basic.phases("right")[1] * 1.5, right_push_off=basic.phases("right")[2] * 0.8)
    takes = {("basic", s): X for s, X in zip(range(4), _takes(basic, range(4)))}
    takes.update({("other", s): X for s, X in zip(range(4), _takes(other, range(4)))})
    for held in takes:
        train = [k for k in takes if k != held]
        X = np.vstack([takes[k] for k in train])
        y = np.concatenate([[k[0]] * len(takes[k]) for k in train])
        model = StyleLDA(0.2).fit(X, y)
        assert model.predict_take(takes[held]) == held[0]
        posterior = np.exp(model.take_scores(takes[held]))
        assert posterior[list(model.classes).index(held[0])] > 0.9
        own = model.distances(takes[held])[:, list(model.classes).index(held[0])]
        assert np.all(np.isfinite(own))


def test_lda_is_not_broken_by_a_phase_that_wraps_around():
    rng = np.random.default_rng(1)
    n = 60
    X = rng.normal(0.0, 0.01, size=(2 * n, len(FEATURES))) + 0.5
    y = np.array(["a"] * n + ["b"] * n)
    column = I["ankle_phase_L"]
    assert PERIODS[column] == 1.0
    # Style a sits across the wrap (0.97 .. 0.03), style b at 0.1: as plain numbers a would straddle b.
    X[:n, column] = (rng.normal(0.0, 0.02, n)) % 1.0
    X[n:, column] = rng.normal(0.1, 0.02, n)
    model = StyleLDA(0.2).fit(X, y)
    test_a = np.full((5, len(FEATURES)), 0.5)
    test_a[:, column] = [0.98, 0.99, 0.0, 0.01, 0.02]
    test_b = np.full((5, len(FEATURES)), 0.5)
    test_b[:, column] = [0.08, 0.09, 0.1, 0.11, 0.12]
    assert model.predict_take(test_a) == "a"
    assert model.predict_take(test_b) == "b"
    assert np.all(wrap(np.array([0.98, 0.02]) - 0.0, 1.0) == pytest.approx([-0.02, 0.02]))
