"""The stiffness action of an XFE window split into column slabs over a 1-D device mesh.

Device ``d`` of ``n`` owns the window's node columns ``[d w, (d + 1) w)``, ``w`` = ceil(nx / n)
(the last slab is padded with columns that have no element). It holds the standard elements and
the enriched elements that touch its columns (those between two slabs on both) in their
one-device order, with corner node ids local to its block of ``w + 2`` columns (its own and one
of each neighbour, received by two ``ppermute``s each step). Every owned node's force is summed
over the same elements in the same order as on one device, and each enriched row is taken from
the device that owns its node (a ``psum`` with zeros from the others), so the results are bitwise
those of one device (docs/scaling.md). This is the XFE counterpart of :mod:`jaxpd.pd.slabs`.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from jaxpd.arrays import put
from jaxpd.column_slabs import AXIS, ColumnSlabs, slab_width, to_slabs
from jaxpd.xfem.enrichment import EnrichedBlock, Enrichment, stiffness_action


class SlabbedXFE(ColumnSlabs):
    """K d of one XFE window's elements, split into column slabs over ``mesh`` (final).

    **Fields** (``n`` devices, slabs stacked on a leading device axis and split along it)

    - ``element_stiffness``: ``(8, 8)`` standard Q4 stiffness (N/m), replicated.
    - ``local``: each slab's :class:`~jaxpd.xfem.enrichment.Enrichment` on its block of ``w + 2``
      columns: ``standard_mask`` ``(n, ny - 1, w + 1)``, the blocks' ``nodes`` (local ids; padded
      elements hold ``ny (w + 2)``), ``rows``, ``stiffness`` and ``mass_fraction`` ``(n, c, ...)``
      (``c`` the most elements of a slab); ``dof_node``/``dof_kind`` replicated.
    - ``row_active``: ``(n, ny, w + 2)``, 1 on nodes whose standard rows are kept.
    - ``owned``: ``(n, capacity)``, 1 on the enriched rows whose node the slab owns.
    - ``mesh``, ``nx``: as :class:`~jaxpd.column_slabs.ColumnSlabs` (``nx``: the XFE window's columns).
    """

    element_stiffness: jnp.ndarray
    local: Enrichment
    row_active: jnp.ndarray
    owned: jnp.ndarray

    @property
    def width(self) -> int:
        return self.row_active.shape[-1] - 2

    def __call__(self, u: jnp.ndarray, a: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
        """As :func:`~jaxpd.xfem.enrichment.stiffness_action` on the window: ``u`` ``(2, ny, nx)``
        and enriched dofs ``a`` ``(capacity, 2)`` (m) → ``(K u (2, ny, nx), K a (capacity, 2))`` (N)."""
        split, whole = P(AXIS), P()
        slabbed, shared = eqx.partition(self.local, _in_slabs(self.local))

        def local(slabbed, shared, k_e, row_active, owned, u_slab, a):
            enrichment = eqx.combine(jax.tree.map(lambda leaf: leaf[0], slabbed), shared)
            f_u, f_a = stiffness_action(self.with_neighbours(u_slab, 1), a, k_e, enrichment, row_active[0])
            return f_u[..., 1:-1], jax.lax.psum(f_a * owned[0][:, None], AXIS)

        wide = self.n_devices * self.width
        u = jnp.pad(u, ((0, 0), (0, 0), (0, wide - u.shape[-1])))
        f_u, f_a = jax.shard_map(
            local, mesh=self.mesh, in_specs=(split, whole, whole, split, split, P(None, None, AXIS), whole),
            out_specs=(P(None, None, AXIS), whole),
        )(slabbed, shared, self.element_stiffness.astype(u.dtype), self.row_active, self.owned, u, a)
        return f_u[..., : self.nx], f_a

    def scaled(self, ratio) -> "SlabbedXFE":
        """Every element stiffness (standard and enriched) times ``ratio`` (as the model's own)."""
        return eqx.tree_at(lambda s: (s.element_stiffness, s.local.heaviside.stiffness, s.local.tip.stiffness), self,
                           (self.element_stiffness * ratio, self.local.heaviside.stiffness * ratio,
                            self.local.tip.stiffness * ratio))


def _slab_block(block: EnrichedBlock, ny: int, nx: int, width: int, n_devices: int, capacity: int) -> EnrichedBlock:
    """``block`` (window node ids) as ``n_devices`` stacked slab blocks: each slab's elements in
    their one-device order, corner ids local to its ``width + 2`` columns, padded to the most
    elements of a slab (padded rows hold ``capacity``, the enriched table's size)."""
    nodes = np.asarray(block.nodes)
    real = nodes[:, 0] < ny * nx
    column = np.where(real, nodes[:, 0] % nx, -2)  # an element's first corner column
    picks = [np.flatnonzero(real & (column >= d * width - 1) & (column <= (d + 1) * width - 1))
             for d in range(n_devices)]
    size = max(len(pick) for pick in picks)
    fills = dict(nodes=ny * (width + 2), rows=capacity, stiffness=0, mass_fraction=0)  # out of range: read 0, dropped
    parts = {name: [] for name in fills}
    for d, pick in enumerate(picks):
        local = (nodes[pick] // nx) * (width + 2) + nodes[pick] % nx - (d * width - 1)
        for name, fill in fills.items():
            values = local if name == "nodes" else np.asarray(getattr(block, name))[pick]
            padded = np.full((size,) + values.shape[1:], fill, values.dtype)
            padded[: len(pick)] = values
            parts[name].append(padded)
    return EnrichedBlock(**{name: np.stack(arrays) for name, arrays in parts.items()})


def _in_slabs(local: Enrichment):
    """The filter of ``local``'s leaves held in slabs (the element blocks and the standard mask)."""
    return eqx.tree_at(lambda e: (e.heaviside, e.tip, e.standard_mask), jax.tree.map(lambda _: False, local),
                       (jax.tree.map(lambda _: True, local.heaviside), jax.tree.map(lambda _: True, local.tip), True))


def slab_xfe(element_stiffness, enrichment: Enrichment, row_active, mesh: Mesh) -> SlabbedXFE:
    """The :class:`SlabbedXFE` of an XFE window's ``element_stiffness`` ``(8, 8)``, ``enrichment``
    and ``row_active`` ``(ny, nx)`` over ``mesh`` (host build, placed on the mesh)."""
    n = mesh.shape[AXIS]
    ny, nx = enrichment.shape
    width = slab_width(nx, n)
    one_each_side = ((0, 0), (1, 1))  # a block holds one column of each neighbour
    row_slabs = to_slabs(np.pad(np.asarray(row_active), one_each_side), 1, width, n)
    # the w + 1 elements between a block's w + 2 node columns
    standard = to_slabs(np.pad(np.asarray(enrichment.standard_mask), one_each_side), 1, width, n)[..., : width + 1]
    dof_node = np.asarray(enrichment.dof_node)
    owner = np.where(dof_node < ny * nx, dof_node % nx // width, -1)
    owned = (owner[None] == np.arange(n)[:, None]).astype(np.asarray(row_active).dtype)
    capacity = enrichment.capacity
    local = Enrichment(heaviside=_slab_block(enrichment.heaviside, ny, nx, width, n, capacity),
                       tip=_slab_block(enrichment.tip, ny, nx, width, n, capacity), dof_node=dof_node,
                       dof_kind=np.asarray(enrichment.dof_kind), standard_mask=standard,
                       overflow=np.asarray(enrichment.overflow), shape=(ny, width + 2))
    split, whole = NamedSharding(mesh, P(AXIS)), NamedSharding(mesh, P())
    local = jax.tree.map(lambda leaf, s: put(leaf, split if s else whole), local, _in_slabs(local))
    return SlabbedXFE(element_stiffness=put(element_stiffness, whole), local=local,
                      row_active=put(row_slabs, split), owned=put(owned, split), mesh=mesh, nx=nx)
