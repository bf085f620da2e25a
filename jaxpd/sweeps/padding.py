"""Padding pure-PD models to a common capacity, so that members of different size stack and vmap.

A :class:`Capacity` is a lattice shape ``(ny, nx)`` and a set of bond offsets. A member's lattice
sits in the lower-left corner of the capacity grid; the nodes beyond it have no bonds, no load,
no prescribed motion and no free dofs, so they never move. Offsets the member does not have get
zero stiffness and start broken. Every added term of the force is an exact zero, so a padded
member computes the same numbers as the unpadded one, bit for bit.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from jaxpd.checks import require
from jaxpd.pd.model import PDModel
from jaxpd.solve import State


@dataclasses.dataclass(frozen=True)
class Capacity:
    """A common allocation: lattice ``shape`` ``(ny, nx)`` and half-family ``offsets`` (sorted)."""

    shape: tuple[int, int]
    offsets: tuple[tuple[int, int], ...]

    @property
    def halo(self) -> int:
        return max(max(abs(di), abs(dj)) for di, dj in self.offsets)

    @property
    def work(self) -> int:
        """Bond slots per member (offsets × extended grid nodes): the cost of one step, in bond updates."""
        p = self.halo
        return len(self.offsets) * (self.shape[0] + 2 * p) * (self.shape[1] + 2 * p)


def paddable(model) -> bool:
    """Whether ``model`` can be padded to a larger capacity (a non-periodic pure-PD model)."""
    return isinstance(model, PDModel) and not model.pd.bonds.periodic_y


def capacity_of(model) -> Capacity:
    """The capacity of a pure-PD ``model`` alone."""
    return Capacity(shape=model.mass.shape[1:], offsets=model.pd.bonds.offsets)


def union(capacities) -> Capacity:
    """The smallest capacity that holds every one of ``capacities``."""
    capacities = list(capacities)
    shape = tuple(max(c.shape[k] for c in capacities) for k in range(2))
    offsets = sorted({o for c in capacities for o in c.offsets})
    return Capacity(shape=shape, offsets=tuple(offsets))


def _embed(array, capacity: Capacity, halo: int, offsets, fill) -> np.ndarray:
    """A per-bond array ``(n_off, ny+2P, nx+2P)`` placed in the capacity's ``(n_c, …)`` layout
    (host numpy, so that padding compiles nothing)."""
    array = np.asarray(array)
    p_c = capacity.halo
    ny, nx = capacity.shape
    shift = p_c - halo
    out = np.full((len(capacity.offsets), ny + 2 * p_c, nx + 2 * p_c), np.asarray(fill), array.dtype)
    rows = np.asarray([capacity.offsets.index(o) for o in offsets])
    out[rows, shift : shift + array.shape[1], shift : shift + array.shape[2]] = array
    return out


def _grid(field, capacity: Capacity, fill=0.0) -> np.ndarray:
    """A ``(..., ny, nx)`` nodal field padded at the top and right to the capacity shape (host numpy)."""
    field = np.asarray(field)
    ny, nx = capacity.shape
    widths = [(0, 0)] * (field.ndim - 2) + [(0, ny - field.shape[-2]), (0, nx - field.shape[-1])]
    return np.pad(field, widths, constant_values=fill)


def pad_model(model: PDModel, capacity: Capacity, dx: float) -> PDModel:
    """``model`` (lattice spacing ``dx``, m) padded to ``capacity`` (see the module docstring): its
    grid takes the capacity shape.

    Raises ValueError if the model is not :func:`paddable` or does not fit the capacity.
    """
    require(paddable(model), "only non-periodic pure-PD models can be padded to a capacity")
    b = model.pd.bonds
    ny, nx = model.mass.shape[1:]
    require(ny <= capacity.shape[0] and nx <= capacity.shape[1] and set(b.offsets) <= set(capacity.offsets),
            f"model of shape {(ny, nx)} with {b.n_offsets} offsets does not fit capacity {capacity.shape}")
    off = np.asarray(capacity.offsets, float)
    norm = np.hypot(off[:, 0], off[:, 1])
    own = np.asarray([capacity.offsets.index(o) for o in b.offsets])
    dtype = b.stiffness.dtype
    unit, length = (off / norm[:, None]).astype(dtype), (norm * dx).astype(dtype)
    stiffness = np.zeros(len(capacity.offsets), dtype)
    unit[own], length[own], stiffness[own] = np.asarray(b.unit), np.asarray(b.length), np.asarray(b.stiffness)
    bonds = dataclasses.replace(
        b, offsets=capacity.offsets, halo=capacity.halo, unit=unit, length=length, stiffness=stiffness,
        family=_embed(b.family, capacity, b.halo, b.offsets, False),
        breakable=_embed(b.breakable, capacity, b.halo, b.offsets, False),
    )
    pd = dataclasses.replace(model.pd, bonds=bonds, rows=_grid(model.pd.rows, capacity))
    mass = _grid(model.mass, capacity, fill=1.0)  # any positive mass: these dofs never move
    schedule = model.schedule
    if schedule is not None:  # timed patterns (k, 2, ny, nx) pad like the step fields
        schedule = dataclasses.replace(
            schedule, forces=None if schedule.forces is None else _grid(schedule.forces, capacity),
            velocities=None if schedule.velocities is None else _grid(schedule.velocities, capacity))
    return dataclasses.replace(model, pd=pd, mass=mass, load=_grid(model.load, capacity),
                               free=_grid(model.free, capacity), velocity=_grid(model.velocity, capacity),
                               schedule=schedule)


def pad_state(state: State, model: PDModel, capacity: Capacity) -> State:
    """A state of the unpadded ``model`` in the layout of ``pad_model(model, capacity)``."""
    b = model.pd.bonds
    fill = np.asarray(model.pd.rule.broken(state.bonds.dtype))
    return dataclasses.replace(
        state, u=_grid(state.u, capacity), v=_grid(state.v, capacity), a=_grid(state.a, capacity),
        bonds=_embed(state.bonds, capacity, b.halo, b.offsets, fill),
    )


def crop(field, shape: tuple[int, int]):
    """The ``(..., ny, nx)`` corner of a padded nodal field (undoes the grid padding)."""
    return field[..., : shape[0], : shape[1]]


def unpad_state(state: State, model: PDModel, capacity: Capacity) -> State:
    """Undo :func:`pad_state`: the state in the layout of the unpadded ``model``."""
    b = model.pd.bonds
    shift = capacity.halo - b.halo
    rows = np.asarray([capacity.offsets.index(o) for o in b.offsets])
    ny, nx = b.family.shape[1:]
    bonds = np.asarray(state.bonds)[rows, shift : shift + ny, shift : shift + nx]
    shape = model.mass.shape[1:]
    return dataclasses.replace(state, u=crop(state.u, shape), v=crop(state.v, shape), a=crop(state.a, shape),
                               bonds=bonds)
