"""Crack observables from damage fields (host side, numpy/scipy): tips, branches, speeds.

A crack is tracked from the tip of its pre-crack (the *seed*) along the pre-crack's direction:
its *crack set* is the connected set (8-neighbour) of nodes with φ ≥ ``threshold`` that touches
the seed, restricted to the half-plane ahead of the seed. The crack has branched where that set,
cut at a distance r from the seed, falls apart into two or more pieces that each run on for at
least ``min_branch_length``; the tip of each piece (the node farthest from the seed) is a branch
tip.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy import ndimage

from jaxpd.geometry import Lattice, Segment

_EIGHT = np.ones((3, 3), bool)

#: Ring nodes up to which :meth:`_Ring.one_piece` joins them pairwise instead of labelling a box.
_RING_NODES = 256

#: Damage at which a node counts as cracked (REFERENCE.md §7).
TIP_THRESHOLD = 0.35


@dataclasses.dataclass(frozen=True)
class CrackState:
    """One crack at one instant.

    - ``tips``: ``(n_tips, 2)`` tip positions (m): one before branching, one per branch after.
    - ``branch_point``: ``(2,)`` position (m) where the crack split, or None.
    """

    tips: np.ndarray
    branch_point: np.ndarray | None


def _crack_set(damage, lattice, crack, threshold):
    x, y = lattice.coordinates()
    seed = np.asarray(crack.end, float)
    direction = seed - np.asarray(crack.start, float)
    direction /= np.linalg.norm(direction)
    ahead = (x - seed[0]) * direction[0] + (y - seed[1]) * direction[1] > 0
    cracked = (damage >= threshold) & ahead
    dist = np.hypot(x - seed[0], y - seed[1])
    near_seed = cracked & (dist <= 1.5 * lattice.dx * np.sqrt(2))
    if not near_seed.any():
        return np.zeros_like(cracked), dist, None
    labels, _ = ndimage.label(cracked, structure=_EIGHT)
    keep = np.unique(labels[near_seed])
    return np.isin(labels, keep[keep > 0]), dist, labels


def crack_nodes(damage: np.ndarray, lattice: Lattice, crack: Segment, *,
                threshold: float = TIP_THRESHOLD) -> np.ndarray:
    """The crack set (see the module docstring) of the crack grown from ``crack``: ``(ny, nx)`` bool."""
    return _crack_set(np.asarray(damage), lattice, crack, threshold)[0]


def _box_of(rows: np.ndarray, columns: np.ndarray) -> tuple[slice, slice]:
    """The smallest box holding the True ``rows`` ``(ny,)`` and ``columns`` ``(nx,)`` (empty if none)."""
    (r,), (c,) = np.nonzero(rows), np.nonzero(columns)
    if not len(r) or not len(c):
        return slice(0, 0), slice(0, 0)
    return slice(r[0], r[-1] + 1), slice(c[0], c[-1] + 1)


def _farthest(points_mask, dist, x, y):
    """The node of ``points_mask`` farthest from the seed; ties go to the highest, then leftmost."""
    idx = np.flatnonzero(points_mask.ravel())
    d = dist.ravel()[idx]
    far = idx[d >= d.max() - 1e-9 * d.max()]
    pick = far[np.lexsort((x.ravel()[far], -y.ravel()[far]))[0]]
    return np.array([x.ravel()[pick], y.ravel()[pick]])


class _Ring:
    """A quick test that the crack set ``cset`` ``(ny, nx)`` cut at a radius r from the seed
    (distances ``dist``, m) is in one piece, for r above :attr:`safe`; ``pieces``: labels whose
    classes are the set's pieces (8-connected), as :func:`_crack_set` found them.

    ``safe`` is the largest over the pieces of each piece's least distance. Above it, every
    piece of the set beyond r holds a node with a set neighbour inside r (follow its piece of
    ``cset`` towards that piece's nodes inside r); so the cut is in one piece when those nodes
    of the ring at r are. They are a few, so :meth:`one_piece` joins them pairwise (a long ring:
    labels its box) instead of labelling everything beyond r."""

    def __init__(self, cset: np.ndarray, dist: np.ndarray, pieces: np.ndarray):
        self.rows, self.columns = np.nonzero(cset)
        self.dist = dist[self.rows, self.columns]
        inside = np.pad(np.where(cset, dist, np.inf), 1, constant_values=np.inf)
        self.inner = np.full(len(self.rows), np.inf)  # the least distance among each node's set neighbours
        for dj in (-1, 0, 1):
            for di in (-1, 0, 1):
                if dj or di:
                    self.inner = np.minimum(self.inner, inside[1 + dj + self.rows, 1 + di + self.columns])
        piece = pieces[self.rows, self.columns]
        order = np.lexsort((self.dist, piece))
        first = np.r_[True, piece[order][1:] != piece[order][:-1]]  # each piece's nearest node
        self.safe = float(self.dist[order][first].max())

    def one_piece(self, r: float) -> bool:
        """Whether the set's nodes at least ``r`` (m) from the seed with a set neighbour nearer
        than ``r`` are one 8-connected piece (some, and ``r`` above :attr:`safe`)."""
        ring = (self.dist >= r) & (self.inner < r)
        if r <= self.safe or not ring.any():
            return False
        rows, columns = self.rows[ring], self.columns[ring]
        if len(rows) > _RING_NODES:  # a long ring: label its box
            nodes = np.zeros((rows.max() - rows.min() + 1, columns.max() - columns.min() + 1), bool)
            nodes[rows - rows.min(), columns - columns.min()] = True
            return ndimage.label(nodes, structure=_EIGHT)[1] == 1
        touch = (np.abs(rows[:, None] - rows[None]) <= 1) & (np.abs(columns[:, None] - columns[None]) <= 1)
        reached = touch[0]
        while True:  # grow the piece of the first node through its 8-neighbours in the ring
            grown = touch[reached].any(axis=0)
            if np.array_equal(grown, reached):
                return bool(reached.all())
            reached = grown


def crack_state(
    damage: np.ndarray,
    lattice: Lattice,
    crack: Segment,
    *,
    threshold: float = TIP_THRESHOLD,
    min_branch_length: float = 5e-3,
) -> CrackState:
    """Tips and branch point of the crack grown from ``crack`` in a damage field ``(ny, nx)``.

    ``min_branch_length`` (m): shorter side cracks do not count as branches. Before any growth
    the tip is the pre-crack's end.
    """
    x, y = lattice.coordinates()
    cset, dist, pieces = _crack_set(np.asarray(damage), lattice, crack, threshold)
    if not cset.any():
        return CrackState(tips=np.asarray([crack.end], float), branch_point=None)
    reach = dist[cset].max()
    farthest = np.where(cset, dist, -np.inf)
    row_reach, column_reach = farthest.max(axis=1), farthest.max(axis=0)
    ring = _Ring(cset, dist, pieces)
    for r in np.arange(0.0, reach - min_branch_length + lattice.dx, lattice.dx):
        if ring.one_piece(r):
            continue  # the cut at r is in one piece: no branch there
        box = _box_of(row_reach >= r, column_reach >= r)  # the nodes beyond r, labelled in their box only
        outer = cset[box] & (dist[box] >= r)
        labels, n = ndimage.label(outer, structure=_EIGHT)
        if n < 2:
            continue
        ids = np.arange(1, n + 1)
        lengths = ndimage.maximum(dist[box], labels, ids) - r
        branches = ids[np.asarray(lengths) >= min_branch_length]
        if len(branches) >= 2:
            tips = np.array([_farthest(labels == b, dist[box], x[box], y[box]) for b in branches])
            ring = cset & (np.abs(dist - r) <= 0.75 * lattice.dx)
            point = np.array([x[ring].mean(), y[ring].mean()])
            return CrackState(tips=tips[np.argsort(-tips[:, 1])], branch_point=point)
    return CrackState(tips=_farthest(cset, dist, x, y)[None], branch_point=None)


@dataclasses.dataclass(frozen=True)
class CrackHistory:
    """One crack over a run's dumps.

    - ``times``: ``(n_dumps,)`` (s).
    - ``tips``: list of ``(n_tips, 2)`` arrays (m), one per dump.
    - ``speeds``: ``(n_dumps,)`` crack speed per Eq. 40 (m/s), the fastest branch; NaN at dump 0.
    - ``branch_point``: ``(2,)`` (m) at the last dump, or None.
    """

    times: np.ndarray
    tips: list
    speeds: np.ndarray
    branch_point: np.ndarray | None

    @property
    def max_speed(self) -> float:
        return float(np.nanmax(self.speeds)) if len(self.speeds) > 1 else float("nan")

    def angle_deg(self, over: float) -> float:
        """Angle (degrees, 0–180) between the +x axis and the crack's first ``over`` metres of growth.

        The least-squares line through the seed and the tips of the dumps whose tip lies within
        ``over`` of the seed (the first tip beyond it included); NaN before any growth.
        """
        seed = self.tips[0][0]
        path = [seed]
        for tips in self.tips[1:]:
            tip = tips[0]
            if np.hypot(*(tip - seed)) > 1e-12:
                path.append(tip)
            if np.hypot(*(tip - seed)) >= over:
                break
        if len(path) < 2:
            return float("nan")
        d = np.asarray(path) - seed
        direction = np.linalg.svd(d, full_matrices=False)[2][0]  # least-squares line through the seed
        if direction @ d[-1] < 0:
            direction = -direction
        return float(np.degrees(np.arctan2(abs(direction[1]), direction[0])))

    def growth_time(self, min_growth: float) -> float:
        """First dump time (s) at which some tip moved more than ``min_growth`` (m); NaN if never."""
        start = self.tips[0][0]
        for t, tips in zip(self.times, self.tips):
            if np.max(np.hypot(*(tips - start).T)) > min_growth:
                return float(t)
        return float("nan")


def crack_history(
    times,
    damages,
    lattice: Lattice,
    crack: Segment,
    *,
    threshold: float = TIP_THRESHOLD,
    min_branch_length: float = 5e-3,
    min_track_length: float = 2e-3,
) -> CrackHistory:
    """Track ``crack`` over dumps: ``times`` ``(n,)`` (s), ``damages`` ``(n, ny, nx)``.

    Tips are followed per dump with branches of at least ``min_track_length`` (m), so a young
    branch is followed as soon as it is distinct; the branch point is taken from the last dump
    with ``min_branch_length`` (m). Speed (paper Eq. 40): v_l = ‖x_l − x_{l−1}‖ / (t_l − t_{l−1});
    each tip of the previous dump is followed to the nearest tip of this one (a branch is
    followed from the dump after it appears) and the fastest is reported.
    """
    times = np.asarray(times, float)
    tips = [crack_state(d, lattice, crack, threshold=threshold, min_branch_length=min_track_length).tips
            for d in damages]
    final = crack_state(damages[-1], lattice, crack, threshold=threshold, min_branch_length=min_branch_length)
    speeds = np.full(len(times), np.nan)
    for l in range(1, len(times)):
        prev, cur = tips[l - 1], tips[l]
        gaps = np.hypot(cur[:, None, 0] - prev[None, :, 0], cur[:, None, 1] - prev[None, :, 1])
        speeds[l] = gaps.min(axis=0).max() / (times[l] - times[l - 1])
    return CrackHistory(times=times, tips=tips, speeds=speeds, branch_point=final.branch_point)


def mirror_asymmetry(damage: np.ndarray) -> float:
    """max |φ(x, y) − φ(x, H − y)| of a damage field ``(ny, nx)`` on a lattice symmetric in y."""
    damage = np.asarray(damage)
    return float(np.max(np.abs(damage - damage[::-1])))
