"""Crack tracks of an adaptive run (host side, numpy): the path each crack tip has run along.

A track starts at a tracked pre-crack (its vertices are the pre-crack's points) or at a branch
point, and grows by the tip positions found at each switch (:func:`jaxpd.observe.crack_state`:
the tips as the observables define them). When a crack branches, its track ends at the branch
point and one track per branch starts there. Vertices far behind every tip are *converted*: the
XFE elements along them get the crack as Heaviside enrichment. A converted vertex is first moved
to the middle of the damaged band around it (where the PD crack runs) and then never moves again.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from jaxpd.geometry import Lattice, Segment
from jaxpd.observe import TIP_THRESHOLD, crack_state


@dataclasses.dataclass
class Track:
    """One crack path.

    - ``ident``: its path id (stable over the run); ``crack``: the tracked pre-crack it grew from.
    - ``vertices``: list of ``(2,)`` points (m), from its start to its latest tip.
    - ``tip``: ``(2,)`` the tip now (m); ``open``: False once it ended at a branch point.
    - ``converted``: how many leading vertices are fixed and converted to XFE; ``exact``: how
      many leading vertices are given points (the pre-crack's, a branch point), never moved.
    """

    ident: int
    crack: int
    vertices: list
    tip: np.ndarray
    open: bool = True
    converted: int = 0
    exact: int = 1

    def path(self) -> np.ndarray:
        """The vertices to enrich: the converted ones and the next one (inside PD), ``(n, 2)`` (m)."""
        return np.asarray((self.vertices + [self.tip])[: self.converted + 1], float)

    def unconverted(self) -> np.ndarray:
        """The vertices from the end of :meth:`path` to the tip, ``(n, 2)`` (m)."""
        return np.asarray((self.vertices + [self.tip])[self.converted:], float)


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
    """The tracks of every tracked pre-crack of a run.

    ``cracks``: each tracked crack as its segments (the last one's end is the seed tip);
    ``first_ident``: the path id of the first track (ids below it belong to untracked cracks);
    ``min_branch_length`` (m): as :func:`~jaxpd.observe.crack_history`'s ``min_track_length``.
    """

    def __init__(self, cracks, lattice: Lattice, first_ident: int, min_branch_length: float = 2e-3):
        self.lattice = lattice
        self.seeds = [segments[-1] for segments in cracks]
        self.min_branch_length = min_branch_length
        self.tracks: list[Track] = []
        self.junctions: list[np.ndarray] = []
        for c, segments in enumerate(cracks):
            points = [np.asarray(segments[0].start, float)] + [np.asarray(s.end, float) for s in segments]
            self.tracks.append(Track(ident=first_ident + c, crack=c, vertices=points[:-1], tip=points[-1],
                                     exact=len(points)))
        self._next = first_ident + len(cracks)

    @property
    def tips(self) -> np.ndarray:
        """``(n, 2)`` the tips of the open tracks (m)."""
        return np.asarray([t.tip for t in self.tracks if t.open], float).reshape(-1, 2)

    def update(self, damage: np.ndarray) -> None:
        """Follow the tips in the damage field ``(ny, nx)`` of the whole lattice."""
        for c, seed in enumerate(self.seeds):
            crop, box = _crop(damage, self.lattice, np.asarray(seed.end), TIP_THRESHOLD)
            state = crack_state(crop, box, Segment(seed.start, seed.end), min_branch_length=self.min_branch_length)
            self._follow(c, np.asarray(state.tips, float), state.branch_point)

    def _follow(self, crack: int, tips: np.ndarray, branch_point) -> None:
        spacing = 2 * self.lattice.dx
        open_tracks = [t for t in self.tracks if t.open and t.crack == crack]
        if len(tips) > len(open_tracks) and branch_point is not None:
            parent = min(open_tracks, key=lambda t: min(np.hypot(*(np.asarray(t.vertices[-1:] + [t.tip]) - branch_point).T)))
            self._end_at(parent, np.asarray(branch_point, float))
            taken = [t for t in open_tracks if t is not parent]
            free = [k for k, tip in enumerate(tips)
                    if not taken or min(np.hypot(*(tip - t.tip)) for t in taken) > spacing]
            born = free[: len(tips) - len(taken)]
            for k in born:
                self.tracks.append(Track(ident=self._next, crack=crack, vertices=[np.asarray(branch_point, float)],
                                         tip=tips[k], converted=1))
                self._next += 1
            open_tracks = taken
            tips = np.delete(tips, born, axis=0)  # the other open tracks follow the tips left
        for track in open_tracks:  # each open track follows its nearest tip; one that finds none stays
            if not len(tips):
                break
            k = int(np.argmin(np.hypot(*(tips - track.tip).T)))
            start = np.asarray(track.vertices[0], float)
            ahead = np.hypot(*(track.tip - start)) >= np.hypot(*(np.asarray(track.vertices[-1]) - start)) + spacing
            if ahead:  # vertices only move away from the track's start: a path never doubles back
                track.vertices.append(track.tip)
            track.tip = tips[k]

    def _end_at(self, track: Track, point: np.ndarray) -> None:
        """End ``track`` at the branch ``point``: vertices past it (farther from the track's start) go."""
        start = np.asarray(track.vertices[0], float)
        reach = np.hypot(*(point - start))
        keep = [v for k, v in enumerate(track.vertices) if k < max(track.converted, 1) or np.hypot(*(v - start)) < reach]
        track.vertices = keep + [point]
        track.tip = point
        track.open = False
        self.junctions.append(point)

    def convert(self, damage: np.ndarray, wake: float, junction_radius: float) -> bool:
        """Fix and convert the vertices of every track that lie farther than ``wake`` (m) from
        every open tip and ``junction_radius`` from every branch point; returns whether any was."""
        tips = self.tips
        points = np.concatenate([tips, np.asarray(self.junctions).reshape(-1, 2)])
        radius = np.concatenate([np.full(len(tips), wake), np.full(len(self.junctions), junction_radius)])
        changed = False
        for track in self.tracks:
            n = track.converted
            while n < len(track.vertices) and np.all(np.hypot(*(points - track.vertices[n]).T) >= radius):
                if n >= track.exact:
                    track.vertices[n] = self._centre(damage, track.vertices[n])
                n += 1
            if n > track.converted:
                track.converted, changed = n, True
        return changed

    def _centre(self, damage: np.ndarray, point: np.ndarray) -> np.ndarray:
        """The middle of the damaged band (φ ≥ the tip threshold) within 1.5 Δx of ``point``."""
        lat = self.lattice
        xy = lat.points()
        near = np.flatnonzero(np.hypot(*(xy - point).T) <= 1.5 * lat.dx)
        cracked = near[damage.ravel()[near] >= TIP_THRESHOLD]
        return xy[cracked].mean(axis=0) if len(cracked) else np.asarray(point, float)
