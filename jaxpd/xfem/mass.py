"""Lumped XFE masses (kg): m_e/4 per corner for standard dofs, paper Eq. 21 for enriched dofs."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxpd.materials import Material
from jaxpd.xfem.element import scatter_corners
from jaxpd.xfem.enrichment import Enrichment


def lumped_mass(material: Material, dx, enrichment: Enrichment, row_active=None) -> tuple[jnp.ndarray, jnp.ndarray]:
    """Diagonal lumped masses of the XFE region.

    Standard dofs get m_e/4 per element corner, m_e = ρ Δx² h; enriched dof rows get
    (m_e/4) (1/A) ∫ ψ² dA summed over the node's enriched elements (Menouillard et al. 2006), i.e.
    (m_e/4) · 4 A_opp/A for the shifted ±1 Heaviside, m_e/2 when the crack halves the element.

    **Arguments**

    - ``dx``: lattice spacing (m); ``enrichment``: from :func:`~jaxpd.xfem.enrichment.build_enrichment`.
    - ``row_active``: optional (ny, nx) bool; standard masses of nodes where it is False are zeroed
      (PD nodes of coupling elements, paper Eqs. 35–37); enriched masses are kept.

    **Returns** ``(m_u, m_a)``: (ny, nx) per node (both components) and (capacity,) per enriched row (kg).
    """
    ny, nx = enrichment.shape
    quarter = material.rho * jnp.asarray(dx) ** 2 * material.thickness / 4
    mask = enrichment.standard_mask.astype(quarter.dtype)
    m_u = scatter_corners(jnp.broadcast_to(mask, (4, 1, ny - 1, nx - 1)))[0]
    m_a = jnp.zeros(enrichment.capacity, quarter.dtype)
    for block in enrichment.blocks:
        frac = block.mass_fraction[:, ::2].astype(quarter.dtype)  # x and y dofs share the mass
        m_u = m_u + jax.ops.segment_sum(frac[:, :4].ravel(), block.nodes.ravel(), ny * nx).reshape(ny, nx)
        m_a = m_a + jax.ops.segment_sum(frac[:, 4:].ravel(), block.rows.ravel(), enrichment.capacity)
    if row_active is not None:
        m_u = m_u * row_active.astype(quarter.dtype)
    return quarter * m_u, quarter * m_a


def inverse_mass(mass: jnp.ndarray) -> jnp.ndarray:
    """1/m where m > 0, else 0 (massless dofs, e.g. padded rows, stay at rest)."""
    positive = mass > 0
    return jnp.where(positive, 1 / jnp.where(positive, mass, 1), 0)
