"""Which Q4 elements the cracks cut, and which nodes carry which enrichment (host side, numpy).

Each crack is a straight :class:`~jaxpd.geometry.Segment` ``A → B``. Its level set is the signed
distance to the crack line, positive on the left of ``A → B``; ``H = sign`` of it. An element is
*completely cut* when the segment crosses it from edge to edge, a *tip element* when a segment end
lies strictly inside it. Nodes of completely cut elements get Heaviside enrichment; nodes of tip
elements (and, optionally, all nodes within ``tip_radius`` of a tip) get the four branch functions
instead. Enriched dofs are rows of one table: a Heaviside node has one row, a tip node four (one
per branch function).
"""

from __future__ import annotations

import dataclasses
import functools

import numpy as np

from jaxpd.checks import require
from jaxpd.geometry import Lattice, Segment

#: ``dof_kind`` of a Heaviside row; branch function k (1..4) has kind k.
HEAVISIDE = 0


@dataclasses.dataclass(frozen=True)
class CrackTip:
    """A crack end inside the XFE region: ``point`` (2,) (m), propagation ``angle`` (rad), its ``element`` (j, i)."""

    crack: int
    point: np.ndarray
    angle: float
    element: tuple[int, int]


@dataclasses.dataclass(frozen=True, eq=False)
class EnrichmentLayout:
    """Host-side description of the enriched discretisation.

    **Fields**

    - ``lattice``; ``element_mask`` (ny - 1, nx - 1) bool, the XFE region; ``cracks``.
    - ``cut``: (ny - 1, nx - 1) int, the crack that completely cuts each element, or -1.
    - ``tips``: the crack tips inside the region.
    - ``dof_node``, ``dof_kind``, ``dof_crack``, ``dof_tip``: (n_rows,) int, per enriched-dof row its
      flat node index ``j * nx + i``, kind (:data:`HEAVISIDE` or branch function 1..4), crack and tip
      index (-1 for Heaviside rows).
    - ``elements``: (n_e, 2) int, the (j, i) of every element with an active enrichment;
      ``element_crack`` (n_e,); ``element_tip`` (n_e,) bool, whether it touches a tip-enriched node.
    """

    lattice: Lattice
    element_mask: np.ndarray
    cracks: tuple[Segment, ...]
    cut: np.ndarray
    tips: tuple[CrackTip, ...]
    dof_node: np.ndarray
    dof_kind: np.ndarray
    dof_crack: np.ndarray
    dof_tip: np.ndarray
    elements: np.ndarray
    element_crack: np.ndarray
    element_tip: np.ndarray

    @functools.cached_property
    def element_index(self) -> dict[tuple[int, int], int]:
        """``(j, i) → row of elements``."""
        return {(int(j), int(i)): e for e, (j, i) in enumerate(self.elements)}

    @functools.cached_property
    def heaviside_row(self) -> dict[tuple[int, int], int]:
        """``(crack, node) → enriched-dof row`` of the Heaviside rows."""
        sel = self.dof_kind == HEAVISIDE
        rows = zip(np.flatnonzero(sel), self.dof_crack[sel], self.dof_node[sel])
        return {(int(c), int(n)): int(r) for r, c, n in rows}

    def heaviside_rows(self, index: np.ndarray) -> np.ndarray:
        """``(len(index), 4)`` int: the Heaviside row of each corner of the elements
        ``elements[index]`` (corners as :func:`~jaxpd.xfem.basis.element_nodes`), -1 where none."""
        j, i = self.elements[index].T
        nodes = _corner_nodes(j, i, self.lattice.nx)
        corners = zip(np.repeat(self.element_crack[index], 4).tolist(), nodes.ravel().tolist())
        return np.array([self.heaviside_row.get(corner, -1) for corner in corners], int).reshape(-1, 4)

    @functools.cached_property
    def tip_row(self) -> dict[int, tuple[int, int]]:
        """``node → (tip index, row of its first branch function)``."""
        sel = self.dof_kind == 1
        return {int(n): (int(t), int(r)) for r, t, n in zip(np.flatnonzero(sel), self.dof_tip[sel], self.dof_node[sel])}

    @property
    def n_rows(self) -> int:
        return len(self.dof_node)


def signed_distance(segment: Segment, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Level set of the crack line at ``points`` (..., 2) (m).

    **Returns** ``(phi, s)``: the signed normal distance (positive left of ``start → end``) and the
    coordinate along the crack from ``start``, both (...) (m).
    """
    a, b = np.asarray(segment.start, float), np.asarray(segment.end, float)
    t = (b - a) / np.linalg.norm(b - a)
    d = np.asarray(points, float) - a
    return t[0] * d[..., 1] - t[1] * d[..., 0], d @ t


def element_boxes(lattice: Lattice) -> tuple[np.ndarray, np.ndarray]:
    """Lower-left corners (ny - 1, nx - 1, 2) and upper-right corners of every element (m)."""
    x, y = lattice.coordinates()
    lo = np.stack([x[:-1, :-1], y[:-1, :-1]], axis=-1)
    return lo, lo + lattice.dx


def clip_segment(segment: Segment, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Liang–Barsky: parameters ``(t0, t1)`` (...) of the part of the segment inside each box; empty if t0 ≥ t1."""
    a, b = np.asarray(segment.start, float), np.asarray(segment.end, float)
    d = b - a
    t0, t1 = np.zeros(lo.shape[:-1]), np.ones(lo.shape[:-1])
    for k in range(2):
        if d[k] == 0:
            outside = (a[k] < lo[..., k]) | (a[k] > hi[..., k])
            t0 = np.where(outside, 1.0, t0)
            t1 = np.where(outside, 0.0, t1)
            continue
        ta, tb = (lo[..., k] - a[k]) / d[k], (hi[..., k] - a[k]) / d[k]
        t0, t1 = np.maximum(t0, np.minimum(ta, tb)), np.minimum(t1, np.maximum(ta, tb))
    return t0, t1


def _strictly_inside(point: np.ndarray, lo: np.ndarray, hi: np.ndarray, tol: float) -> np.ndarray:
    return np.all((point > lo + tol) & (point < hi - tol), axis=-1)


def _corner_nodes(j: np.ndarray, i: np.ndarray, nx: int) -> np.ndarray:
    """Flat node indices (..., 4) of the corners of elements (j, i)."""
    return np.stack([j * nx + i, j * nx + i + 1, (j + 1) * nx + i + 1, (j + 1) * nx + i], axis=-1)


def classify(
    lattice: Lattice,
    element_mask: np.ndarray,
    cracks,
    tip_enrichment: bool = False,
    tip_radius: float = 0.0,
) -> EnrichmentLayout:
    """Classify the elements of the region ``element_mask`` (ny - 1, nx - 1) against ``cracks`` (Segments).

    **Arguments**

    - ``tip_enrichment``: allow crack tips inside the region and enrich them with branch functions.
      When False (the coupled model: every tip lies in PD) a tip inside the region raises ValueError.
    - ``tip_radius``: also tip-enrich every region node within this distance (m) of a tip.

    **Returns** an :class:`EnrichmentLayout`. Raises ValueError when a node lies on a crack line of an
    element it cuts, when a tip lies on an element edge (with tip enrichment), or when one element
    would be enriched by two cracks.
    """
    cracks = tuple(cracks)
    mask = np.asarray(element_mask, bool)
    shape = (lattice.ny - 1, lattice.nx - 1)
    require(mask.shape == shape, f"element_mask must have shape {shape}, got {mask.shape}")
    lo, hi = element_boxes(lattice)
    tol = 1e-9 * lattice.dx
    nodes_xy = lattice.points()
    cut = -np.ones(mask.shape, int)
    tips: list[CrackTip] = []
    for c, seg in enumerate(cracks):
        t0, t1 = clip_segment(seg, lo, hi)
        length = np.linalg.norm(np.subtract(seg.end, seg.start))
        crossed = mask & (t1 - t0 > tol / length)
        ends = (("start", seg.start), ("end", seg.end))
        inside = {end: _strictly_inside(np.asarray(p, float), lo, hi, tol) & mask for end, p in ends}
        jj, ii = np.nonzero(crossed)
        phi, _ = signed_distance(seg, nodes_xy[_corner_nodes(jj, ii, lattice.nx)])
        require(bool(np.all(np.abs(phi) > tol)), f"crack {c} passes through a node: move it off the lattice nodes")
        require(not np.any(inside["start"] & inside["end"]), f"crack {c} lies inside a single element")
        full = crossed & ~inside["start"] & ~inside["end"]
        require(not np.any(full & (cut >= 0)), f"crack {c} cuts an element already cut by another crack")
        cut[full] = c
        for end, p in ends:
            if np.any(inside[end]):
                require(
                    tip_enrichment,
                    f"crack {c} {end} {p} lies inside the XFE region: enable tip_enrichment or end it in PD",
                )
                j, i = map(int, np.argwhere(inside[end])[0])
                other = np.subtract(seg.start if end == "end" else seg.end, p)
                angle = float(np.arctan2(-other[1], -other[0]))
                tips.append(CrackTip(crack=c, point=np.asarray(p, float), angle=angle, element=(j, i)))
            elif tip_enrichment:
                on_edge = np.all((np.asarray(p) >= lo - tol) & (np.asarray(p) <= hi + tol), axis=-1) & mask
                require(not np.any(on_edge), f"crack {c} {end} {p} lies on an element edge: move it inside an element")
    return _enrich(lattice, mask, cracks, cut, tuple(tips), tip_radius)


def _enrich(lattice, mask, cracks, cut, tips, tip_radius) -> EnrichmentLayout:
    nx = lattice.nx
    region_nodes = np.zeros(lattice.n_nodes, bool)
    jj, ii = np.nonzero(mask)
    region_nodes[_corner_nodes(jj, ii, nx).ravel()] = True
    xy = lattice.points()
    tip_nodes = []
    for tip in tips:
        near = region_nodes & (np.linalg.norm(xy - tip.point, axis=1) <= tip_radius)
        near[_corner_nodes(*np.asarray(tip.element), nx)] = True
        tip_nodes.append(np.flatnonzero(near))
    dof_node, dof_kind, dof_crack, dof_tip = [], [], [], []
    for c in range(len(cracks)):
        cj, ci = np.nonzero(cut == c)
        own_tip = [tn for tip, tn in zip(tips, tip_nodes) if tip.crack == c]
        h_nodes = np.setdiff1d(np.unique(_corner_nodes(cj, ci, nx)), np.concatenate([np.empty(0, int)] + own_tip))
        dof_node += list(h_nodes)
        dof_kind += [HEAVISIDE] * len(h_nodes)
        dof_crack += [c] * len(h_nodes)
        dof_tip += [-1] * len(h_nodes)
    for t, (tip, tn) in enumerate(zip(tips, tip_nodes)):
        dof_node += list(np.repeat(tn, 4))
        dof_kind += [1, 2, 3, 4] * len(tn)
        dof_crack += [tip.crack] * (4 * len(tn))
        dof_tip += [t] * (4 * len(tn))
    dof_node = np.asarray(dof_node, int)
    first_branch = dof_node[np.asarray(dof_kind) == 1]
    require(len(np.unique(first_branch)) == len(first_branch), "two crack tips enrich the same node: refine the mesh")

    element_crack = -np.ones(mask.shape, int)
    element_tip = np.zeros(mask.shape, bool)
    element_crack[cut >= 0] = cut[cut >= 0]
    corners = _corner_nodes(*np.meshgrid(np.arange(lattice.ny - 1), np.arange(nx - 1), indexing="ij"), nx)
    for tip, tn in zip(tips, tip_nodes):
        touches = mask & np.isin(corners, tn).any(axis=-1)
        clash = touches & (element_crack >= 0) & (element_crack != tip.crack)
        require(not np.any(clash), "an element is enriched by two cracks")
        element_crack[touches] = tip.crack
        element_tip |= touches
    ej, ei = np.nonzero(element_crack >= 0)
    return EnrichmentLayout(
        lattice=lattice,
        element_mask=mask,
        cracks=cracks,
        cut=cut,
        tips=tips,
        dof_node=dof_node,
        dof_kind=np.asarray(dof_kind, int),
        dof_crack=np.asarray(dof_crack, int),
        dof_tip=np.asarray(dof_tip, int),
        elements=np.stack([ej, ei], axis=1),
        element_crack=element_crack[ej, ei],
        element_tip=element_tip[ej, ei],
    )
