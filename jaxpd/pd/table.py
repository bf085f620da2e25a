"""Every PD bond of a model once, as plain numpy arrays: to compare a run with another PD code
without reading the padded bond arrays (:mod:`jaxpd.pd.bonds`)."""

from __future__ import annotations

import dataclasses

import numpy as np

from jaxpd.geometry import Lattice

#: A bond of a soft breaking rule (:mod:`jaxpd.pd.breaking`) counts as intact above this weight μ.
INTACT_WEIGHT = 0.5


@dataclasses.dataclass(frozen=True)
class BondTable:
    """The bonds of a model (each once, listed at the end that owns it), host numpy.

    - ``pairs``: ``(n_bonds, 2)`` int64, the two ends' node indices, row-major with x fastest
      (node ``k`` is ``lattice.points()[k]``, the order of ``/nodes/x`` and ``/nodes/y`` in a run file).
    - ``points``: ``(n_bonds, 2, 2)`` float64, the two ends' reference positions ``[end, (x, y)]`` (m).
    - ``precracked``: ``(n_bonds,)`` bool, broken at t = 0 (the bond crosses a pre-crack).
    - ``breakable``: ``(n_bonds,)`` bool, may break (neither end lies in a no-fail zone).
    """

    pairs: np.ndarray
    points: np.ndarray
    precracked: np.ndarray
    breakable: np.ndarray

    @property
    def n_bonds(self) -> int:
        return len(self.pairs)


def _window(model):
    window = model.pd_window()
    if window is None:
        raise ValueError(f"{type(model).__name__} has no PD bonds to list")
    return window


def intact_flags(model, history) -> np.ndarray:
    """``(n_bonds,)`` bool: which bonds of :func:`bond_table` are intact in ``history`` (weight
    μ > :data:`INTACT_WEIGHT`), in the table's order."""
    force, _ = _window(model)
    family = np.asarray(force.bonds.family)
    return np.asarray(force.weights(model.bond_history(history)))[family] > INTACT_WEIGHT


def bond_table(model, lattice: Lattice, initial_history) -> BondTable:
    """The :class:`BondTable` of ``model`` on ``lattice`` (the lattice it was built on), with the
    pre-cracked set read from the bond history at t = 0 (``Simulation.state.bonds``).

    ValueError for a model without bonds (:meth:`~jaxpd.model.AbstractModel.pd_window` is None).
    """
    force, (row0, col0) = _window(model)
    bonds = force.bonds
    family = np.asarray(bonds.family)
    offset, row, col = np.nonzero(family)  # extended-grid slots; node (J, I) is lattice node (J - P, I - P)
    steps = np.asarray(bonds.offsets, np.int64)[offset]
    owner_row, owner_col = row - bonds.halo + row0, col - bonds.halo + col0
    partner_row, partner_col = owner_row + steps[:, 1], owner_col + steps[:, 0]
    if bonds.periodic_y:  # a periodic model spans the whole lattice
        partner_row %= lattice.ny
    pairs = np.stack([owner_row * lattice.nx + owner_col, partner_row * lattice.nx + partner_col], axis=1)
    return BondTable(pairs=pairs, points=lattice.points()[pairs], precracked=~intact_flags(model, initial_history),
                     breakable=np.asarray(bonds.breakable)[family])
