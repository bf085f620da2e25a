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

import sys

import numpy as np

from jaxpd.checks import require

SHAPES = ("rectangle", "circle", "polygon", "raster")


def is_number(value) -> bool:
    """Whether ``value`` is a number as a problem file gives it: an int or float (not a bool), finite in float64."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and abs(value) <= sys.float_info.max


def _numbers(key: str, value, names: tuple) -> list:
    """``value`` as floats: a list of one number (m) per name of ``names``."""
    require(isinstance(value, (list, tuple)) and len(value) == len(names) and all(is_number(v) for v in value),
            f"{key} must be {len(names)} numbers [{', '.join(names)}] (m), got {value!r}")
    return [float(v) for v in value]


def _cells(key: str, cells) -> None:
    """A raster's ``cells``: a non-empty 2D list of 0/1, its rows of one length."""
    rows = isinstance(cells, (list, tuple)) and len(cells) > 0 and all(
        isinstance(row, (list, tuple)) and len(row) == len(cells[0]) > 0 for row in cells)
    require(rows and all(c in (0, 1) for row in cells for c in row),
            f"{key} must be a non-empty 2D list of 0/1, its rows of one length (cells[j][i], j along y)")


def check_shape(key: str, shape, kind_key: str | None = None) -> None:
    """ValueError naming ``key`` unless ``shape`` is a valid shape dict (module docstring); its kind
    shows as ``kind_key`` in the messages when given (a point set's ``box`` is a rectangle)."""
    require(isinstance(shape, dict) and len(shape) == 1 and next(iter(shape)) in SHAPES,
            f"{key} must be one of {{{', '.join(f'{s} = ...' for s in SHAPES)}}}, got {shape!r}")
    kind, value = next(iter(shape.items()))
    key = f"{key}.{kind_key or kind}"
    if kind == "rectangle":
        x0, y0, x1, y1 = _numbers(key, value, ("xmin", "ymin", "xmax", "ymax"))
        require(x1 > x0 and y1 > y0, f"{key} must be [xmin, ymin, xmax, ymax] with xmax > xmin, ymax > ymin (m), "
                f"got {value!r}")
    elif kind == "circle":
        r = _numbers(key, value, ("x", "y", "radius"))[2]
        require(r > 0, f"{key} radius must be > 0 m, got {r}")
    elif kind == "polygon":
        require(isinstance(value, (list, tuple)) and len(value) >= 3,
                f"{key} must be a list of at least 3 [x, y] vertices (m), got {value!r}")
        for j, vertex in enumerate(value):
            _numbers(f"{key}[{j}]", vertex, ("x", "y"))
    else:
        require(isinstance(value, dict) and set(value) == {"origin", "spacing", "cells"},
                f"{key} must have exactly the keys origin, spacing, cells, got {value!r}")
        _numbers(f"{key}.origin", value["origin"], ("x0", "y0"))
        spacing = value["spacing"]
        require(is_number(spacing) and spacing > 0, f"{key}.spacing must be a number > 0 (m), got {spacing!r}")
        _cells(f"{key}.cells", value["cells"])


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
    i = np.floor((x - origin[0]) / spacing)  # clipped before the cast to int: far cells overflow it
    j = np.floor((y - origin[1]) / spacing)
    inside = (i >= 0) & (j >= 0) & (i < cells.shape[1]) & (j < cells.shape[0])
    i, j = np.clip(i, 0, cells.shape[1] - 1).astype(int), np.clip(j, 0, cells.shape[0] - 1).astype(int)
    return inside & (cells[j, i] == 1)


def _in_polygon(vertices: np.ndarray, x: np.ndarray, y: np.ndarray, tol: float) -> np.ndarray:
    """Even–odd rule, plus points within ``tol`` of an edge."""
    inside = np.zeros(np.shape(x), bool)
    near = np.zeros(np.shape(x), bool)
    for (xa, ya), (xb, yb) in zip(vertices, np.roll(vertices, -1, axis=0)):
        crosses = (ya > y) != (yb > y)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # far vertices give inf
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
