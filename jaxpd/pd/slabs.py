"""The PD force of one window split into column slabs over a 1-D device mesh (spatial sharding).

Device ``d`` of ``n`` owns the lattice columns ``[d w, (d + 1) w)`` of the window, ``w`` =
ceil(nx / n) (the last slab is padded with columns that have no bonds). It keeps the bonds of
its extended columns ``[d w, d w + w + 2P)`` of the extended grid (:mod:`jaxpd.pd.bonds`), so
the ``2P`` extended columns next to a cut are held, and updated, by both of its devices. Each
step a device receives ``2P`` displacement columns from each neighbour (two ``ppermute``s) and
then runs the one-device bond loop on its slab: every node's force is summed over the same
offsets in the same order as on one device, so the results are bitwise those of one device
(docs/scaling.md).

Slab arrays are stacked on a leading device axis, ``(n, ...)``, and sharded along it.
"""

from __future__ import annotations

import functools
from functools import partial

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from jaxpd.arrays import put
from jaxpd.checks import require, require_shape
from jaxpd.column_slabs import AXIS, ColumnSlabs, slab_width, to_slabs
from jaxpd.materials import Material
from jaxpd.pd.bonds import BondFamily
from jaxpd.pd.breaking import BreakingRule
from jaxpd.pd.force import PDForce


def to_columns(grid: np.ndarray, width: int, n_devices: int) -> np.ndarray:
    """``(..., nx)`` node array → ``(n, ..., width)`` slabs, zero in the padding columns (host)."""
    grid = np.asarray(grid)
    grid = np.pad(grid, [(0, 0)] * (grid.ndim - 1) + [(0, n_devices * width - grid.shape[-1])])
    return np.stack(np.split(grid, n_devices, axis=-1))


def join_columns(slabs: jnp.ndarray, nx: int) -> jnp.ndarray:
    """Inverse of :func:`to_columns`: ``(n, ..., w)`` slabs side by side, cut to ``(..., nx)``."""
    return jnp.moveaxis(slabs, 0, -2).reshape(slabs.shape[1:-1] + (-1,))[..., :nx]


def from_slabs(slabs: jnp.ndarray, halo: int, nx: int, fill=0) -> jnp.ndarray:
    """Inverse of :func:`to_slabs`: each slab's own columns, in order, with the grid's halo
    columns (which hold no bond) set to ``fill``."""
    joined = join_columns(slabs[..., halo : slabs.shape[-1] - halo], nx)
    return jnp.pad(joined, [(0, 0)] * (joined.ndim - 1) + [(halo, halo)], constant_values=fill)


@functools.cache
def _joiner(mesh: Mesh, halo: int, nx: int, fill=0):
    """:func:`from_slabs` compiled once per layout, its output replicated on ``mesh`` (readable on
    every process)."""
    return jax.jit(partial(from_slabs, halo=halo, nx=nx, fill=fill), out_shardings=NamedSharding(mesh, P()))


class SlabbedPDForce(ColumnSlabs):
    """A :class:`~jaxpd.pd.PDForce` split into column slabs over ``mesh`` (same methods, same
    results to the bit; the bond history is ``(n, n_off, ny+2P, w+2P)``, see the module).

    **Fields**

    - ``local``: the force of every slab, stacked: ``bonds.family`` and ``bonds.breakable``
      ``(n, n_off, ny+2P, w+2P)``, ``rows`` ``(n, ny, w)``; the per-offset arrays, s_c and the
      horizon are the window's.
    - ``mesh``, ``nx``: as :class:`~jaxpd.column_slabs.ColumnSlabs`.
    """

    local: PDForce

    @property
    def width(self) -> int:
        return self.local.rows.shape[-1]

    @property
    def s_c(self) -> jnp.ndarray:
        return self.local.s_c

    @property
    def horizon(self) -> jnp.ndarray:
        return self.local.horizon

    @property
    def rule(self) -> BreakingRule:
        return self.local.rule

    @property
    def rows(self) -> jnp.ndarray:
        """``(ny, nx)`` PD rows of the window (as :attr:`PDForce.rows`)."""
        return _joiner(self.mesh, 0, self.nx)(self.local.rows)  # rows have no halo columns

    @property
    def bonds(self) -> BondFamily:
        """The window's :class:`~jaxpd.pd.BondFamily` on the whole extended grid (a host-side view)."""
        b = self.local.bonds
        join = _joiner(self.mesh, b.halo, self.nx)
        return eqx.tree_at(lambda f: (f.family, f.breakable), b, (join(b.family), join(b.breakable)))

    def _split(self):
        return eqx.partition(self.local, _slab_fields(self.local))

    def _map(self, body, out_specs, *fields):
        """``body(slab_force, *blocks)`` on every device: ``fields`` are the window's node fields
        ``(..., nx)`` (split in columns) and bond histories ``(n, ...)`` (split on axis 0)."""
        slabbed, shared = self._split()

        def local(slabbed, shared, *blocks):
            force = eqx.combine(jax.tree.map(lambda a: a[0], slabbed), shared)
            return body(force, *blocks)

        specs = [P(*([None] * (a.ndim - 1)), AXIS) if kind == "nodes" else P(AXIS) for kind, a in fields]
        return jax.shard_map(local, mesh=self.mesh, in_specs=(P(AXIS), P(), *specs), out_specs=out_specs)(
            slabbed, shared, *[a for _, a in fields])

    def _nodes(self, u: jnp.ndarray):
        wide = self.n_devices * self.width
        return "nodes", jnp.pad(u, [(0, 0)] * (u.ndim - 1) + [(0, wide - u.shape[-1])])

    def _padded(self, u_block: jnp.ndarray, bonds: BondFamily) -> jnp.ndarray:
        """A slab's ``(C, ny, w)`` node field (the displacement: C = 2) with 2P columns of each
        neighbour (zeros past the plate's edges) and the 2P rows of :meth:`BondFamily.pad`:
        ``(C, ny + 4P, w + 4P)``."""
        q = 2 * bonds.halo
        up = self.with_neighbours(u_block, q)
        return jnp.pad(up, ((0, 0), (q, q), (0, 0)), mode="wrap" if bonds.periodic_y else "constant")

    def _owned(self, bonds: BondFamily, dtype) -> jnp.ndarray:
        """``(w + 2P,)`` 1 on a slab's own extended columns, 0 on its neighbours'."""
        p = bonds.halo
        return jnp.zeros(bonds.family.shape[-1], dtype).at[p : p + self.width].set(1)

    @eqx.filter_jit  # one compile per layout also when called outside a jitted loop
    def __call__(self, u: jnp.ndarray, history: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
        """As :meth:`PDForce.__call__`: ``(force (2, ny, nx) (N), new_history)``."""
        def body(force, u_block, h):
            f, h = force.padded_forces(self._padded(u_block, force.bonds), h[0], update=True)
            return f, h[None]

        f, h = self._map(body, (P(None, None, AXIS), P(AXIS)), self._nodes(u), ("bonds", history))
        return f[..., : self.nx], h

    @eqx.filter_jit  # one compile per layout also when called outside a jitted loop
    def frozen(self, u: jnp.ndarray, history: jnp.ndarray) -> jnp.ndarray:
        """As :meth:`PDForce.frozen`: −K u (N) with the bonds of ``history`` held fixed."""
        def body(force, u_block, h):
            return force.padded_forces(self._padded(u_block, force.bonds), h[0], update=False)[0]

        return self._map(body, P(None, None, AXIS), self._nodes(u), ("bonds", history))[..., : self.nx]

    @eqx.filter_jit  # one compile per layout also when called outside a jitted loop
    def energy(self, u: jnp.ndarray, history: jnp.ndarray, nodes: jnp.ndarray | None = None) -> jnp.ndarray:
        """As :meth:`PDForce.energy` (J), ``nodes`` too; each bond counted once, at its owner's slab."""
        def body(force, u_block, h, *node_block):
            owned = self._owned(force.bonds, u_block.dtype)
            ends = self._padded(node_block[0], force.bonds) if node_block else None
            return jax.lax.psum(force.padded_energy(self._padded(u_block, force.bonds), h[0], owned, ends), AXIS)

        if nodes is not None:
            require_shape("nodes", nodes, u.shape[1:])
            nodes = jnp.asarray(nodes, u.dtype)[None]
        fields = [self._nodes(u), ("bonds", history)] + ([] if nodes is None else [self._nodes(nodes)])
        return self._map(body, P(), *fields)

    @eqx.filter_jit  # one compile per layout also when called outside a jitted loop
    def damage(self, history: jnp.ndarray) -> jnp.ndarray:
        """As :meth:`PDForce.damage`: φ per node ``(ny, nx)``."""
        return self._map(lambda force, h: force.damage(h[0]), P(None, AXIS), ("bonds", history))[:, : self.nx]

    @eqx.filter_jit  # one compile per layout also when called outside a jitted loop
    def n_broken(self, history: jnp.ndarray) -> jnp.ndarray:
        """As :meth:`PDForce.n_broken`: broken family bonds, each counted once."""
        def body(force, h):
            broken = (force.bonds.family - force.weights(h[0])) * self._owned(force.bonds, force.bonds.stiffness.dtype)
            return jax.lax.psum(jnp.sum(broken), AXIS)

        return self._map(body, P(), ("bonds", history))

    def weights(self, history: jnp.ndarray) -> jnp.ndarray:
        """Bond weights μ ``(n_off, ny+2P, nx+2P)`` on the whole extended grid (as :meth:`PDForce.weights`)."""
        b = self.local.bonds
        return _joiner(self.mesh, b.halo, self.nx)(self.local.rule.weight(history, self.s_c, b.stiffness.dtype)
                                                  * b.family)

    def with_parameters(self, material: Material, *, E=None, s_c=None, G_c=None) -> tuple["SlabbedPDForce", Material]:
        """As :meth:`PDForce.with_parameters`."""
        local, material = self.local.with_parameters(material, E=E, s_c=s_c, G_c=G_c)
        return eqx.tree_at(lambda f: f.local, self, local), material

    def with_rule(self, rule: BreakingRule, history) -> tuple["SlabbedPDForce", jnp.ndarray]:
        """As :meth:`PDForce.with_rule`; the new history in slabs."""
        intact = np.asarray(self.weights(history)) > 0.5
        start = rule.initial(intact, self.local.bonds.stiffness.dtype)
        return eqx.tree_at(lambda f: f.local.rule, self, rule), self.history_slabs(start)

    def history_slabs(self, history) -> jax.Array:
        """A whole-grid history ``(n_off, ny+2P, nx+2P)`` as this force's slabs, placed."""
        slabs = to_slabs(history, self.local.bonds.halo, self.width, self.n_devices, self._no_bond())
        return put(slabs, NamedSharding(self.mesh, P(AXIS)))

    def whole_history(self, history: jnp.ndarray) -> jax.Array:
        """The slabbed ``history`` as one whole-grid history ``(n_off, ny+2P, nx+2P)`` (replicated)."""
        return _joiner(self.mesh, self.local.bonds.halo, self.nx, self._no_bond())(history)

    def _no_bond(self):
        """The history value of a slot without a bond (the rule's broken bond), a host scalar."""
        return np.asarray(self.rule.initial(np.zeros((), bool), self.local.bonds.stiffness.dtype)).item()


def _slab_fields(force: PDForce):
    """The filter of ``force``'s leaves held in slabs (bond masks and rows), for ``eqx.partition``."""
    mask = jax.tree.map(lambda _: False, force)
    return eqx.tree_at(lambda f: (f.bonds.family, f.bonds.breakable, f.rows), mask, (True, True, True))


def slab_force(force: PDForce, history, mesh: Mesh) -> tuple[SlabbedPDForce, jax.Array]:
    """``(slabbed force, slabbed history)`` of ``force`` and its ``history`` over ``mesh``.

    ValueError when a slab would be narrower than 2P columns (too many devices for the window).
    """
    n = mesh.shape[AXIS]
    b = force.bonds
    nx = force.rows.shape[-1]
    width = slab_width(nx, n)
    require(width >= 2 * b.halo, f"devices must be at most {nx // (2 * b.halo)} for a PD window of {nx} columns "
            f"and halo {b.halo} (a slab needs at least {2 * b.halo} columns), got {n}")
    split, whole = NamedSharding(mesh, P(AXIS)), NamedSharding(mesh, P())
    local = eqx.tree_at(lambda f: (f.bonds.family, f.bonds.breakable, f.rows), force,
                        (to_slabs(b.family, b.halo, width, n), to_slabs(b.breakable, b.halo, width, n),
                         to_columns(force.rows, width, n)))
    local = jax.tree.map(lambda a, in_slabs: put(a, split if in_slabs else whole), local, _slab_fields(local))
    slabbed = SlabbedPDForce(local=local, mesh=mesh, nx=nx)
    return slabbed, slabbed.history_slabs(history)
