"""TransferOptions: one definition of a transfer's choices, validated once; the transfer takes Analyses too."""
from __future__ import annotations

import math

import pytest

from locomotion import Analysis, TransferError, TransferOptions, analyse, read_bvh, transfer, write_bvh
from locomotion.samples.synth import synth_walk
from locomotion.timing.options import FIELDS, METHODS, SUCCESSION_METHODS, WARPS, field_help


@pytest.fixture(scope="module")
def pair():
    basic = synth_walk("basic", cycles=4, fps=30, noise=0.0).motion
    tired = synth_walk("tired", cycles=4, fps=30, noise=0.0).motion
    return basic, tired


@pytest.mark.parametrize("change, message", [
    ({"method": "magic"}, "unknown method 'magic'; use one of rhythm, shares, ratio, arclength"),
    ({"warp": "bendy"}, "unknown warp 'bendy'"),
    ({"succession": "literal"}, "unknown succession 'literal'; use one of natural, paper"),
    ({"cycles": 0}, "cycles must be a whole number from 1 to 100, got 0"),
    ({"cycles": 2.5}, "cycles must be a whole number"),
    ({"cycles": True}, "cycles must be a whole number"),
    ({"fps": -30.0}, "fps must be a positive number"),
    ({"fps": math.nan}, "fps must be a positive number"),
    ({"stretch": {"MS-ES": 0.0}}, "phase edit 'MS-ES': factor must be a positive number"),
    ({"stretch": ["MS-ES", 2]}, "stretch must map phase spans to factors"),
    ({"leg_timing": "no"}, "leg_timing must be true or false"),
])
def test_bad_options_fail_when_made_naming_the_field(change, message):
    with pytest.raises(TransferError, match=message.replace("(", r"\(").replace(")", r"\)")):
        TransferOptions(**change)


def test_options_from_a_job_mapping_reject_unknown_and_library_only_keys():
    assert TransferOptions.from_mapping({"method": "ratio", "cycles": 2, "fps": None}) == \
        TransferOptions(method="ratio", cycles=2)
    with pytest.raises(TransferError, match=r"unknown transfer parameter\(s\) \['speed'\]; known: "):
        TransferOptions.from_mapping({"speed": 2})
    with pytest.raises(TransferError, match=r"\['measure'\]"):
        TransferOptions.from_mapping({"measure": False})
    assert TransferOptions.from_mapping({"measure": False}, public_only=False).measure is False
    assert set(TransferOptions().to_dict()) == {"method", "succession", "warp", "leg_timing", "pelvis", "shift", "scale",
                                                "cycles", "stretch", "fps", "mirror_half"}


def test_every_field_has_help_and_the_choices_are_the_libraries():
    for name, spec in FIELDS.items():
        assert len(field_help(name)) > 15, name
    assert FIELDS["method"].metadata["choices"] == METHODS
    assert FIELDS["warp"].metadata["choices"] == WARPS
    assert FIELDS["succession"].metadata["choices"] == SUCCESSION_METHODS


def test_legs_get_warps_of_their_own_only_where_the_method_carries_contact_timing():
    assert TransferOptions().legs_on_own_warps
    for off in ({"leg_timing": False}, {"method": "ratio"}, {"method": "arclength"}, {"warp": "linear"},
                {"stretch": {"MS-ES": 1.2}}, {"lock": False}):
        assert not TransferOptions(**off).legs_on_own_warps, off


def test_options_and_keywords_give_the_same_transfer(pair):
    basic, tired = pair
    by_options, report = transfer(basic, [(tired, 1.0)], TransferOptions(cycles=2, method="shares"))
    by_keywords, again = transfer(basic, [(tired, 1.0)], cycles=2, method="shares")
    assert write_bvh(by_options) == write_bvh(by_keywords)
    assert report["cycles"] == again["cycles"] == 2 and report["method"] == "shares"


def test_a_transfer_on_analyses_is_the_transfer_on_motions(pair):
    basic, tired = pair
    a, b = analyse(basic), analyse(tired)
    assert isinstance(a, Analysis)
    from_motions, report_m = transfer(basic, [(tired, 1.0)])
    from_analyses, report_a = transfer(a, [(b, 1.0)])
    assert write_bvh(from_motions) == write_bvh(from_analyses)
    assert report_m == report_a


def test_a_stored_analysis_asked_for_the_other_foot_builds_that_cycle_once(shared_data):
    walk = analyse(read_bvh(shared_data / "bandai" / "walk_sad_001.bvh"))
    other = "right" if walk.cycle.foot == "left" else "left"
    on_other = analyse(walk, foot=other)
    assert on_other.cycle.foot == other and on_other.keytimes is walk.keytimes   # nothing detected again
    assert analyse(walk, foot=other).cycle is on_other.cycle                      # and built once
    fresh = analyse(walk.motion, foot=other)
    assert (fresh.cycle.start, fresh.cycle.end) == (on_other.cycle.start, on_other.cycle.end)
    assert write_bvh(fresh.cycle.motion) == write_bvh(on_other.cycle.motion)


def test_analysis_errors_name_the_clip_and_keep_their_kind(pair):
    basic, _ = pair
    standing = basic.with_channels(basic.channels[:1].repeat(60, axis=0))
    from locomotion import CycleError
    with pytest.raises(CycleError, match="timing source 1"):
        transfer(basic, [(standing, 1.0)])
    with pytest.raises(CycleError, match="^input"):
        analyse(standing, require_cycle=True, what="input")
