"""Cell-centred lattices, named point sets and pre-crack segments (host side, numpy).

Conventions used throughout jaxpd:

* node ``(j, i)`` (row ``j`` along y, column ``i`` along x) sits at
  ``(x0 + (i + 1/2) dx, y0 + (j + 1/2) dx)``;
* scalar nodal fields have shape ``(ny, nx)``; vector fields (displacement, velocity,
  force) have shape ``(2, ny, nx)`` with component first (x, y);
* a *point set* is a boolean mask of shape ``(ny, nx)``.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from jaxpd.checks import require, require_positive


def _read_only(*arrays: np.ndarray) -> tuple[np.ndarray, ...]:
    for a in arrays:
        a.flags.writeable = False
    return arrays


@dataclasses.dataclass(frozen=True)
class Lattice:
    """A uniform, cell-centred rectangular lattice.

    **Arguments**

    - ``nx``, ``ny``: number of nodes along x and y.
    - ``dx``: lattice spacing Δx (m).
    - ``thickness``: plate thickness h (m); the nodal volume is ``dx**2 * thickness``.
    - ``origin``: lower-left corner of the plate (m).
    """

    nx: int
    ny: int
    dx: float
    thickness: float
    origin: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self):
        require(int(self.nx) >= 1 and int(self.ny) >= 1, "lattice size nx, ny must be >= 1")
        require_positive("dx", self.dx)
        require_positive("thickness", self.thickness)

    @classmethod
    def rectangle(cls, length: float, height: float, dx: float, thickness: float) -> "Lattice":
        """Lattice filling a ``length`` × ``height`` plate (m) with spacing ``dx`` (m)."""
        require_positive("length", length)
        require_positive("height", height)
        require_positive("dx", dx)
        nx, ny = round(length / dx), round(height / dx)
        require(
            abs(nx * dx - length) < 1e-6 * dx and abs(ny * dx - height) < 1e-6 * dx and nx >= 1 and ny >= 1,
            f"dx = {dx} m must divide the plate size {length} x {height} m",
        )
        return cls(nx=nx, ny=ny, dx=float(dx), thickness=float(thickness))

    @property
    def shape(self) -> tuple[int, int]:
        """``(ny, nx)``."""
        return (self.ny, self.nx)

    @property
    def n_nodes(self) -> int:
        return self.nx * self.ny

    @property
    def volume(self) -> float:
        """Nodal volume Δx² h (m³)."""
        return self.dx * self.dx * self.thickness

    @property
    def length(self) -> float:
        return self.nx * self.dx

    @property
    def height(self) -> float:
        return self.ny * self.dx

    def coordinates(self) -> tuple[np.ndarray, np.ndarray]:
        """Node coordinates ``(x, y)``, each ``(ny, nx)`` (m), read-only (computed once per lattice)."""
        return self._coordinates

    def points(self) -> np.ndarray:
        """Node coordinates as ``(ny * nx, 2)`` (m), row-major (x fastest), read-only (computed once)."""
        return self._points

    @functools.cached_property
    def _coordinates(self) -> tuple[np.ndarray, np.ndarray]:
        x = self.origin[0] + (np.arange(self.nx) + 0.5) * self.dx
        y = self.origin[1] + (np.arange(self.ny) + 0.5) * self.dx
        return _read_only(*np.meshgrid(x, y, indexing="xy"))

    @functools.cached_property
    def _points(self) -> np.ndarray:
        x, y = self.coordinates()
        return _read_only(np.stack([x.ravel(), y.ravel()], axis=1))[0]

    # --- point sets -----------------------------------------------------------------
    def box(self, xmin=-np.inf, xmax=np.inf, ymin=-np.inf, ymax=np.inf) -> np.ndarray:
        """Point set of nodes with ``xmin < x < xmax`` and ``ymin < y < ymax`` (m)."""
        x, y = self.coordinates()
        return (x > xmin) & (x < xmax) & (y > ymin) & (y < ymax)

    def edge(self, side: str, layers: int = 1) -> np.ndarray:
        """Point set of the outermost ``layers`` node rows/columns on ``side``.

        ``side`` is one of ``"left"``, ``"right"``, ``"bottom"``, ``"top"``.
        """
        mask = np.zeros(self.shape, dtype=bool)
        if side == "left":
            mask[:, :layers] = True
        elif side == "right":
            mask[:, self.nx - layers :] = True
        elif side == "bottom":
            mask[:layers, :] = True
        elif side == "top":
            mask[self.ny - layers :, :] = True
        else:
            raise ValueError(f"side must be one of 'left', 'right', 'bottom', 'top', got {side!r}")
        return mask

    def near_edges(self, distance: float, sides=("bottom", "top")) -> np.ndarray:
        """Point set of nodes within ``distance`` (m) of the plate edges named in ``sides``."""
        x, y = self.coordinates()
        x0, y0 = self.origin
        dist = {
            "left": x - x0,
            "right": x0 + self.length - x,
            "bottom": y - y0,
            "top": y0 + self.height - y,
        }
        mask = np.zeros(self.shape, dtype=bool)
        for side in sides:
            if side not in dist:
                raise ValueError(f"side must be one of {sorted(dist)}, got {side!r}")
            mask |= dist[side] <= distance + 1e-9 * self.dx
        return mask


@dataclasses.dataclass(frozen=True)
class Segment:
    """A straight pre-crack from ``start`` to ``end`` (m)."""

    start: tuple[float, float]
    end: tuple[float, float]

    def check_inside(self, lattice: Lattice) -> None:
        """Raise ValueError unless both ends lie within the plate (edges included)."""
        x0, y0 = lattice.origin
        tol = 1e-9 * lattice.dx
        for name, (px, py) in (("start", self.start), ("end", self.end)):
            inside = (x0 - tol <= px <= x0 + lattice.length + tol) and (y0 - tol <= py <= y0 + lattice.height + tol)
            require(
                inside,
                f"crack {name} point ({px}, {py}) m must lie inside the plate "
                f"[{x0}, {x0 + lattice.length}] x [{y0}, {y0 + lattice.height}] m",
            )
        require(self.start != self.end, "crack start and end must differ")

    def clip_x(self, x_min: float) -> "Segment | None":
        """The part of the segment with x >= ``x_min`` (m), or None if there is none."""
        return self._clip(0, x_min, above=True)

    def clip_box(self, lo, hi) -> "Segment | None":
        """The part of the segment inside the box ``lo`` ≤ (x, y) ≤ ``hi`` (m), or None; each side
        that cuts it puts the cut point exactly on that side."""
        out = self
        for axis in (0, 1):
            for bound, above in ((lo[axis], True), (hi[axis], False)):
                out = None if out is None else out._clip(axis, float(bound), above)
        return out

    def _clip(self, axis: int, bound: float, above: bool) -> "Segment | None":
        """The part with coordinate ``axis`` >= ``bound`` (``above``) or <= it, or None."""
        sign = 1.0 if above else -1.0
        a, b = sign * self.start[axis], sign * self.end[axis]
        if max(a, b) <= sign * bound:
            return None
        if min(a, b) >= sign * bound:
            return self
        p, q = np.asarray(self.start, float), np.asarray(self.end, float)
        t = (bound - p[axis]) / (q[axis] - p[axis])
        cut = [0.0, 0.0]
        cut[axis], cut[1 - axis] = bound, float(p[1 - axis] + t * (q[1 - axis] - p[1 - axis]))
        return Segment(tuple(cut), self.end) if b > a else Segment(self.start, tuple(cut))

    def crosses(self, p: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Whether the bonds ``p -> q`` cross this segment (ends of the segment included).

        ``p`` and ``q`` have shape ``(..., 2)`` (m); returns a boolean array of shape ``(...)``.
        """
        a = np.asarray(self.start, float)
        b = np.asarray(self.end, float)
        r = q - p
        s = b - a
        denom = r[..., 0] * s[1] - r[..., 1] * s[0]
        ap = a - p
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (ap[..., 0] * s[1] - ap[..., 1] * s[0]) / denom  # along the bond
            u = (ap[..., 0] * r[..., 1] - ap[..., 1] * r[..., 0]) / denom  # along the crack
        eps = 1e-12
        return (np.abs(denom) > eps) & (t >= -eps) & (t <= 1 + eps) & (u >= -eps) & (u <= 1 + eps)
