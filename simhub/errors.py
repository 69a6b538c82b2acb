"""The one error type shoal raises for bad parameters and bad input, and its validators."""

from __future__ import annotations

import numpy as np


class ShoalError(ValueError):
    """A bad parameter or bad input: the message names the value and what was expected."""


def require_positive(name: str, value: float) -> float:
    """Return `value` as a float if it is finite and > 0, else raise ShoalError."""
    v = float(value)
    if not np.isfinite(v) or v <= 0.0:
        raise ShoalError(f"{name} must be a finite number > 0, got {value!r}")
    return v


def require_non_negative(name: str, value: float) -> float:
    """Return `value` as a float if it is finite and >= 0, else raise ShoalError."""
    v = float(value)
    if not np.isfinite(v) or v < 0.0:
        raise ShoalError(f"{name} must be a finite number >= 0, got {value!r}")
    return v


def require_finite(name: str, array: np.ndarray) -> np.ndarray:
    """Return `array` if every entry is finite, else raise ShoalError naming the first bad one."""
    a = np.asarray(array, dtype=np.float64)
    bad = ~np.isfinite(a)
    if bad.any():
        index = tuple(int(i) for i in np.argwhere(bad)[0])
        raise ShoalError(f"{name} must be finite, got {float(a[index])} at index {index}")
    return a


def require_choice(name: str, value: str, choices: tuple[str, ...]) -> str:
    """Return `value` if it is one of `choices`, else raise ShoalError listing them."""
    if value not in choices:
        raise ShoalError(f"{name} must be one of {', '.join(choices)}, got {value!r}")
    return value
