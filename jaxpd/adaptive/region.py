"""The PD region of an adaptive run (host side, numpy).

The PD nodes are the body nodes within ``margin`` of a crack tip, within the junction radius of
a branch point, and within ``tube`` of the nodes the converted wake cannot hold
(:mod:`jaxpd.adaptive.wake`): those of elements where the crack is not a single piece, those
across the open ends of its paths, and every cracked node (φ ≥ the tip threshold) farther than
2 Δx from a converted element. So the crack between the tips and the converted wake stays PD, and
no crack is ever glued shut by an XFE element.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from jaxpd.geometry import Lattice
from jaxpd.observe import TIP_THRESHOLD


def mark_disc(mask: np.ndarray, lattice: Lattice, centre, radius: float) -> None:
    """Set ``mask`` ``(ny, nx)`` True at the nodes within ``radius`` (m) of ``centre`` ``(2,)`` (m),
    in place, looking only at the disc's box."""
    centre = np.asarray(centre, float)
    x0, y0 = lattice.origin
    dx = lattice.dx
    lo = np.floor((centre - radius - (x0, y0)) / dx - 0.5).astype(int)
    hi = np.ceil((centre + radius - (x0, y0)) / dx - 0.5).astype(int) + 1
    c0, r0 = max(lo[0], 0), max(lo[1], 0)
    c1, r1 = min(hi[0], lattice.nx), min(hi[1], lattice.ny)
    if c0 >= c1 or r0 >= r1:
        return
    gx, gy = np.meshgrid(x0 + (np.arange(c0, c1) + 0.5) * dx, y0 + (np.arange(r0, r1) + 0.5) * dx)
    mask[r0:r1, c0:c1] |= np.hypot(gx - centre[0], gy - centre[1]) <= radius


def disc(radius_nodes: float) -> np.ndarray:
    """``(2k+1, 2k+1)`` bool: the lattice offsets within ``radius_nodes`` node spacings of the centre."""
    k = int(np.floor(radius_nodes + 1e-9))
    j, i = np.mgrid[-k:k + 1, -k:k + 1]
    return np.hypot(i, j) <= radius_nodes + 1e-9


def pd_region(lattice: Lattice, body: np.ndarray, tracks, damage: np.ndarray, converted: np.ndarray,
              hold: np.ndarray, *, margin: float, tube: float, junction_radius: float) -> np.ndarray:
    """``(ny, nx)`` bool: the PD nodes (module docstring). ``tracks``: the
    :class:`~jaxpd.adaptive.tracks.CrackTracks`; ``damage`` ``(ny, nx)``; ``converted``
    ``(ny, nx)`` bool: the nodes of the converted elements; ``hold`` ``(ny, nx)`` bool: nodes
    that must stay PD (unconverted crossings and the elements across the paths' open ends);
    ``margin``, ``tube``, ``junction_radius`` in m."""
    pd = np.zeros(lattice.shape, bool)
    for tip in tracks.tips:
        mark_disc(pd, lattice, tip, margin)
    for point in tracks.junctions:
        mark_disc(pd, lattice, point, junction_radius)
    explained = dilated(converted, np.ones((5, 5), bool))
    loose = hold | ((np.asarray(damage) >= TIP_THRESHOLD) & ~explained)
    if loose.any():
        pd |= dilated(loose, disc(tube / lattice.dx))
    return pd & body


def dilated(mask: np.ndarray, structure: np.ndarray) -> np.ndarray:
    """``ndimage.binary_dilation(mask, structure)`` for a centred, odd-sized ``structure``,
    computed on the box of ``mask``'s nodes grown by the structure's reach only (the same array:
    nothing farther from a True node can be set)."""
    out = np.zeros(mask.shape, bool)
    if mask.any():
        r0, r1, c0, c1 = _box(mask, max(structure.shape) // 2)
        out[r0:r1, c0:c1] = ndimage.binary_dilation(mask[r0:r1, c0:c1], structure=structure)
    return out


def _box(mask: np.ndarray, grow: int) -> tuple[int, int, int, int]:
    return _grown(_tight(mask), grow, mask.shape)


def _tight(mask: np.ndarray) -> tuple[int, int, int, int]:
    """``(r0, r1, c0, c1)``: the smallest box holding the True nodes of ``mask`` (some)."""
    (rows,), (cols,) = np.nonzero(mask.any(axis=1)), np.nonzero(mask.any(axis=0))
    return rows[0], rows[-1] + 1, cols[0], cols[-1] + 1


def _grown(box, grow: int, shape) -> tuple[int, int, int, int]:
    """``box`` grown by ``grow`` nodes each way, clamped to the lattice ``shape`` ``(ny, nx)``."""
    r0, r1, c0, c1 = box
    return max(0, r0 - grow), min(shape[0], r1 + grow), max(0, c0 - grow), min(shape[1], c1 + grow)
