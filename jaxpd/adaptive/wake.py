"""The converted wake of an adaptive run: XFE crack pieces read off the broken lattice bonds (host side).

A PD crack separates the nodes on its two sides. An edge of the Q4 mesh through the node centres
is *cut* when the crack runs between its two nodes (:class:`~jaxpd.adaptive.edges.BondGraph`).
An element with exactly two cut edges is crossed once by the crack: its Heaviside piece runs
between those two edges, so every node of it is on the side PD put it on. An element with one
cut edge holds a tip, one with three or four a branch or a loose fragment: neither is converted,
and their nodes stay PD (PD → XFE needs the crack path from the damage field: Giannakeas et al. 2020, part II).

A piece meets its neighbour at the point the neighbour (or the given pre-crack) already put on
their shared edge, else at the edge's midpoint, so a path is conforming. Pieces are converted
once and never move. Pieces joined by shared edges form one path, oriented end to start, with
one Heaviside row per node; a path keeps its id over the run (two paths that join keep the lower
id, and the other one's pieces are re-oriented to it).
"""

from __future__ import annotations

import numpy as np

from jaxpd.adaptive.cuts import plane_design, rasterise
from jaxpd.adaptive.edges import Edge, edge_elements, edge_midpoint, element_edges
from jaxpd.geometry import Lattice, Segment

def _edge_of(lattice: Lattice, j: int, i: int, point: np.ndarray, tol: float = 1e-9) -> Edge | None:
    """The edge of element (j, i) that ``point`` ``(2,)`` (m) lies on (within ``tol`` Δx), or None."""
    rel = (np.asarray(point, float) - lattice.origin) / lattice.dx - 0.5
    for edge, (axis, line) in zip(element_edges(j, i), ((1, j), (0, i + 1), (1, j + 1), (0, i))):
        if abs(rel[axis] - line) <= tol:
            return edge
    return None

class Wake:
    """The converted crack pieces of a run (module docstring).

    - ``ends``: element (j, i) → its piece's (start, end) edges; ``path``: element → path id.
    - ``points``: edge → the point (m) where the paths cross it; ``cut``: edge → whether the
      crack crosses it, fixed for the edges of converted elements.
    - ``renamed``: path id → (the id it joined, whether its pieces turned round), since the
      caller last cleared it: the joined path's Heaviside rows carry over (negated if turned).
    """

    def __init__(self, lattice: Lattice):
        self.lattice = lattice
        self.ends: dict[tuple[int, int], list] = {}
        self.path: dict[tuple[int, int], int] = {}
        self.points: dict[Edge, np.ndarray] = {}
        self.cut: dict[Edge, bool] = {}
        self.renamed: dict[int, tuple[int, bool]] = {}
        self._next = 0

    def add_exact(self, points) -> None:
        """Convert a given crack polyline ``points`` ``(n, 2)`` (m) as it is: its pieces that run
        from edge to edge (:func:`~jaxpd.adaptive.cuts.rasterise`) become one path; the piece that
        ends inside an element (a tip) is left to the bonds."""
        lat = self.lattice
        path = rasterise(points, lat)
        ident, added = self._next, False
        for a, b in zip(path[:-1], path[1:]):
            i, j = (int(k) for k in np.floor(((a + b) / 2 - lat.origin) / lat.dx - 0.5))
            if not self._inside(j, i) or (j, i) in self.ends:
                continue
            edges = _edge_of(lat, j, i, a), _edge_of(lat, j, i, b)
            if None in edges:
                continue
            self.ends[(j, i)], self.path[(j, i)] = list(edges), ident
            for edge in element_edges(j, i):
                self.cut[edge] = self.cut.get(edge, False) or edge in edges
            for edge, point in zip(edges, (a, b)):
                self.points.setdefault(edge, point)
            added = True
        self._next += added

    def convert(self, candidates: np.ndarray, sides) -> bool:
        """Convert the ``candidates`` ``(ny - 1, nx - 1)`` bool (far from every tip, some edge cut)
        not converted yet that the crack crosses once: two cut edges (``sides``, a
        :class:`~jaxpd.adaptive.edges.BondGraph` with :attr:`cut` fixed, :meth:`~jaxpd.adaptive.edges.BondGraph.fix`),
        and enough nodes across it at every corner for its opening. Returns whether any was."""
        lat = self.lattice
        xy = lat.points()
        new = []
        for j, i in self._open(candidates):
            edges = [e for e in element_edges(j, i) if sides.separated(e)]
            corners = ((j + dj) * lat.nx + i + di for dj in (0, 1) for di in (0, 1))
            if len(edges) == 2 and all(plane_design(xy, n, sides.other_side(n), lat.dx) is not None for n in corners):
                new.append((j, i))
                self.ends[(j, i)] = edges
                for edge in element_edges(j, i):
                    self.cut.setdefault(edge, edge in edges)
                for edge in edges:
                    self.points.setdefault(edge, edge_midpoint(lat, edge))
        if new:
            self._join(new)
        return bool(new)

    def crossed(self, candidates: np.ndarray, sides) -> list[tuple[int, int]]:
        """The elements (j, i) of ``candidates`` ``(ny - 1, nx - 1)`` bool not converted that the
        crack crosses (some edge cut in ``sides``)."""
        return [(j, i) for j, i in self._open(candidates) if any(map(sides.separated, element_edges(j, i)))]

    def _open(self, candidates: np.ndarray) -> list[tuple[int, int]]:
        """The elements (j, i) of ``candidates`` not converted yet."""
        return [(int(j), int(i)) for j, i in np.argwhere(candidates) if (int(j), int(i)) not in self.ends]


    def _join(self, new) -> None:
        """Give the ``new`` elements path ids and orientations from the pieces they touch."""
        holders = self._holders()
        fresh = set(new)
        for seed in new:
            if seed not in fresh:
                continue
            component, stack = [seed], [seed]
            seen = {seed}
            while stack:  # the pieces connected to seed
                element = stack.pop()
                for edge in self.ends[element]:
                    for other in holders[edge]:
                        if other not in seen:
                            seen.add(other)
                            component.append(other)
                            stack.append(other)
            old = [self.path[e] for e in component if e in self.path]
            ident = min(old) if old else self._next
            self._next += not old
            kept = [e for e in component if self.path.get(e) == ident] or [seed]
            joined = {self.path[e]: (e, list(self.ends[e])) for e in component if self.path.get(e, ident) != ident}
            self._orient(kept, set(component), holders)
            for other, (element, ends) in joined.items():  # a path that joins whole keeps its rows, turned if it turned
                if all(self.path.get(e) != other for e in self.ends if e not in seen):
                    self.renamed[other] = (ident, self.ends[element] != ends)
            for element in component:
                self.path[element] = ident
            fresh -= seen

    def _orient(self, start, component: set, holders) -> None:
        """Orient the pieces of ``component`` end to start, outward from the pieces ``start``."""
        done, stack = set(start), list(start)
        while stack:
            element = stack.pop()
            first, last = self.ends[element]
            for edge in (first, last):
                for other in holders[edge]:
                    if other in done or other not in component:
                        continue
                    a, b = self.ends[other]
                    # across the end of this piece the next one starts, across its start the last one ends
                    if (edge == last) != (edge == a):
                        self.ends[other] = [b, a]
                    done.add(other)
                    stack.append(other)

    def pieces(self) -> list[tuple[tuple[int, int], Segment, int]]:
        """Every converted piece as ``(element (j, i), segment (m), path id)``, elements in row-major order."""
        return [(element, Segment(tuple(self.points[a]), tuple(self.points[b])), self.path[element])
                for element, (a, b) in sorted(self.ends.items())]

    def nodes(self) -> np.ndarray:
        """``(ny, nx)`` bool: the corner nodes of the converted elements."""
        out = np.zeros(self.lattice.shape, bool)
        for j, i in self.ends:
            out[j:j + 2, i:i + 2] = True
        return out

    def beyond_ends(self) -> list[tuple[int, int]]:
        """The elements (inside the lattice) across the open ends of the paths: where the crack
        goes on unconverted, so they must stay PD."""
        return [(j, i) for edge, held in self._holders().items() if len(held) == 1
                for j, i in edge_elements(edge) if (j, i) not in self.ends and self._inside(j, i)]

    def _holders(self) -> dict[Edge, list]:
        """edge → the converted elements that hold it (one or two)."""
        holders: dict[Edge, list] = {}
        for element, edges in self.ends.items():
            for edge in edges:
                holders.setdefault(edge, []).append(element)
        return holders

    def _inside(self, j: int, i: int) -> bool:
        """Whether element (j, i) is in the lattice."""
        return 0 <= j < self.lattice.ny - 1 and 0 <= i < self.lattice.nx - 1
