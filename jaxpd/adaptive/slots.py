"""The PD nodes of an adaptive model as a fixed-capacity list of slots, and their bond forces.

A slot holds one PD node and its whole family, one entry per direction: direction ``2n`` is the
half-family offset ``n`` of :class:`~jaxpd.pd.BondFamily` (the bond stored at the node itself in
the lattice's history), direction ``2n + 1`` its opposite (the bond stored at the partner,
``node - offset``). Only the slot's own node receives the force (paper Eq. 31), so the cost is
that of the PD nodes' bonds, whatever the shape of the region.

Each entry carries its bond's history while the slots stay as they are: the model's history is
the lattice's ``(n_off, ny+2P, nx+2P)`` with the slots' ``(capacity, D)`` beside it
(:class:`SlotHistory`), and the slots' values are written back to the lattice's places
(:meth:`SlotHistory.merged`) when the host reads the bonds or rebuilds the slots. A bond between
two PD nodes sits in both slots; both update it from the same stretch and the same history, so
the two copies stay equal.

Per node the bond forces are summed in the order of the whole-lattice loop
(:meth:`~jaxpd.pd.PDForce.padded_forces`: offset by offset, the bond stored at the node added
and the one stored at the partner subtracted), with the stretch computed at the storage node
from the same operands (docs/adaptive.md).
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxpd.checks import require

#: The fewest slots a pass evaluates; the passes grow from it by ``PASS_GROWTH`` up to the capacity.
SMALLEST_PASS = 512
#: Each pass size over the one before: every size is one more branch of the stepping program to
#: compile (docs/adaptive.md: 4 gives 512, 2,048, 6,272 for the default capacity, 0.7 s less compile
#: than doubling's five sizes, for passes up to four times the slots they fill).
PASS_GROWTH = 4


def pass_sizes(capacity: int) -> tuple[int, ...]:
    """The slot counts a pass may evaluate, ``SMALLEST_PASS`` times powers of ``PASS_GROWTH`` up
    to ``capacity`` (its last)."""
    sizes = [min(SMALLEST_PASS, capacity)]
    while sizes[-1] < capacity:
        sizes.append(min(PASS_GROWTH * sizes[-1], capacity))
    return tuple(sizes)


def directions(offsets) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(n, di, dj)`` ``(2 n_off,)``: per direction its half-family offset and the lattice step
    to the partner (``+offset`` for even directions, ``-offset`` for odd ones)."""
    off = np.asarray(offsets, int).reshape(-1, 2)
    sign = np.tile([1, -1], len(off))
    n = np.repeat(np.arange(len(off)), 2)
    return n, off[n, 0] * sign, off[n, 1] * sign


class SlotHistory(eqx.Module):
    """The bond history of an adaptive model: ``lattice`` ``(n_off, ny+2P, nx+2P)`` (every bond, as
    in pure PD; stale at the slots' bonds while they step), ``slots`` ``(capacity, D)`` (the PD
    nodes' bonds, current) and ``stores`` ``(capacity, D)`` int32, the slots' places in the
    flattened lattice history (:func:`build_slots`'s; past its end on padded slots), so the
    history can be read whichever model holds it."""

    lattice: jnp.ndarray
    slots: jnp.ndarray
    stores: jnp.ndarray

    @staticmethod
    def of(lattice: jnp.ndarray, stores: jnp.ndarray, broken) -> "SlotHistory":
        """The slots ``stores`` read from a ``lattice`` history (``broken`` on padded slots)."""
        flat = jnp.reshape(lattice, -1)
        return SlotHistory(lattice, jnp.where(stores < flat.size, flat.at[stores].get(mode="clip"), broken), stores)

    def merged(self) -> jnp.ndarray:
        """The lattice history with the slots' values in their places (padded slots dropped; a bond
        in two slots has one value in both, :func:`slot_forces`)."""
        flat = jnp.reshape(self.lattice, -1).at[self.stores].set(self.slots, mode="drop")
        return flat.reshape(self.lattice.shape)

    def moved(self, stores: jnp.ndarray, broken) -> "SlotHistory":
        """The history merged and read out at other slots ``stores`` (``broken`` on padded ones):
        the history after a switch, and (with ``broken`` 0) its tangent's."""
        return SlotHistory.of(self.merged(), stores, broken)


def build_slots(pd: np.ndarray, family: np.ndarray, breakable: np.ndarray, offsets, halo: int, capacity: int):
    """The slots of the PD nodes ``pd`` ``(ny, nx)`` bool, in lattice order, as host arrays:

    - ``nodes`` ``(capacity,)`` int32: node ids ``j nx + i``, ``ny nx`` on padded slots;
    - ``partners`` ``(capacity, D)`` int32: per direction the partner's node id (0 where it is
      off the lattice: such a bond is not in the family);
    - ``stores`` ``(capacity, D)`` int32: the bond's index in the lattice history flattened from
      ``(n_off, ny+2P, nx+2P)`` (``n_off (ny+2P) (nx+2P)``, past the end, on padded slots);
    - ``breakable`` ``(capacity, D)`` bool: the bond is in the lattice's ``family`` and may break
      (its ``breakable``, both ``(n_off, ny+2P, nx+2P)``);
    - the index of the smallest of :func:`pass_sizes` that holds the nodes.

    A bond outside the family needs no flag: its history holds the broken value for good (the
    lattice history starts broken there and nothing updates it), so its weight is 0. ValueError
    naming the option to raise when the region holds more than ``capacity`` nodes."""
    ny, nx = pd.shape
    nodes = np.flatnonzero(pd)
    require(len(nodes) <= capacity, f"the PD region holds {len(nodes)} nodes, the adaptive model has room for "
            f"{capacity}: raise pd_capacity")
    n, di, dj = directions(offsets)
    plus = (np.arange(len(n)) % 2) == 0
    rows, cols = (a[:, None] for a in np.divmod(nodes, nx))
    rj, cj = rows + dj, cols + di  # (N, D)
    sr, sc = np.where(plus, rows, rj), np.where(plus, cols, cj)  # the storage node
    ex = nx + 2 * halo
    store = n * ((ny + 2 * halo) * ex) + (sr + halo) * ex + (sc + halo)
    out_nodes = np.full(capacity, ny * nx, np.int32)
    partners = np.zeros((capacity, len(n)), np.int32)
    stores = np.full((capacity, len(n)), family.size, np.int32)
    can_break = np.zeros((capacity, len(n)), bool)
    out_nodes[:len(nodes)] = nodes
    partners[:len(nodes)] = np.where((rj >= 0) & (rj < ny) & (cj >= 0) & (cj < nx), rj * nx + cj, 0)
    stores[:len(nodes)] = store
    can_break[:len(nodes)] = family.reshape(-1)[store] & breakable.reshape(-1)[store]
    return out_nodes, partners, stores, can_break, int(np.searchsorted(pass_sizes(capacity), len(nodes)))


def slot_forces(force, u: jnp.ndarray, history: jnp.ndarray, slots, size, update: bool):
    """``(forces (2, ny, nx) (N), history)``: the bond forces on the slots' nodes (zero elsewhere) at
    displacement ``u`` ``(2, ny, nx)`` (m), and the slots' ``history`` ``(capacity, D)`` with their
    bonds broken first (``update``) or as it was.

    ``force``: the whole lattice's :class:`~jaxpd.pd.PDForce` (offsets, stiffness, rule, s_c);
    ``slots``: :func:`build_slots`'s ``(nodes, partners, breakable)``, ``size`` its pass (may be
    traced; a Python int compiles that pass alone). One pass evaluates the first
    ``pass_sizes(capacity)[size]`` slots, as one branch of a ``lax.switch`` over the sizes: the
    program does not depend on how many are filled, and each branch cuts its slots at a static
    size (a slice at a traced index, fused into the arithmetic, is several times slower on the
    CPU). The arrays are slot-major, so a pass's slots and its
    update of the history are contiguous prefixes."""
    b = force.bonds
    n, _, _ = directions(b.offsets)
    plus = (np.arange(len(n)) % 2) == 0
    unit, length, stiffness = b.unit[n], b.length[n], b.stiffness[n]  # (D, 2), (D,), (D,)
    nodes, partners, breakable = slots

    def evaluate(count: int):
        def run(u_flat, history):
            own, partner = nodes[:count], partners[:count]  # (count,), (count, D)
            rel = []
            for c in range(2):  # per component: gathers of contiguous rows
                u_i = u_flat[c].at[own].get(mode="clip")[:, None]  # (count, 1)
                u_j = u_flat[c].at[partner].get(mode="clip")  # (count, D)
                rel.append(jnp.where(plus, u_j - u_i, u_i - u_j))  # partner minus storage node
            s = (unit[:, 0] * rel[0] + unit[:, 1] * rel[1]) / length  # the stretch at the storage node
            h = history[:count]
            if update:
                h = force.rule.update(h, s, force.s_c, breakable[:count])
            f = stiffness * s * force.rule.weight(h, force.s_c, u.dtype)  # (count, D)
            acc = [jnp.zeros((count,), u.dtype)] * 2
            for d in range(len(n)):  # the whole lattice's order: + bond stored here, - bond stored at the partner
                for c in range(2):
                    term = f[:, d] * unit[d, c]
                    acc[c] = acc[c] + term if plus[d] else acc[c] - term
            total = jnp.zeros_like(u_flat).at[:, own].add(jnp.stack(acc), mode="drop")
            return total, (history.at[:count].set(h) if update else history)
        return run

    sizes = pass_sizes(nodes.shape[0])
    if isinstance(size, int):
        total, history = evaluate(sizes[size])(u.reshape(2, -1), history)
    else:
        total, history = jax.lax.switch(size, [evaluate(count) for count in sizes], u.reshape(2, -1), history)
    return total.reshape(u.shape), history
