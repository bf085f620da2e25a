"""Crack paths as Heaviside-enriched XFE elements (host side, numpy).

A crack path is a set of pieces, one straight piece per element from edge to edge (no kink
inside an element, which would be a tip): a given pre-crack is *rasterised* onto the Q4
elements (its vertices moved to where it crosses the element edges), a grown crack is read off
the broken bonds (:mod:`jaxpd.adaptive.wake`). All the pieces of one path share the enriched dofs
of their nodes (one Heaviside row per path and node), and consecutive pieces meet on a shared
edge, so the enriched field is conforming. The sign of a node is taken from the piece of the
element it belongs to (H = +1 left of the piece's direction), as :mod:`jaxpd.xfem.basis` does for
a straight crack.
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from jaxpd.checks import require
from jaxpd.geometry import Lattice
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
    """An :class:`~jaxpd.xfem.cut.EnrichmentLayout` of crack pieces: ``cracks`` holds one piece
    per cut element, ``piece_path`` ``(n_pieces,)`` the path each belongs to, and the Heaviside
    rows (``dof_crack`` = the path) are shared by the pieces of a path."""

    piece_path: np.ndarray = None

    @functools.cached_property
    def corner_nodes(self) -> np.ndarray:
        """``(n_e, 4)`` int: each cut element's corner nodes (element order as ``elements``,
        corners as :func:`~jaxpd.xfem.basis.element_nodes`)."""
        j, i = self.elements.T
        return element_nodes(self, j, i).T.reshape(-1, 4)

    @functools.cached_property
    def corner_rows(self) -> np.ndarray:
        """``(n_e, 4)`` int: the Heaviside row of each cut element's corners (as
        :attr:`corner_nodes`): the row of the piece's path and the corner's node."""
        n = self.lattice.n_nodes
        wanted = self.piece_path[self.element_crack][:, None] * n + self.corner_nodes
        at, found = key_positions(np.asarray(self.dof_crack) * n + np.asarray(self.dof_node), wanted)
        require(bool(np.all(found)), "a cut element's node has no Heaviside row of its path")
        return at

    def heaviside_rows(self, index: np.ndarray) -> np.ndarray:
        """:meth:`~jaxpd.xfem.cut.EnrichmentLayout.heaviside_rows`: every corner of a cut
        element has its path's row (:attr:`corner_rows`)."""
        return self.corner_rows[index]

    @functools.cached_property
    def heaviside_row(self) -> dict[tuple[int, int], int]:
        """``(piece, node) → row`` of the Heaviside rows (the row of the piece's path and node)."""
        pieces = np.repeat(self.element_crack, 4)
        return dict(zip(zip(pieces.tolist(), self.corner_nodes.ravel().tolist()), self.corner_rows.ravel().tolist()))

    @functools.cached_property
    def first_piece(self) -> np.ndarray:
        """``(n_rows,)``: per Heaviside row, the piece of the first cut element holding its node
        (the piece whose side gives the node's sign)."""
        first = -np.ones(self.n_rows, int)
        rows, at = np.unique(self.corner_rows.ravel(), return_index=True)  # each row's first corner
        first[rows] = np.repeat(self.element_crack, 4)[at]
        return first


def key_positions(keys: np.ndarray, wanted: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(at, found)``, each shaped as ``wanted``: the index in ``keys`` (1-D int, no value twice)
    of each wanted value, and whether it is there (where it is not, ``at`` means nothing)."""
    wanted = np.asarray(wanted)
    if not len(keys):
        return np.zeros(wanted.shape, int), np.zeros(wanted.shape, bool)
    order = np.argsort(keys, kind="stable")
    at = order[np.minimum(np.searchsorted(keys, wanted, sorter=order), len(keys) - 1)]
    return at, keys[at] == wanted


def path_layout(lattice: Lattice, element_mask: np.ndarray, pieces) -> PathLayout:
    """The :class:`PathLayout` of crack ``pieces`` on the XFE elements ``element_mask`` ``(ny - 1, nx - 1)``.

    ``pieces``: ``(element (j, i), segment, path id)`` triples, one per element, each segment
    running from edge to edge of its element (:meth:`jaxpd.adaptive.wake.Wake.pieces`); those
    whose element is not XFE are left out.
    """
    mask = np.asarray(element_mask, bool)
    kept = sorted((element, segment, path) for element, segment, path in pieces if mask[element])
    cut = -np.ones(mask.shape, int)
    for k, (element, _, _) in enumerate(kept):
        cut[element] = k
    elements = np.asarray([element for element, _, _ in kept], int).reshape(-1, 2)
    piece_path = np.asarray([path for _, _, path in kept], int)
    nx = lattice.nx
    dof_node, dof_crack = [], []
    for p in np.unique(piece_path):
        j, i = elements[piece_path == p].T
        nodes = np.unique(np.concatenate([j * nx + i, j * nx + i + 1, (j + 1) * nx + i + 1, (j + 1) * nx + i]))
        dof_node += list(nodes)
        dof_crack += [int(p)] * len(nodes)
    n = len(dof_node)
    return PathLayout(lattice=lattice, element_mask=mask, cracks=tuple(s for _, s, _ in kept), cut=cut, tips=(),
                      dof_node=np.asarray(dof_node, int), dof_kind=np.full(n, HEAVISIDE, int),
                      dof_crack=np.asarray(dof_crack, int), dof_tip=-np.ones(n, int), elements=elements,
                      element_crack=np.arange(len(kept)), element_tip=np.zeros(len(kept), bool),
                      piece_path=piece_path)


def node_signs(layout: PathLayout, rows=None) -> np.ndarray:
    """``(len(rows),)``: H (±1) of the node of each Heaviside row in ``rows`` (default all), from
    the piece of its first cut element."""
    rows = np.arange(layout.n_rows) if rows is None else np.asarray(rows, int)
    xy = layout.lattice.points()
    return np.array([np.sign(signed_distance(layout.cracks[layout.first_piece[r]], xy[layout.dof_node[r]])[0])
                     for r in rows])


def plane_design(xy: np.ndarray, node: int, other: np.ndarray, dx: float) -> np.ndarray | None:
    """``(len(other), 3)`` least-squares design of a plane through the nodes ``other`` about
    ``node`` (``xy`` ``(n, 2)`` m), or None when they do not fix one (fewer than 3, or collinear)."""
    if len(other) < 3:
        return None
    offsets = (xy[other] - xy[node]) / dx
    design = np.column_stack([np.ones(len(other)), offsets])
    edges = offsets[1:] - offsets[0]
    if np.abs(np.outer(edges[:, 0], edges[:, 1]) - np.outer(edges[:, 1], edges[:, 0])).max() > 1e-6:
        return design  # three of the nodes span a triangle: rank 3 beyond any rounding (no SVD needed)
    return design if np.linalg.matrix_rank(design) == 3 else None


def fit_plane(xy: np.ndarray, values: np.ndarray, node: int, nodes: np.ndarray, dx: float) -> np.ndarray | None:
    """``(3, 2)`` least-squares plane coefficients (value at ``node``, then the slopes per Δx) of
    the field ``values`` ``(2, n)`` over the nodes ``nodes``, about ``node``; None when they do not
    fix a plane (:func:`plane_design`)."""
    design = plane_design(xy, node, nodes, dx)
    return None if design is None else np.linalg.lstsq(design, values[:, nodes].T, rcond=None)[0]


def jump_dofs(layout: PathLayout, grid: np.ndarray, rows, sides) -> np.ndarray:
    """Enriched dofs ``(len(rows), 2)`` that keep the opening of a field ``grid`` ``(2, ny, nx)``
    across the paths, for the Heaviside ``rows`` given.

    With the shifted Heaviside (u = Σ N_i u_i + Σ N_i (H − H_i) a_i), a_i = [[u]]_i / 2 makes each
    side of an element reproduce that side's field, [[u]] = u⁺ − u⁻ (Giannakeas et al. 2020, part II: PD→XFE needs
    the enriched dofs from the displacement jump). The other side's field at node i is the
    least-squares plane through the nearest nodes on the other side (within 2 to 4 nodes), told apart by the intact
    bonds (``sides``: a :class:`~jaxpd.adaptive.edges.BondGraph`), so the jump itself is not smeared.
    """
    lat = layout.lattice
    xy = lat.points()
    sign = node_signs(layout, rows)
    values = grid.reshape(2, -1)
    out = np.zeros((len(rows), 2))
    for k, r in enumerate(rows):
        node = int(layout.dof_node[r])
        for near in (2, 3, 4):  # the nearest nodes across that fix a plane
            coef = fit_plane(xy, values, node, sides.other_side(node, near), lat.dx)
            if coef is not None:
                break
        require(coef is not None, f"a crack path has too few nodes on one side of it, near node {divmod(node, lat.nx)} "
                "(row, column), for its opening: the body is too thin there")
        jump = (values[:, node] - coef[0]) * sign[k]  # u⁺ − u⁻, the other side's plane at the node
        out[k] = jump / 2
    return out
