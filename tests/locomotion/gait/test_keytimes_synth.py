"""Key times, foot phases and loop cycles on synthetic walks whose ground truth is known."""
from __future__ import annotations

import numpy as np
import pytest

from locomotion.gait.cycle import repeat
from locomotion.gait.loop import build_cycle
from locomotion.gait.keytimes import KeyTimes, detect_keytimes, override_stances
from locomotion.core.kinematics import global_pose
from locomotion.quality.measures import frame_moves
from locomotion.quality.skate import seam_ratio
from locomotion.pipeline import analyse
from locomotion.gait.rig import find_rig, measure_body
from locomotion.samples.synth import PROFILES, synth_walk

# Issue 3: SS and ES within 1 frame at 30 fps (2 at 120 fps) for at least 95% of stances, MS within 2 (4).
TOLERANCE = {30: (1, 2), 120: (2, 4)}


def _match(detected, truth):
    """(true, detected) pairs by foot and nearest SS, and the counts of missed and invented stances."""
    pairs, used = [], set()
    for t in truth:
        options = [(abs(d.ss - t.ss), k) for k, d in enumerate(detected) if d.foot == t.foot and k not in used]
        if options and min(options)[0] <= max(3, 0.25 * (t.es - t.ss)):
            k = min(options)[1]
            used.add(k)
            pairs.append((t, detected[k]))
    return pairs, len(truth) - len(pairs), len(detected) - len(used)


@pytest.fixture(scope="module", params=[30, 120])
def detections(request):
    fps = request.param
    out = []
    for seed in (0, 1, 2):  # three noise draws: 192 stances, so 95% is not decided by one or two of them
        for name in PROFILES:
            walk = synth_walk(name, cycles=4, fps=fps, noise=0.005, seed=seed)
            out.append((name, walk, detect_keytimes(walk.motion)))
    return fps, out


def test_no_stance_missed_or_invented(detections):
    fps, runs = detections
    for name, walk, keytimes in runs:
        _, missed, invented = _match(keytimes.stances, walk.stances)
        assert (missed, invented) == (0, 0), (fps, name, keytimes.stances, walk.stances)


def test_key_times_within_the_issue_tolerance(detections):
    fps, runs = detections
    edge, middle = TOLERANCE[fps]
    errors = {"ss": [], "es": [], "ms": []}
    for name, walk, keytimes in runs:
        for truth, found in _match(keytimes.stances, walk.stances)[0]:
            for key in errors:
                errors[key].append(abs(getattr(found, key) - getattr(truth, key)))
    errors = {k: np.array(v) for k, v in errors.items()}
    assert np.mean(errors["ss"] <= edge) >= 0.95, errors["ss"]
    assert np.mean(errors["es"] <= edge) >= 0.95, errors["es"]
    assert np.mean(errors["ms"] <= middle) >= 0.95, errors["ms"]


def test_strike_kind_follows_the_profile(detections):
    _, runs = detections
    for name, walk, keytimes in runs:
        strikes = {s.strike for s in keytimes.stances}
        assert strikes == {walk.profile.strike}, (name, strikes)


def test_foot_phases_follow_table_2(detections):
    # Foot flat and push off are the long phases of a tired and a sneaky walk respectively (Table 2).
    fps, runs = detections
    tables = {name: keytimes.phase_table() for name, _, keytimes in runs[:len(PROFILES)]}
    assert tables["tired"]["left"]["ff"] > 2 * tables["tired"]["left"]["po"]
    assert tables["sneaky"]["left"]["po"] > tables["tired"]["left"]["po"]
    for name, walk, _ in runs:
        profile = walk.profile
        stance = (profile.foot_strike + profile.foot_flat + profile.push_off) * fps
        measured = sum(tables[name]["left"][k] for k in ("fs", "ff", "po"))
        assert abs(measured - stance) <= 0.1 * stance + 2, (name, measured, stance)


@pytest.mark.parametrize("naming,units,up", [("cmu", "cmu", "y"), ("mixamo", "m", "z"), ("bandai", "inches", "z")])
def test_key_times_do_not_depend_on_names_units_or_axes(naming, units, up):
    reference = detect_keytimes(synth_walk("basic", cycles=3, fps=60).motion).stances
    other = detect_keytimes(synth_walk("basic", cycles=3, fps=60, naming=naming, units=units, up=up).motion).stances
    assert [(s.foot, s.ss, s.ms, s.es) for s in other] == [(s.foot, s.ss, s.ms, s.es) for s in reference]


def test_standing_still_reports_no_stances():
    walk = synth_walk("basic", cycles=2, fps=30)
    still = walk.motion.with_channels(np.repeat(walk.motion.channels[:1], 60, axis=0))
    keytimes = detect_keytimes(still)
    assert keytimes.stances == [] and "not locomotion" in keytimes.reason


def test_caller_overrides_replace_detected_key_times():
    walk = synth_walk("basic", cycles=3, fps=30)
    detected = detect_keytimes(walk.motion)
    rows = [{"foot": t.foot, "ss": t.ss, "ff": t.ff, "ms": t.ms, "ho": t.ho, "es": t.es} for t in walk.stances]
    overridden = override_stances(detected, rows)
    assert [(s.ss, s.ms, s.es) for s in overridden.stances] == [(t.ss, t.ms, t.es) for t in walk.stances]
    with pytest.raises(ValueError, match="stance 0 .*ss <= ff <= ms <= ho <= es"):
        override_stances(detected, [{"foot": "left", "ss": 10, "ms": 5, "es": 20}])
    with pytest.raises(ValueError, match="foot must be 'left' or 'right'"):
        override_stances(detected, [{"foot": "middle", "ss": 1, "ms": 2, "es": 3}])


@pytest.mark.parametrize("profile", ["basic", "jogging", "tired", "sneaky"])
def test_synthetic_loop_cycle_is_seamless_and_keeps_its_key_times(profile):
    walk = synth_walk(profile, cycles=4, fps=60, noise=0.005, seed=2)
    analysis = analyse(walk.motion)
    cycle = analysis.cycle
    period = int(round(walk.profile.cycle * 60))
    assert abs(cycle.frames - period) <= 1
    looped = global_pose(repeat(cycle, 3))
    median = float(np.median(frame_moves(analysis.pose, analysis.rig["pelvis"])))
    assert seam_ratio(looped, analysis.rig["pelvis"], [cycle.frames, 2 * cycle.frames], median) <= 1.5
    # Its key times are the clip's detected ones relative to its start (or one period away, where they wrap),
    # and those lie near the ground truth (detector accuracy itself is tested above).
    assert cycle.keytimes[0].kind == "SS" and cycle.keytimes[0].frame == 0
    assert len(cycle.keytimes) == 6
    detected = {(kind, s.foot, getattr(s, kind.lower())) for s in analysis.keytimes.stances for kind in ("SS", "MS", "ES")}
    true_events = [(kind, t.foot, getattr(t, kind.lower())) for t in walk.stances for kind in ("SS", "MS", "ES")]
    for key in cycle.keytimes:
        frames = {cycle.start + key.frame + shift for shift in (-cycle.frames, 0, cycle.frames)}
        assert any((key.kind, key.foot, f) in detected for f in frames), (profile, key)
        gaps = [abs(f - t) for f in frames for kind, foot, t in true_events if (kind, foot) == (key.kind, key.foot)]
        assert min(gaps) <= 0.1 * 60, (profile, key, gaps)
    # One stride of travel per cycle, in leg lengths.
    stride = np.linalg.norm(cycle.displacement) / analysis.body.leg_length
    assert stride == pytest.approx(walk.profile.stride, rel=0.05)


def test_a_cycle_needs_two_stances_of_one_foot():
    walk = synth_walk("basic", cycles=4, fps=30)
    motion = walk.motion
    rig = find_rig(motion.skeleton)
    body = measure_body(motion, rig)
    keytimes = detect_keytimes(motion, rig, body)
    one_each = KeyTimes([keytimes.of_foot("left")[0], keytimes.of_foot("right")[0]], keytimes.fps, keytimes.frames)
    with pytest.raises(ValueError, match=r"the clip holds a left stance \(frames \d+-\d+\) and a right stance \(frames \d+-\d+\); a loop cycle needs "
                                         r"SS of one foot and that foot's next SS"):
        build_cycle(motion, one_each, rig, body)


def test_stepping_on_the_spot_keeps_its_stances_and_cycle():
    walking = synth_walk("basic", cycles=3, fps=30, noise=0.005, seed=4)
    on_the_spot = synth_walk("basic", cycles=3, fps=30, noise=0.005, seed=4, in_place=True)
    stances = detect_keytimes(on_the_spot.motion).stances
    assert [s.foot for s in stances] == [t.foot for t in on_the_spot.stances]
    assert len(stances) == len(detect_keytimes(walking.motion).stances)
    cycle = analyse(on_the_spot.motion).cycle
    assert np.linalg.norm(cycle.displacement) < 0.05 * analyse(on_the_spot.motion).body.leg_length


def test_fast_filters_and_statistics_give_scipys_and_numpys_numbers():
    """The detector's own Savitzky-Golay map, percentile and median, and the batched DTW of loop candidates,
    against the library calls they stand in for."""
    from scipy.signal import savgol_filter

    from locomotion.gait.loop import dtw_path, dtw_paths
    from locomotion.gait.contact import percentile, savgol
    from locomotion.gait.contact import median_rows
    rng = np.random.default_rng(5)
    for frames, window, degree, deriv in ((12, 11, 3, 0), (40, 11, 2, 1), (390, 9, 3, 0), (1200, 5, 2, 1)):
        track = rng.normal(size=(frames, 3)) * 40.0
        expected = savgol_filter(track, window, degree, deriv=deriv, axis=0, mode="interp")
        assert np.allclose(savgol(track, window, degree, deriv), expected, rtol=0, atol=1e-9)
    for size in (1, 2, 7, 130, 391):
        values = np.round(rng.normal(size=size), 2)
        for q in (0, 5, 37.5, 95, 98, 100):
            assert percentile(values, q) == float(np.percentile(values, q))
        assert median_rows(values) == np.median(values)
    costs = [rng.random(shape) for shape in ((30, 28), (2, 5), (41, 41), (1, 3))]
    for (mapping, cost), cost_matrix in zip(dtw_paths(costs), costs):
        alone_mapping, alone_cost = dtw_path(cost_matrix)
        assert np.array_equal(mapping, alone_mapping) and cost == alone_cost
