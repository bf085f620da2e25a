"""Crack paths as Heaviside-enriched XFE elements (host side, numpy).

A crack path is a polyline (its vertices ``(n, 2)`` (m)). It is *rasterised* onto the Q4 elements:
its vertices become the points where it crosses the element edges, so each element it crosses
holds one straight piece from edge to edge (and no kink inside an element, which would be a
tip). All the pieces of one path share the enriched dofs of their nodes (one Heaviside row per
path and node), and consecutive pieces meet on a shared edge, so the enriched field is conforming.
The sign of a node is taken from the piece of the element it belongs to (H = +1 left of the
piece's direction), as :mod:`jaxpd.xfem.basis` does for a straight crack.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from jaxpd.checks import require
from jaxpd.geometry import Lattice, Segment
from jaxpd.xfem.basis import element_nodes
from jaxpd.xfem.cut import HEAVISIDE, EnrichmentLayout, signed_distance

#: Closest a vertex of a rasterised path may come to a lattice node, in units of Δx (a node on a
#: crack has no side): closer crossings slide along their element edge to this distance.
NODE_CLEARANCE = 0.05


def _crossings(a: np.ndarray, b: np.ndarray, lattice: Lattice) -> list[float]:
    """Parameters t in (0, 1) where the segment a → b crosses a node row or column line."""
    x0, y0 = lattice.origin
    ts = []
    for k, origin in ((0, x0), (1, y0)):
        lo, hi = sorted((a[k], b[k]))
        if hi - lo <= 0:
            continue
        first = int(np.ceil((lo - origin) / lattice.dx - 0.5))
        for line in range(first, int(np.floor((hi - origin) / lattice.dx - 0.5)) + 1):
            t = (origin + (line + 0.5) * lattice.dx - a[k]) / (b[k] - a[k])
            if 0.0 < t < 1.0:
                ts.append(float(t))
    return sorted(ts)


def _clear_of_nodes(point: np.ndarray, lattice: Lattice) -> np.ndarray:
    """``point`` slid along the node line it lies on to :data:`NODE_CLEARANCE` Δx from the nearest node."""
    origin = np.asarray(lattice.origin)
    rel = (point - origin) / lattice.dx - 0.5
    node = np.round(rel)
    gap = rel - node
    if np.hypot(*gap) >= NODE_CLEARANCE:
        return point
    along = 1 if abs(gap[0]) <= abs(gap[1]) else 0  # on a column line (x fixed): slide in y
    out = rel.copy()
    out[along] = node[along] + (NODE_CLEARANCE if gap[along] >= 0 else -NODE_CLEARANCE)
    return origin + (out + 0.5) * lattice.dx


def rasterise(points, lattice: Lattice) -> np.ndarray:
    """The polyline through ``points`` ``(n, 2)`` (m) with its vertices moved onto element edges:
    the ends, and every crossing with a node row or column line (interior vertices of ``points``
    are dropped), each slid along its edge to at least :data:`NODE_CLEARANCE` Δx from a node. Each
    piece then lies in one element, from edge to edge (or from an end)."""
    points = np.asarray(points, float)
    pts = [points[0]]
    for a, b in zip(points[:-1], points[1:]):
        pts += [_clear_of_nodes(a + t * (b - a), lattice) for t in _crossings(a, b, lattice)]
    pts.append(points[-1])
    out = [pts[0]]
    for p in pts[1:]:
        if np.hypot(*(p - out[-1])) > 1e-6 * lattice.dx:
            out.append(p)
    return np.asarray(out)


@dataclasses.dataclass(frozen=True, eq=False)
class PathLayout(EnrichmentLayout):
    """An :class:`~jaxpd.xfem.cut.EnrichmentLayout` of rasterised paths: ``cracks`` holds one
    piece per cut element, ``piece_path`` ``(n_pieces,)`` the path each belongs to, and the
    Heaviside rows (``dof_crack`` = the path) are shared by the pieces of a path; ``dropped``:
    pieces left out because their element was cut already."""

    piece_path: np.ndarray = None
    dropped: int = 0

    @functools.cached_property
    def heaviside_row(self) -> dict[tuple[int, int], int]:
        """``(piece, node) → row`` of the Heaviside rows (the row of the piece's path and node)."""
        by_path = {(int(c), int(n)): r for r, (c, n) in enumerate(zip(self.dof_crack, self.dof_node))}
        rows = {}
        for (j, i), piece in zip(self.elements, self.element_crack):
            path = int(self.piece_path[piece])
            for n in element_nodes(self, int(j), int(i)):
                rows[(int(piece), int(n))] = by_path[(path, int(n))]
        return rows

    @functools.cached_property
    def first_piece(self) -> np.ndarray:
        """``(n_rows,)``: per Heaviside row, the piece of the first cut element holding its node
        (the piece whose side gives the node's sign)."""
        first = -np.ones(self.n_rows, int)
        for (j, i), piece in zip(self.elements, self.element_crack):
            for n in element_nodes(self, int(j), int(i)):
                r = self.heaviside_row[(int(piece), int(n))]
                if first[r] < 0:
                    first[r] = int(piece)
        return first


def path_layout(lattice: Lattice, element_mask: np.ndarray, paths) -> PathLayout:
    """The :class:`PathLayout` of rasterised ``paths`` (each ``(n, 2)`` m, see :func:`rasterise`)
    on the XFE elements ``element_mask`` ``(ny - 1, nx - 1)``.

    Each piece of a rasterised path lies in one element (the one holding its midpoint). A path
    ending strictly inside an XFE element ends in a tip, which the model cannot hold (paper §4):
    ValueError. An element crossed twice keeps the first piece (``dropped`` counts the others).
    """
    mask = np.asarray(element_mask, bool)
    x0, y0 = lattice.origin
    dx = lattice.dx
    tol = 1e-9 * dx
    cut = -np.ones(mask.shape, int)
    pieces, piece_path = [], []
    dropped = 0

    def element_of(point):
        i, j = int(np.floor((point[0] - x0) / dx - 0.5)), int(np.floor((point[1] - y0) / dx - 0.5))
        inside = 0 <= j < mask.shape[0] and 0 <= i < mask.shape[1]
        return (j, i) if inside and mask[j, i] else None

    for p, path in enumerate(paths):
        path = np.asarray(path, float)
        for end in path[[0, -1]] if len(path) > 1 else ():
            rel = (end - (x0, y0)) / dx - 0.5
            on_line = np.any(np.abs(rel - np.round(rel)) * dx <= tol)
            require(on_line or element_of(end) is None, f"crack path {p} ends at ({end[0]:.6g}, {end[1]:.6g}) m "
                    "inside an XFE element: the PD region must hold every crack tip")
        for a, b in zip(path[:-1], path[1:]):
            element = element_of((a + b) / 2)
            if element is None:
                continue
            if cut[element] >= 0:  # a second crossing (another path, or this one turning back): the first stays
                dropped += 1
                continue
            cut[element] = len(pieces)
            pieces.append(Segment(tuple(a), tuple(b)))
            piece_path.append(p)
    nx = lattice.nx
    ej, ei = np.nonzero(cut >= 0)
    element_crack = cut[ej, ei]
    dof_node, dof_crack = [], []
    for p in range(len(paths)):
        mine = np.asarray(piece_path)[element_crack] == p if len(pieces) else np.zeros(0, bool)
        j, i = ej[mine], ei[mine]
        nodes = np.unique(np.concatenate([j * nx + i, j * nx + i + 1, (j + 1) * nx + i + 1, (j + 1) * nx + i]))
        dof_node += list(nodes)
        dof_crack += [p] * len(nodes)
    n = len(dof_node)
    return PathLayout(lattice=lattice, element_mask=mask, cracks=tuple(pieces), cut=cut, tips=(),
                      dof_node=np.asarray(dof_node, int), dof_kind=np.full(n, HEAVISIDE, int),
                      dof_crack=np.asarray(dof_crack, int), dof_tip=-np.ones(n, int),
                      elements=np.stack([ej, ei], axis=1), element_crack=element_crack,
                      element_tip=np.zeros(len(ej), bool), piece_path=np.asarray(piece_path, int), dropped=dropped)


def node_signs(layout: PathLayout) -> np.ndarray:
    """``(n_rows,)``: H (±1) of each Heaviside row's node, from the piece of its first cut element."""
    xy = layout.lattice.points()
    return np.array([np.sign(signed_distance(layout.cracks[piece], xy[node])[0])
                     for piece, node in zip(layout.first_piece, layout.dof_node)])


def jump_dofs(layout: PathLayout, grid: np.ndarray, rows, radius: float = 2.5) -> np.ndarray:
    """Enriched dofs ``(len(rows), 2)`` that keep the opening of a field ``grid`` ``(2, ny, nx)``
    across the paths, for the Heaviside ``rows`` given.

    With the shifted Heaviside (u = Σ N_i u_i + Σ N_i (H − H_i) a_i), a_i = [[u]]_i / 2 makes each
    side of an element reproduce that side's field, [[u]] = u⁺ − u⁻ (REFERENCE.md §9: PD→XFE needs
    the enriched dofs from the displacement jump). The other side's field at node i is the
    least-squares plane through the nodes on that side of the piece within ``radius`` Δx of the
    node's mirror image (one-sided, so the jump itself is not smeared).
    """
    lat = layout.lattice
    xy = lat.points()
    sign = node_signs(layout)
    values = grid.reshape(2, -1)
    out = np.zeros((len(rows), 2))
    for k, r in enumerate(rows):
        node = int(layout.dof_node[r])
        seg = layout.cracks[layout.first_piece[r]]
        phi, _ = signed_distance(seg, xy[node])
        t = np.subtract(seg.end, seg.start) / np.hypot(*np.subtract(seg.end, seg.start))
        mirror = xy[node] - 2 * phi * np.array([-t[1], t[0]])
        near = np.flatnonzero(np.hypot(*(xy - mirror).T) <= radius * lat.dx)
        other = near[np.sign(signed_distance(seg, xy[near])[0]) == -sign[r]]
        require(len(other) >= 3, "a crack path has fewer than 3 nodes on one side of it: the body is too thin there")
        design = np.column_stack([np.ones(len(other)), (xy[other] - xy[node]) / lat.dx])
        coef, *_ = np.linalg.lstsq(design, values[:, other].T, rcond=None)
        other_side = coef[0]  # the plane at the node itself
        jump = (values[:, node] - other_side) * sign[r]  # u⁺ − u⁻
        out[k] = jump / 2
    return out
