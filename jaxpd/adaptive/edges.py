"""Lattice neighbour bonds as the edges of the Q4 mesh through the node centres (host side, numpy).

The bond between two lattice neighbours (one Δx apart) is an element edge, so the broken ones
say where a PD crack may cross the mesh; :class:`BondGraph` says which nodes it really keeps apart.
"""

from __future__ import annotations

import numpy as np

from jaxpd.geometry import Lattice

#: An edge: ``("h", j, i)`` joins nodes (j, i) and (j, i + 1); ``("v", j, i)`` joins (j, i) and (j + 1, i).
Edge = tuple


def broken_edges(weights: np.ndarray, offsets, halo: int, body: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(across (ny, nx - 1), up (ny - 1, nx))`` bool: the neighbour bonds between body nodes
    that are broken (weight below 1/2), from the bond ``weights`` ``(n_off, ny+2P, nx+2P)`` of the
    whole lattice (zero outside the family, :meth:`jaxpd.pd.PDForce.weights`)."""
    ny, nx = body.shape
    h, v = offsets.index((1, 0)), offsets.index((0, 1))
    p = halo
    across = (weights[h, p:p + ny, p:p + nx - 1] < 0.5) & body[:, :-1] & body[:, 1:]
    up = (weights[v, p:p + ny - 1, p:p + nx] < 0.5) & body[:-1] & body[1:]
    return across, up


def _intact_at(weights: np.ndarray, offsets, halo: int, j: np.ndarray, i: np.ndarray) -> np.ndarray:
    """``(len(j), 2 n_off)`` bool: whether the bond from node (j, i) to node + d is intact, for d
    the ``offsets`` and then their opposites (each bond is stored at its owner, node − d for the
    opposites), from the bond ``weights`` ``(n_off, ny+2P, nx+2P)``."""
    d = np.asarray(offsets, int).reshape(-1, 2)
    n = np.arange(len(d))[:, None]
    rows, cols = halo + np.asarray(j)[None], halo + np.asarray(i)[None]
    own, partner = weights[n, rows, cols], weights[n, rows - d[:, 1:], cols - d[:, :1]]
    return np.concatenate([own, partner]).T >= 0.5


def element_breaks(across: np.ndarray, up: np.ndarray) -> np.ndarray:
    """``(ny - 1, nx - 1)`` int: how many of each element's four edges are broken."""
    return across[:-1].astype(int) + up[:, 1:] + across[1:] + up[:, :-1]


def element_edges(j: int, i: int) -> tuple[Edge, Edge, Edge, Edge]:
    """The bottom, right, top and left edges of element (j, i) (lower-left node (j, i))."""
    return ("h", j, i), ("v", j, i + 1), ("h", j + 1, i), ("v", j, i)


def edge_elements(edge: Edge) -> tuple[tuple[int, int], tuple[int, int]]:
    """The two elements (j, i) that share ``edge`` (either may lie outside the lattice)."""
    kind, j, i = edge
    return ((j - 1, i), (j, i)) if kind == "h" else ((j, i - 1), (j, i))


def edge_midpoint(lattice: Lattice, edge: Edge) -> np.ndarray:
    """The middle of ``edge``, ``(2,)`` (m)."""
    kind, j, i = edge
    x0, y0 = lattice.origin
    node = np.array([x0 + (i + 0.5) * lattice.dx, y0 + (j + 0.5) * lattice.dx])
    return node + (0.5 * lattice.dx, 0.0) if kind == "h" else node + (0.0, 0.5 * lattice.dx)


class BondGraph:
    """Which neighbouring nodes a PD crack keeps apart, from the bonds intact at one instant.

    The edge between two neighbours is *cut* when their bond is broken and they share few intact
    partners: fewer than half of the smaller of their intact families. Across a crack the two
    nodes see opposite sides, so they share only the odd bond that crosses it at a shallow angle;
    on one side, even a strip loosened from the face (its neighbour bonds broken, longer ones
    intact) shares most of its partners with the face. ``weights`` ``(n_off, ny+2P, nx+2P)``: the
    whole lattice's bond weights (zero outside the family, :meth:`jaxpd.pd.PDForce.weights`), or
    their mask ``weights >= 1/2`` (bool: the same graph).
    """

    def __init__(self, weights: np.ndarray, offsets, halo: int, body: np.ndarray):
        self.body = np.asarray(body, bool)
        directions = list(offsets) + [(-di, -dj) for di, dj in offsets]
        column = {d: k for k, d in enumerate(directions)}
        self.cut = []
        for (ei, ej), broken in zip(((1, 0), (0, 1)), broken_edges(weights, offsets, halo, self.body)):
            j, i = np.nonzero(broken)  # only a broken bond can be a cut edge: the rest is counted there
            first, second = (_intact_at(weights, offsets, halo, j + dj, i + di) for dj, di in ((0, 0), (ej, ei)))
            # partners shared by the edge's two ends: first + d = second + (d - e)
            pairs = [(k, column[(di - ei, dj - ej)]) for k, (di, dj) in enumerate(directions)
                     if (di - ei, dj - ej) in column]
            mine, theirs = (np.array([pair[m] for pair in pairs], int) for m in (0, 1))
            common = (first[:, mine] & second[:, theirs]).sum(axis=1)
            cut = np.zeros_like(broken)
            cut[j, i] = common < 0.5 * np.minimum(first.sum(axis=1), second.sum(axis=1))
            self.cut.append(cut)
        self._block()

    def _block(self) -> None:
        self.blocked = (self.cut[0] | ~(self.body[:, :-1] & self.body[:, 1:]),
                        self.cut[1] | ~(self.body[:-1] & self.body[1:]))
        self._sides = {}  # (node, near) -> sides(node, near), valid while the cut edges stay

    def fix(self, cuts: dict) -> None:
        """Take ``cuts`` (edge → cut) as they are: the edges of converted elements keep the state
        they were converted with, whatever breaks later around them."""
        for (kind, j, i), cut in cuts.items():
            self.cut[0 if kind == "h" else 1][j, i] = cut
        self._block()

    def separated(self, edge: Edge) -> bool:
        """Whether ``edge`` is cut (class docstring)."""
        kind, j, i = edge
        return bool(self.cut[0][j, i] if kind == "h" else self.cut[1][j, i])

    def element_cuts(self) -> np.ndarray:
        """``(ny - 1, nx - 1)`` int: how many of each element's edges are cut."""
        return element_breaks(*self.cut)

    def groups(self, rows: slice, cols: slice) -> np.ndarray:
        """``(len(rows), len(cols))`` int: the nodes of the box ``rows`` × ``cols`` labelled by side,
        two nodes on one side when a path of edges inside the box that are not cut (and stay in
        the body) joins them."""
        across, up = self.blocked
        r0, c0 = rows.start, cols.start
        h, w = rows.stop - r0, cols.stop - c0
        label = -np.ones((h, w), int)
        count = 0
        for start in np.ndindex(h, w):
            if label[start] >= 0:
                continue
            label[start] = count
            stack = [start]
            while stack:
                j, i = stack.pop()
                steps = ((j, i + 1, i + 1 >= w or across[r0 + j, c0 + i]), (j, i - 1, i == 0 or across[r0 + j, c0 + i - 1]),
                         (j + 1, i, j + 1 >= h or up[r0 + j, c0 + i]), (j - 1, i, j == 0 or up[r0 + j - 1, c0 + i]))
                for jj, ii, blocked in steps:
                    if not blocked and label[jj, ii] < 0:
                        label[jj, ii] = count
                        stack.append((jj, ii))
            count += 1
        return label

    def sides(self, node: int, near: int = 2) -> tuple[np.ndarray, np.ndarray]:
        """``(own, other)`` flat indices of the body nodes within ``near`` nodes of ``node`` (a
        square): those on its side, and those on the other side of the crack (the largest other
        group of the square, :meth:`groups`; empty if there is none). Kept until the cut edges
        change (:meth:`fix`): a switch asks again for the same nodes (the wake's corners, the
        jumps of new rows, the opening check), read-only."""
        key = (int(node), int(near))
        if key not in self._sides:
            self._sides[key] = self._split(*key)
        return self._sides[key]

    def _split(self, node: int, near: int) -> tuple[np.ndarray, np.ndarray]:
        ny, nx = self.body.shape
        j, i = divmod(node, nx)
        rows, cols = slice(max(0, j - near), min(ny, j + near + 1)), slice(max(0, i - near), min(nx, i + near + 1))
        label = self.groups(rows, cols)
        inside = self.body[rows, cols]
        own = label[j - rows.start, i - cols.start]

        def flat(mask):
            jj, ii = np.nonzero(mask)
            out = (jj + rows.start) * nx + (ii + cols.start)
            out.flags.writeable = False
            return out

        candidates = label[(label != own) & inside]
        other = flat((label == np.bincount(candidates).argmax()) & inside) if len(candidates) else flat(np.zeros_like(inside))
        return flat((label == own) & inside), other

    def other_side(self, node: int, near: int = 2) -> np.ndarray:
        """The ``other`` nodes of :meth:`sides`."""
        return self.sides(node, near)[1]
