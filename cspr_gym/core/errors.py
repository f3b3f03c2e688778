"""Input validation that names the parameter, its value and what is allowed.

One rule everywhere: a number is an int or a float (numpy's too), never a bool or a string; a
whole number is an int, never a float that happens to be whole; a flag is a bool. Nothing is
coerced: a value of the wrong kind is refused, naming it.
"""

from __future__ import annotations

import math
import numbers
import reprlib

import numpy as np

_REPR = reprlib.Repr()
for _attr, _n in (("maxlevel", 4), ("maxdict", 8), ("maxlist", 8), ("maxtuple", 8), ("maxset", 8),
                  ("maxfrozenset", 8), ("maxdeque", 8), ("maxarray", 8), ("maxstring", 120), ("maxother", 120),
                  ("maxlong", 60)):
    setattr(_REPR, _attr, _n)


def short_repr(value, limit: int = 200) -> str:
    """repr(value) for a message, in bounded work and length: nested or long values are cut
    (with ...), so quoting a hostile input never writes out gigabytes."""
    try:
        text = _REPR.repr(value)
    except Exception:  # a repr that fails must not hide the message it is quoted in
        text = f"<{type(value).__name__}>"
    return text if len(text) <= limit else text[:limit - 3] + "..."


class InfeasibleTrajectoryError(ValueError):
    """A trajectory violates a sufficient condition of the paper or has a non-positive tension."""


def _is_number(value) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def check_finite(name: str, value) -> None:
    """All of `value` (a number or an array of numbers) is finite."""
    arr = np.asarray(value)
    if arr.dtype.kind not in "iuf":
        raise ValueError(f"{name} must be finite numbers; got {short_repr(value)}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite; got {short_repr(value)}")


def _interval(low, high, low_open, high_open) -> str:
    lo = "-inf" if low is None else f"{low:g}"
    hi = "inf" if high is None else f"{high:g}"
    return ("(" if low_open or low is None else "[") + f"{lo}, {hi}" + (")" if high_open or high is None else "]")


def check_range(name: str, value, low: float | None = None, high: float | None = None,
                low_open: bool = False, high_open: bool = False) -> float:
    """Check that value is a finite number with low <= value <= high (open where asked); return it as float."""
    if not _is_number(value):
        raise ValueError(f"{name} must be a number; got {short_repr(value)}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite; got {short_repr(value)}")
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
        raise ValueError(f"{name} must be {allowed}; got {short_repr(value)}")
    v = int(value)
    if (low is not None and v < low) or (high is not None and v > high):
        allowed = f">= {low}" if high is None else (f"<= {high}" if low is None else f"in [{low}, {high}]")
        raise ValueError(f"{name} must be a whole number {allowed}; got {v}")
    return v


def check_bool(name: str, value) -> bool:
    """Check that value is True or False (a bool, not a string or a number); return it."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be True or False; got {short_repr(value)}")
    return bool(value)


def check_choice(name: str, value, choices) -> str:
    """Check that value is one of `choices`; return it."""
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{name} must be one of {list(choices)}; got {short_repr(value)}")
    return value
