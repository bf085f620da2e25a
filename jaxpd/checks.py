"""Input validation: every failure is a ValueError that names the parameter and its range; a
value that jaxpd adjusts (rounded to whole steps, clamped) gives a :class:`JaxpdWarning`."""

from __future__ import annotations

import numbers
import os
import warnings

import jax
import numpy as np


class JaxpdWarning(UserWarning):
    """jaxpd used a value other than the one given (and says which), or a result needs a caveat."""


def warn(message: str) -> None:
    """Issue ``message`` as a :class:`JaxpdWarning` (the ``jaxpd`` command prints it as one line)."""
    warnings.warn(message, JaxpdWarning, stacklevel=3)


def require(condition: bool, message: str) -> None:
    """Raise ``ValueError(message)`` unless ``condition``."""
    if not condition:
        raise ValueError(message)


def require_dtype_enabled(dtype) -> None:
    """``dtype`` is one JAX computes in as it is: float64 needs ``jax_enable_x64`` (checked
    without creating an array, so nothing compiles)."""
    require(jax.dtypes.canonicalize_dtype(dtype) == np.dtype(dtype),
            "dtype float64 needs 64-bit JAX: call jax.config.update('jax_enable_x64', True) first")


def _concrete(name: str, value, requirement: str):
    """``value`` as a numpy array of numbers; None when it is a tracer (inside jit / vmap / grad:
    nothing to check at trace time); ValueError "``name`` must be ``requirement``" otherwise."""
    try:
        arr = np.asarray(value)
    except Exception:  # jax tracers refuse conversion
        return None
    require(arr.dtype.kind in "iuf", f"{name} must be {requirement}, got {value!r} ({type(value).__name__})")
    return arr


def _given(value, arr: np.ndarray, good: np.ndarray) -> str:
    """``value`` as a message shows it: itself, or for an array of more than a few entries its
    shape and how many entries fail (``good`` is False there)."""
    if arr.size <= 6:
        return str(value)
    bad = int(arr.size - np.count_nonzero(good))
    return f"an array of shape {arr.shape} with {bad} {'entry that is' if bad == 1 else 'entries that are'} not"


def require_positive(name: str, value, unit: str = "") -> None:
    """``value > 0`` (elementwise) and finite."""
    suffix = f" {unit}" if unit else ""
    arr = _concrete(name, value, f"a number > 0{suffix}")
    if arr is None:
        return
    good = np.isfinite(arr) & (arr > 0)
    require(bool(np.all(good)), f"{name} must be > 0{suffix}, got {_given(value, arr, good)}")


def require_finite(name: str, value, unit: str = "") -> None:
    """``value`` is a finite number (elementwise)."""
    requirement = f"a finite number ({unit})" if unit else "a finite number"
    arr = _concrete(name, value, requirement)
    if arr is None:
        return
    good = np.isfinite(arr)
    require(bool(np.all(good)), f"{name} must be {requirement}, got {_given(value, arr, good)}")


def require_range(name: str, value, low: float, high: float) -> None:
    """``low < value < high`` (elementwise, open interval)."""
    arr = _concrete(name, value, f"a number in ({low}, {high})")
    if arr is None:
        return
    good = np.isfinite(arr) & (arr > low) & (arr < high)
    require(bool(np.all(good)), f"{name} must be in ({low}, {high}), got {_given(value, arr, good)}")


def require_flag(name: str, value) -> None:
    """``value`` is True or False (a bool, not a truthy string or number)."""
    require(isinstance(value, (bool, np.bool_)), f"{name} must be True or False, got {value!r} ({type(value).__name__})")


def require_choice(name: str, value, choices) -> None:
    """``value`` is one of ``choices``."""
    require(value in choices, f"{name} must be one of {', '.join(map(repr, choices))}, got {value!r}")


def require_case(value, cases) -> None:
    """``value`` is one of the integer paper ``cases`` (not a bool or a float equal to one)."""
    require(isinstance(value, numbers.Integral) and not isinstance(value, (bool, np.bool_)) and value in cases,
            f"case must be one of {', '.join(map(str, cases))} (an integer), got {value!r}")


def require_shape(name: str, value, shape: tuple[int, ...]) -> None:
    """``value`` is an array of shape ``shape`` (no broadcasting)."""
    require(np.shape(value) == tuple(shape), f"{name} must have shape {tuple(shape)}, got {np.shape(value)}")


def require_model_inputs(shape: tuple[int, int], *, no_fail=None, load=None, velocity_bc=None) -> None:
    """The array arguments of a model builder fit a lattice of ``shape`` ``(ny, nx)``: ``no_fail``
    ``(ny, nx)``; ``load`` ``(2, ny, nx)`` finite (N); ``velocity_bc`` a pair ``(mask, velocity)``
    of ``(2, ny, nx)`` arrays, the velocity finite (m/s). Each may be None."""
    vector = (2,) + tuple(shape)
    if no_fail is not None:
        require_shape("no_fail", no_fail, shape)
    if load is not None:
        require_shape("load", load, vector)
        require_finite("load", load, "N")
    if velocity_bc is not None:
        require(isinstance(velocity_bc, tuple) and len(velocity_bc) == 2,
                f"velocity_bc must be a pair (mask, velocity), got {type(velocity_bc).__name__}")
        require_shape("velocity_bc mask", velocity_bc[0], vector)
        require_shape("velocity_bc velocity", velocity_bc[1], vector)
        require_finite("velocity_bc velocity", velocity_bc[1], "m/s")


def available_memory() -> int | None:
    """Memory (bytes) the host can still give this process: MemAvailable of /proc/meminfo, else
    the free physical pages (``os.sysconf``); None if neither is known."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def require_memory(needed: float, what: str, hint: str) -> None:
    """Refuse a build estimated to need ``needed`` bytes when the host has less available.

    ``what``: the size that needs it (e.g. "4,000 nodes and 96,000 bonds"); ``hint``: what to change.
    """
    free = available_memory()
    require(free is None or needed <= free,
            f"{what} need about {needed / 1e9:.3g} GB of memory, more than the {(free or 0) / 1e9:.3g} GB "
            f"available: {hint}")
