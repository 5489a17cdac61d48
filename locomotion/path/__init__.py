"""Path synthesis (paper V-2): a clip walked along a ground path, re-timed segment by segment.

    options.py      SynthesisOptions, the synthesis's choices (foot lock, end, hand-over, mirror_half)
    geometry.py     GroundPath, make_path, path_points: the path JSON as a dense ground curve
    schedule.py     Segment, parse_schedule, schedule_clip_keys: which timing drives which part
    sources.py      the cycles each segment walks: retimed_cycles (default), plain_cycles
    inplace.py      loop cycles walking on the spot, on one canonical phase
    synthesize.py   synthesize(): time warp, pose blend, placing on the path, foot lock
    report.py       the synthesis report

The foot lock is gait.footlock.lock_path.
"""
