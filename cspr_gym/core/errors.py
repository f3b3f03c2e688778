"""Input validation that names the parameter, its value and what is allowed.

One rule everywhere: a number is an int or a float (numpy's too), never a bool or a string; a
whole number is an int, never a float that happens to be whole; a flag is a bool. Nothing is
coerced: a value of the wrong kind is refused, naming it.
"""

from __future__ import annotations

import math
import numbers

import numpy as np


class InfeasibleTrajectoryError(ValueError):
    """A trajectory violates a sufficient condition of the paper or has a non-positive tension."""


def _is_number(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def check_finite(name: str, value) -> None:
    """All of `value` (a number or an array of numbers) is finite."""
    arr = np.asarray(value)
    if arr.dtype.kind not in "iuf":
        raise ValueError(f"{name} must be finite numbers; got {value!r}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite; got {value!r}")


def _interval(low, high, low_open, high_open) -> str:
    lo = "-inf" if low is None else f"{low:g}"
    hi = "inf" if high is None else f"{high:g}"
    return ("(" if low_open or low is None else "[") + f"{lo}, {hi}" + (")" if high_open or high is None else "]")


def check_range(name: str, value, low: float | None = None, high: float | None = None,
                low_open: bool = False, high_open: bool = False) -> float:
    """Check that value is a finite number with low <= value <= high (open where asked); return it as float."""
    if not _is_number(value):
        raise ValueError(f"{name} must be a number; got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite; got {value!r}")
    lo_ok = low is None or (v > low if low_open else v >= low)
    hi_ok = high is None or (v < high if high_open else v <= high)
    if not (lo_ok and hi_ok):
        raise ValueError(f"{name} must be in {_interval(low, high, low_open, high_open)}; got {v:g}")
    return v


def check_int(name: str, value, low: int | None = None, high: int | None = None) -> int:
    """Check that value is a whole number (an int, not a bool or a float) in [low, high]; return it."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        allowed = "a whole number" + (f" >= {low}" if low is not None and high is None else "")
        if low is not None and high is not None:
            allowed += f" in [{low}, {high}]"
        raise ValueError(f"{name} must be {allowed}; got {value!r}")
    v = int(value)
    if (low is not None and v < low) or (high is not None and v > high):
        allowed = f">= {low}" if high is None else (f"<= {high}" if low is None else f"in [{low}, {high}]")
        raise ValueError(f"{name} must be a whole number {allowed}; got {v}")
    return v


def check_bool(name: str, value) -> bool:
    """Check that value is True or False (a bool, not a string or a number); return it."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be True or False; got {value!r}")
    return bool(value)


def check_choice(name: str, value, choices) -> str:
    """Check that value is one of `choices`; return it."""
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{name} must be one of {list(choices)}; got {value!r}")
    return value
