"""Plane shapes of a problem description (host side, numpy): which lattice nodes they hold.

A shape is a one-key dict, as in a problem file (m)::

    {"rectangle": [xmin, ymin, xmax, ymax]}
    {"circle": [x, y, radius]}
    {"polygon": [[x0, y0], [x1, y1], ...]}            # at least 3 vertices, closed implicitly
    {"raster": {"origin": [x0, y0], "spacing": s,      # a node mask: cells[j][i] = 1 holds
                "cells": [[0, 1, ...], ...]}}           # the square [x0 + i s, x0 + (i+1) s) × ...

Boundaries are inclusive (to a tolerance of 1e-9 of the lattice spacing).
"""

from __future__ import annotations

import numpy as np

from jaxpd.checks import require

SHAPES = ("rectangle", "circle", "polygon", "raster")


def _numbers(key: str, value, n: int | None = None) -> np.ndarray:
    arr = np.asarray(value, float) if isinstance(value, (list, tuple)) else None
    require(arr is not None and arr.ndim >= 1 and np.all(np.isfinite(arr)) and (n is None or arr.shape == (n,)),
            f"{key} must be a list of {n if n else 'finite'} numbers (m), got {value!r}")
    return arr


def check_shape(key: str, shape) -> None:
    """ValueError naming ``key`` unless ``shape`` is a valid shape dict (module docstring)."""
    require(isinstance(shape, dict) and len(shape) == 1 and next(iter(shape)) in SHAPES,
            f"{key} must be one of {{{', '.join(f'{s} = ...' for s in SHAPES)}}}, got {shape!r}")
    kind, value = next(iter(shape.items()))
    key = f"{key}.{kind}"
    if kind == "rectangle":
        x0, y0, x1, y1 = _numbers(key, value, 4)
        require(x1 > x0 and y1 > y0, f"{key} must be [xmin, ymin, xmax, ymax] with xmax > xmin, ymax > ymin (m), "
                f"got {value!r}")
    elif kind == "circle":
        r = _numbers(key, value, 3)[2]
        require(r > 0, f"{key} radius must be > 0 m, got {r}")
    elif kind == "polygon":
        pts = np.asarray(value, float) if isinstance(value, (list, tuple)) else np.zeros(0)
        require(pts.ndim == 2 and pts.shape[1] == 2 and len(pts) >= 3 and np.all(np.isfinite(pts)),
                f"{key} must be a list of at least 3 [x, y] vertices (m), got {value!r}")
    else:
        require(isinstance(value, dict) and set(value) == {"origin", "spacing", "cells"},
                f"{key} must have exactly the keys origin, spacing, cells, got {value!r}")
        _numbers(f"{key}.origin", value["origin"], 2)
        require(float(value["spacing"]) > 0, f"{key}.spacing must be > 0 m, got {value['spacing']!r}")
        cells = np.asarray(value["cells"])
        require(cells.ndim == 2 and cells.size > 0 and np.isin(cells, (0, 1)).all(),
                f"{key}.cells must be a non-empty 2D list of 0/1, got shape {cells.shape}")


def contains(shape: dict, x: np.ndarray, y: np.ndarray, tol: float) -> np.ndarray:
    """Whether the points ``(x, y)`` (m, any equal shapes) lie in ``shape`` (boundary within ``tol`` m included)."""
    kind, value = next(iter(shape.items()))
    if kind == "rectangle":
        x0, y0, x1, y1 = value
        return (x >= x0 - tol) & (x <= x1 + tol) & (y >= y0 - tol) & (y <= y1 + tol)
    if kind == "circle":
        cx, cy, r = value
        return np.hypot(x - cx, y - cy) <= r + tol
    if kind == "polygon":
        return _in_polygon(np.asarray(value, float), x, y, tol)
    origin, spacing, cells = np.asarray(value["origin"], float), float(value["spacing"]), np.asarray(value["cells"])
    i = np.floor((x - origin[0]) / spacing).astype(int)
    j = np.floor((y - origin[1]) / spacing).astype(int)
    inside = (i >= 0) & (j >= 0) & (i < cells.shape[1]) & (j < cells.shape[0])
    return inside & (cells[np.clip(j, 0, cells.shape[0] - 1), np.clip(i, 0, cells.shape[1] - 1)] == 1)


def _in_polygon(vertices: np.ndarray, x: np.ndarray, y: np.ndarray, tol: float) -> np.ndarray:
    """Even–odd rule, plus points within ``tol`` of an edge."""
    inside = np.zeros(np.shape(x), bool)
    near = np.zeros(np.shape(x), bool)
    for (xa, ya), (xb, yb) in zip(vertices, np.roll(vertices, -1, axis=0)):
        crosses = (ya > y) != (yb > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            x_cross = xa + (y - ya) * (xb - xa) / (yb - ya)
        inside ^= crosses & (x < x_cross)
        length2 = (xb - xa) ** 2 + (yb - ya) ** 2
        t = np.clip(((x - xa) * (xb - xa) + (y - ya) * (yb - ya)) / length2, 0.0, 1.0)
        near |= np.hypot(x - (xa + t * (xb - xa)), y - (ya + t * (yb - ya))) <= tol
    return inside | near


def bounds(shape: dict) -> tuple[float, float, float, float]:
    """The bounding box ``(xmin, ymin, xmax, ymax)`` of ``shape`` (m)."""
    kind, value = next(iter(shape.items()))
    if kind == "rectangle":
        return tuple(float(v) for v in value)
    if kind == "circle":
        cx, cy, r = value
        return (cx - r, cy - r, cx + r, cy + r)
    if kind == "polygon":
        pts = np.asarray(value, float)
        return (*pts.min(axis=0), *pts.max(axis=0))
    (x0, y0), s, cells = value["origin"], float(value["spacing"]), np.asarray(value["cells"])
    return (x0, y0, x0 + cells.shape[1] * s, y0 + cells.shape[0] * s)
