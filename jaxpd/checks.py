"""Input validation: every failure is a ValueError that names the parameter and its range."""

from __future__ import annotations

import numbers

import numpy as np


def require(condition: bool, message: str) -> None:
    """Raise ``ValueError(message)`` unless ``condition``."""
    if not condition:
        raise ValueError(message)


def _concrete(value):
    """The value as a numpy array, or None when it is a tracer (inside jit / vmap / grad)."""
    if isinstance(value, numbers.Number):
        return np.asarray(value)
    try:
        return np.asarray(value)
    except Exception:  # jax tracers refuse conversion: nothing to check at trace time
        return None


def require_positive(name: str, value, unit: str = "") -> None:
    """``value > 0`` (elementwise) and finite."""
    arr = _concrete(value)
    if arr is None:
        return
    suffix = f" {unit}" if unit else ""
    require(bool(np.all(np.isfinite(arr)) and np.all(arr > 0)), f"{name} must be > 0{suffix}, got {value}")


def require_range(name: str, value, low: float, high: float) -> None:
    """``low < value < high`` (elementwise, open interval)."""
    arr = _concrete(value)
    if arr is None:
        return
    require(
        bool(np.all(np.isfinite(arr)) and np.all(arr > low) and np.all(arr < high)),
        f"{name} must be in ({low}, {high}), got {value}",
    )


def require_choice(name: str, value, choices) -> None:
    """``value`` is one of ``choices``."""
    require(value in choices, f"{name} must be one of {', '.join(map(repr, choices))}, got {value!r}")
