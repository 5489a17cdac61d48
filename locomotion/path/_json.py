"""Checks of JSON values shared by the path, schedule and synthesis-option validation."""
from __future__ import annotations

import numpy as np


def finite_number(value) -> bool:
    """A JSON number that is a finite float (not a bool, NaN, infinity or an integer past float range)."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return bool(np.isfinite(float(value)))
    except OverflowError:
        return False
