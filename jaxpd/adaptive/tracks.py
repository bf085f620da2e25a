"""Crack tips of an adaptive run (host side, numpy): where the PD discs of the region go.

A track starts at a tracked pre-crack's tip or at a branch point, and follows the tip found at
each switch (:func:`jaxpd.observe.crack_state`: the tips as the observables define them). When a
crack branches, its track ends at the branch point (a junction, kept PD) and one track per branch
starts there. A tip is the middle of the nodes near it that tie for farthest from the seed, so a
crack on a line between two node rows has its tip on that line, and a symmetric problem a
symmetric region.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from jaxpd.geometry import Lattice, Segment
from jaxpd.observe import TIP_THRESHOLD, crack_state


@dataclasses.dataclass
class Track:
    """One crack tip: ``crack``, the tracked pre-crack it grew from; ``tip`` ``(2,)`` (m) now;
    ``open``: False once it ended at a branch point."""

    crack: int
    tip: np.ndarray
    open: bool = True


def _crop(damage: np.ndarray, lattice: Lattice, seed: np.ndarray, threshold: float):
    """``(damage, lattice)`` cut to the box of the nodes with φ ≥ ``threshold`` and the seed, plus
    two nodes: :func:`crack_state` labels it many times, so it works on the crack's box only."""
    rows, cols = np.nonzero(damage >= threshold)
    x0, y0 = lattice.origin
    sj, si = int((seed[1] - y0) / lattice.dx), int((seed[0] - x0) / lattice.dx)
    r0 = max(0, min([sj] + list(rows)) - 2)
    r1 = min(lattice.ny, max([sj] + list(rows)) + 3)
    c0 = max(0, min([si] + list(cols)) - 2)
    c1 = min(lattice.nx, max([si] + list(cols)) + 3)
    box = Lattice(nx=c1 - c0, ny=r1 - r0, dx=lattice.dx, thickness=lattice.thickness,
                  origin=(x0 + c0 * lattice.dx, y0 + r0 * lattice.dx))
    return damage[r0:r1, c0:c1], box


class CrackTracks:
    """The tips of every tracked pre-crack of a run.

    ``cracks``: each tracked crack as its segments (the last one's end is the seed tip);
    ``min_branch_length`` (m): as :func:`~jaxpd.observe.crack_history`'s ``min_track_length``.
    """

    def __init__(self, cracks, lattice: Lattice, min_branch_length: float = 2e-3):
        self.lattice = lattice
        self.seeds = [segments[-1] for segments in cracks]
        self.min_branch_length = min_branch_length
        self.tracks = [Track(crack=c, tip=np.asarray(seed.end, float)) for c, seed in enumerate(self.seeds)]
        self.junctions: list[np.ndarray] = []

    @property
    def tips(self) -> np.ndarray:
        """``(n, 2)`` the tips of the open tracks (m)."""
        return np.asarray([t.tip for t in self.tracks if t.open], float).reshape(-1, 2)

    def update(self, damage: np.ndarray) -> None:
        """Follow the tips in the damage field ``(ny, nx)`` of the whole lattice."""
        for c, seed in enumerate(self.seeds):
            crop, box = _crop(damage, self.lattice, np.asarray(seed.end), TIP_THRESHOLD)
            state = crack_state(crop, box, Segment(seed.start, seed.end), min_branch_length=self.min_branch_length)
            tips = np.asarray([_centred(crop, box, seed, tip, self.min_branch_length)
                             for tip in state.tips])
            self._follow(c, tips, state.branch_point)

    def _follow(self, crack: int, tips: np.ndarray, branch_point) -> None:
        """Move the open tracks of ``crack`` to its ``tips`` ``(n, 2)`` (m); more tips than tracks
        with a ``branch_point`` ``(2,)`` end the parent there and start the new branches' tracks."""
        spacing = 2 * self.lattice.dx
        open_tracks = [t for t in self.tracks if t.open and t.crack == crack]
        if len(tips) > len(open_tracks) and branch_point is not None:
            parent = min(open_tracks, key=lambda t: np.hypot(*(t.tip - branch_point)))
            parent.open = False
            self.junctions.append(np.asarray(branch_point, float))
            taken = [t for t in open_tracks if t is not parent]
            free = [k for k, tip in enumerate(tips)
                    if not taken or min(np.hypot(*(tip - t.tip)) for t in taken) > spacing]
            born = free[: len(tips) - len(taken)]
            self.tracks += [Track(crack=crack, tip=tips[k]) for k in born]
            open_tracks = taken
            tips = np.delete(tips, born, axis=0)  # the other open tracks follow the tips left
        for track in open_tracks:  # each open track follows its nearest tip; one that finds none stays
            if len(tips):
                track.tip = tips[int(np.argmin(np.hypot(*(tips - track.tip).T)))]


def _centred(damage: np.ndarray, lattice: Lattice, seed: Segment, tip: np.ndarray, reach: float) -> np.ndarray:
    """``(2,)`` (m): the middle of the cracked nodes (φ ≥ the tip threshold in ``damage`` ``(ny, nx)``)
    ahead of the ``seed`` pre-crack, within ``reach`` (m, less than the gap between two branches'
    tips) of ``tip`` ``(2,)`` (m), that are as far from the seed's end as it is."""
    xy = lattice.points()[damage.ravel() >= TIP_THRESHOLD]  # the cracked nodes, in lattice order
    end = np.asarray(seed.end, float)
    distance = np.hypot(*(tip - end))
    far = np.abs(np.hypot(*(xy - end).T) - distance) <= 1e-9 * max(distance, lattice.dx)
    ahead = (xy - end) @ (end - np.asarray(seed.start, float)) > 0
    near = np.hypot(*(xy - tip).T) <= reach
    ties = xy[far & ahead & near]
    return ties.mean(axis=0) if len(ties) else np.asarray(tip, float)
