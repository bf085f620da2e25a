"""Padded enriched-element blocks (host build) and their internal force (jax).

Degrees of freedom of the XFE part:

- ``u`` (2, ny, nx) (m): standard dofs on the lattice (a node's displacement, since ψ_a(x_a) = 0);
- ``a`` (capacity, 2) (m): the enriched-dof table, one row per Heaviside node and four rows per
  tip-enriched node (one per branch function); ``Enrichment.dof_node`` / ``dof_kind`` say which.
  Padded rows (``dof_node == n_nodes``) stay zero.

Enriched elements carry their full element stiffness (standard + enriched) and are removed from
``Enrichment.standard_mask``, the mask to pass to :func:`~jaxpd.xfem.element.standard_force`.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxpd.materials import Material
from jaxpd.xfem.basis import HEAVISIDE_WIDTH, TIP_WIDTH, element_basis, element_nodes, element_rule
from jaxpd.xfem.cut import EnrichmentLayout
from jaxpd.xfem.element import constitutive_matrix, standard_force, strain_operator


class EnrichedBlock(eqx.Module):
    """``n_e`` padded enriched elements with ``M`` enriched functions each (element width W = 2 (4 + M)).

    - ``nodes`` (n_e, 4) int32: corner node ids ``j * nx + i``; padded elements hold ``n_nodes``.
    - ``rows`` (n_e, M) int32: enriched-dof rows of the element's enriched functions; inactive or padded
      entries hold the table capacity (out of range: gathers read 0, scatters drop them).
    - ``stiffness`` (n_e, W, W) (N/m), dof order ``2 s + c`` (see :mod:`jaxpd.xfem.basis`).
    - ``mass_fraction`` (n_e, W): 1 for standard dofs, (1/A) ∫ ψ² dA for enriched ones (paper Eq. 21).
    """

    nodes: jnp.ndarray
    rows: jnp.ndarray
    stiffness: jnp.ndarray
    mass_fraction: jnp.ndarray


class Enrichment(eqx.Module):
    """Enriched discretisation of one XFE region.

    - ``heaviside``: block of elements with Heaviside functions only (M = 4, W = 16).
    - ``tip``: block of elements touching tip-enriched nodes (M = 20, W = 48).
    - ``dof_node`` (capacity,) int32: node of each enriched-dof row (``n_nodes`` when padded);
      ``dof_kind`` (capacity,) int32: 0 Heaviside, k = 1..4 branch function, -1 padded.
    - ``standard_mask`` (ny - 1, nx - 1) bool: region elements handled by the standard stencil.
    - ``overflow`` () bool: a table or block was too small and entries were dropped (reallocate).
    """

    heaviside: EnrichedBlock
    tip: EnrichedBlock
    dof_node: jnp.ndarray
    dof_kind: jnp.ndarray
    standard_mask: jnp.ndarray
    overflow: jnp.ndarray
    shape: tuple[int, int] = eqx.field(static=True)

    @property
    def capacity(self) -> int:
        return self.dof_node.shape[0]

    @property
    def blocks(self) -> tuple[EnrichedBlock, EnrichedBlock]:
        return (self.heaviside, self.tip)


class ElementCache:
    """Heaviside elements' stiffness and mass kept between builds (host, float64): by element
    (j, i), the ends of its crack piece and which corners are enriched, so a rebuild of a layout
    that changed little integrates only its new elements (:func:`build_enrichment`)."""

    def __init__(self):
        self._position: dict = {}
        self._stiffness = np.zeros((0, 2 * (4 + HEAVISIDE_WIDTH), 2 * (4 + HEAVISIDE_WIDTH)))
        self._mass = np.zeros((0, 2 * (4 + HEAVISIDE_WIDTH)))

    def __len__(self) -> int:
        return len(self._position)

    def positions(self, keys: list) -> np.ndarray:
        """``(len(keys),)`` int: where each key's element is held, -1 if it is not."""
        return np.fromiter((self._position.get(key, -1) for key in keys), int, len(keys))

    def add(self, key, stiffness: np.ndarray, mass: np.ndarray) -> None:
        """Hold one element's ``stiffness`` (W, W) (N/m) and ``mass`` fractions (W,)."""
        n = len(self._position)
        if n == len(self._stiffness):  # grow by doubling: one copy per doubling, not per element
            grow = max(64, n)
            self._stiffness = np.concatenate([self._stiffness, np.zeros((grow,) + self._stiffness.shape[1:])])
            self._mass = np.concatenate([self._mass, np.zeros((grow,) + self._mass.shape[1:])])
        self._stiffness[n], self._mass[n] = stiffness, mass
        self._position[key] = n

    def take(self, positions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The stiffness ``(n, W, W)`` and mass fractions ``(n, W)`` held at ``positions``."""
        return self._stiffness[positions], self._mass[positions]


def _heaviside_keys(layout, index: np.ndarray):
    """``(keys, nodes (n, 4), rows (n, 4))`` of the Heaviside elements ``layout.elements[index]``:
    what each one's stiffness and mass depend on (its place, its crack piece's ends and which
    corners are enriched: an :class:`ElementCache` key), its corner nodes and its enriched rows
    (-1 inactive)."""
    elements = layout.elements[index]
    nodes = element_nodes(layout, elements[:, 0], elements[:, 1]).T.reshape(-1, 4)
    cracks = layout.element_crack[index]
    rows = layout.heaviside_rows(index)
    ends = np.array([(*segment.start, *segment.end) for segment in layout.cracks], float).reshape(-1, 4)
    keys = list(zip(elements[:, 0].tolist(), elements[:, 1].tolist(), map(tuple, ends[cracks].tolist()),
                    map(tuple, (rows >= 0).tolist())))
    return keys, nodes, rows


def _block(layout, index, width, capacity, rows_capacity, D, thickness, order, dtype, cache=None) -> EnrichedBlock:
    """The block of the elements ``layout.elements[index]`` (the first ``capacity``), arrays in
    ``dtype`` (host); with a ``cache``, only the elements it does not hold are integrated."""
    W = 2 * (4 + width)
    index = np.asarray(index, int)[:capacity]
    nodes = np.full((capacity, 4), layout.lattice.n_nodes, np.int32)
    stiffness = np.zeros((capacity, W, W), dtype)  # float64 values cast on assignment, as astype would
    mass = np.zeros((capacity, W), dtype)
    element_rows = np.full((capacity, width), -1)
    area = layout.lattice.dx**2
    if cache is None:
        new, keys = range(len(index)), None
    else:
        keys, known_nodes, known_rows = _heaviside_keys(layout, index)
        held = cache.positions(keys)
        hits = np.flatnonzero(held >= 0)
        if len(hits):  # the cached elements in one pass
            stiffness[hits], mass[hits] = cache.take(held[hits])
            element_rows[hits], nodes[hits] = known_rows[hits], known_nodes[hits]
        new = np.flatnonzero(held < 0).tolist()
    for slot in new:
        j, i = layout.elements[index[slot]].tolist()
        points, weights = element_rule(layout, j, i, order)
        basis = element_basis(layout, j, i, points)
        B = strain_operator(basis.grads, xp=np)  # (q, 3, W)
        k = thickness * np.einsum("q,qki,kl,qlj->ij", weights, B, D, B)
        m = np.repeat(np.concatenate([np.ones(4), weights @ basis.psi**2 / area]), 2)
        stiffness[slot], mass[slot] = k, m
        nodes[slot] = basis.nodes
        element_rows[slot] = basis.rows
        if cache is not None:
            cache.add(keys[slot], k, m)
    rows = np.where((element_rows >= 0) & (element_rows < rows_capacity), element_rows, rows_capacity).astype(np.int32)
    return EnrichedBlock(nodes, rows, stiffness, mass)  # host arrays


def build_enrichment(
    layout: EnrichmentLayout,
    material: Material,
    plane_stress: bool = True,
    capacity: int | None = None,
    element_capacity: int | None = None,
    tip_element_capacity: int | None = None,
    heaviside_order: int = 2,
    tip_order: int = 16,
    dtype=None,
    element_cache: ElementCache | None = None,
) -> Enrichment:
    """Element blocks and the enriched-dof table for ``layout`` (see :func:`jaxpd.xfem.cut.classify`).

    **Arguments**

    - ``material``: E, ν and thickness are used (plane stress, or plane strain).
    - ``capacity``: rows of the enriched-dof table; ``element_capacity`` / ``tip_element_capacity``:
      slots of the Heaviside / tip blocks. ``None`` means exactly what ``layout`` needs. Entries that
      do not fit are dropped and ``overflow`` is set (dropped elements stay standard elements).
    - ``heaviside_order``, ``tip_order``: collapsed Gauss order per sub-triangle (2 is exact for a
      straight cut; tip blocks integrate the non-polynomial branch functions).
    - ``dtype``: float dtype of the arrays (default: jax's default float).
    - ``element_cache``: an :class:`ElementCache` kept between calls (host), so a rebuild
      integrates only the Heaviside elements it has not seen.
    """
    lat = layout.lattice
    D = np.asarray(constitutive_matrix(material.E, material.nu, plane_stress, xp=np))
    h = float(np.asarray(material.thickness))
    heav = np.flatnonzero(~layout.element_tip)  # indices into layout.elements
    tips = np.flatnonzero(layout.element_tip)
    cap = layout.n_rows if capacity is None else int(capacity)
    cap_h = len(heav) if element_capacity is None else int(element_capacity)
    cap_t = len(tips) if tip_element_capacity is None else int(tip_element_capacity)
    overflow = layout.n_rows > cap or len(heav) > cap_h or len(tips) > cap_t
    dtype = jax.dtypes.canonicalize_dtype(float if dtype is None else dtype)  # jax's default float
    blocks = [
        _block(layout, index, width, c, cap, D, h, order, dtype, cache)
        for index, width, c, order, cache in (
            (heav, HEAVISIDE_WIDTH, cap_h, heaviside_order, element_cache),
            (tips, TIP_WIDTH, cap_t, tip_order, None),
        )
    ]
    placed = np.zeros_like(layout.element_mask)
    for index, c in ((heav, cap_h), (tips, cap_t)):
        j, i = layout.elements[index[:c]].T
        placed[j, i] = True
    dof_node = np.full(cap, lat.n_nodes, np.int32)
    dof_kind = np.full(cap, -1, np.int32)
    n = min(cap, layout.n_rows)
    dof_node[:n], dof_kind[:n] = layout.dof_node[:n], layout.dof_kind[:n]
    return jax.device_put(Enrichment(  # every array to the device in one transfer
        heaviside=blocks[0],
        tip=blocks[1],
        dof_node=dof_node,
        dof_kind=dof_kind,
        standard_mask=layout.element_mask & ~placed,
        overflow=np.asarray(overflow),
        shape=lat.shape,
    ))


def _element_products(u: jnp.ndarray, a: jnp.ndarray, enrichment: Enrichment):
    """Per non-empty block: ``(block, d, f)``, its elements' dofs ``d`` (m) and forces ``f = K_e d``
    (N), both ``(n_e, W)`` in dof order ``2 s + c``."""
    u_flat = u.reshape(2, -1)
    for block in enrichment.blocks:
        n_e = block.rows.shape[0]
        if n_e == 0:
            continue
        du = jnp.take(u_flat, block.nodes, axis=1, mode="fill", fill_value=0)  # (2, n_e, 4)
        da = jnp.take(a, block.rows, axis=0, mode="fill", fill_value=0)  # (n_e, M, 2)
        d = jnp.concatenate([jnp.moveaxis(du, 0, -1), da], axis=1).reshape(n_e, -1)
        yield block, d, jnp.einsum("eij,ej->ei", block.stiffness.astype(u.dtype), d)


def _element_forces(u: jnp.ndarray, a: jnp.ndarray, enrichment: Enrichment):
    """Per block: corner nodes (n_e, 4) and corner forces (2, n_e, 4); and the enriched-dof forces (capacity, 2)."""
    f_a = jnp.zeros_like(a)
    corner_forces = []
    for block, _, f in _element_products(u, a, enrichment):
        n_e, width = block.rows.shape
        f = f.reshape(n_e, 4 + width, 2)
        corner_forces.append((block.nodes, jnp.moveaxis(f[:, :4], -1, 0)))
        f_a = f_a + jax.ops.segment_sum(f[:, 4:].reshape(-1, 2), block.rows.ravel(), enrichment.capacity)
    return corner_forces, f_a


def _add_to_grid(grid: jnp.ndarray, corner_forces) -> jnp.ndarray:
    flat = grid.reshape(2, -1)
    for nodes, f in corner_forces:
        flat = flat.at[:, nodes].add(f, mode="drop")
    return flat.reshape(grid.shape)


def _rows(force: jnp.ndarray, row_active) -> jnp.ndarray:
    return force if row_active is None else force * row_active.astype(force.dtype)


def enriched_force(u: jnp.ndarray, a: jnp.ndarray, enrichment: Enrichment, row_active=None):
    """Internal force K d (N) of the enriched elements.

    **Arguments**

    - ``u``: standard dofs (2, ny, nx) (m); ``a``: enriched dofs (capacity, 2) (m).
    - ``row_active``: optional (ny, nx) bool; standard rows of nodes where it is False are zeroed
      (PD nodes of the coupling elements, paper Eqs. 32–34); their enriched rows are kept.

    **Returns** ``(f_u, f_a)``: forces on the standard dofs (2, ny, nx) and enriched dofs (capacity, 2).
    """
    corner_forces, f_a = _element_forces(u, a, enrichment)
    return _rows(_add_to_grid(jnp.zeros_like(u), corner_forces), row_active), f_a


def stiffness_action(u: jnp.ndarray, a: jnp.ndarray, k_e: jnp.ndarray, enrichment: Enrichment, row_active=None):
    """K d of the whole XFE region (N), standard stencil elements plus enriched blocks: the
    stiffness action, whose negative is the restoring force (the model contract's ``internal_force``).

    Same arguments and returns as :func:`enriched_force`, with ``k_e`` (8, 8) (N/m) the standard
    element stiffness; the enriched corner forces are scattered straight into the stencil's force.
    """
    corner_forces, f_a = _element_forces(u, a, enrichment)
    grid = _add_to_grid(standard_force(u, k_e, enrichment.standard_mask), corner_forces)
    return _rows(grid, row_active), f_a


def xfe_energy(u: jnp.ndarray, a: jnp.ndarray, k_e: jnp.ndarray, enrichment: Enrichment, row_active=None):
    """Elastic energy (J) of the XFE elements, Σ_e w_e ½ d_eᵀ K_e d_e over the standard stencil
    elements and the enriched blocks (same arguments as :func:`stiffness_action`).

    ``w_e`` is the fraction of the element's four corners where ``row_active`` ``(ny, nx)`` 0/1
    holds (1 when None): each element's energy is split evenly between its corners, and the nodes
    whose standard rows are zeroed (PD nodes, paper Eqs. 32–34) take no share of it. An enriched
    element's energy (its enriched dofs' terms included) is split the same way. With
    ``row_active`` None this is ½ dᵀ K d."""
    rows = jnp.ones(u.shape[1:], u.dtype) if row_active is None else jnp.asarray(row_active).astype(u.dtype)
    weights = ((rows[:-1, :-1] + rows[:-1, 1:]) + (rows[1:, 1:] + rows[1:, :-1])) / 4  # (ny - 1, nx - 1)
    energy = 0.5 * jnp.sum(u * standard_force(u, k_e, enrichment.standard_mask * weights))
    for block, d, f in _element_products(u, a, enrichment):
        w = jnp.take(rows.reshape(-1), block.nodes, mode="fill", fill_value=0).mean(axis=1)  # (n_e,)
        energy = energy + 0.5 * jnp.sum(w * jnp.sum(d * f, axis=1))
    return energy
