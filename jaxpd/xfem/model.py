"""A pure-XFEM plate as a model of the contract (:mod:`jaxpd.model`), and what the models with XFE blocks share.

Dofs are the pair ``(u, a)``: standard nodal displacements ``(2, ny, nx)`` and the enriched-dof
table ``(capacity, 2)`` (m). There are no bonds: damage is zero and the crack is the stationary
enrichment.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxpd.schedule import Schedule
from jaxpd.checks import require, require_dtype_enabled
from jaxpd.geometry import Lattice, Segment
from jaxpd.materials import Material
from jaxpd.model import REGIONS, AbstractModel, scale_loads
from jaxpd.xfem.cut import classify
from jaxpd.xfem.element import q4_stiffness
from jaxpd.xfem.enrichment import Enrichment, build_enrichment, stiffness_action, xfe_energy
from jaxpd.xfem.mass import lumped_mass
from jaxpd.xfem.stability import model_critical_dt


class AbstractLumpedModel(AbstractModel):
    """What the models whose dofs include XFE blocks (lumped masses) share.

    Fields of every such model: ``element_stiffness`` ``(8, 8)`` standard Q4 stiffness (N/m),
    ``enrichment`` (the enriched blocks) and ``critical_dt`` (the stable step, s, a scalar array
    found by power iteration at build time), besides the contract's.
    """

    element_stiffness: eqx.AbstractVar[jnp.ndarray]
    enrichment: eqx.AbstractVar[Enrichment]
    critical_dt: eqx.AbstractVar[jnp.ndarray]

    def overflow(self) -> jnp.ndarray:
        return jnp.asarray(self.enrichment.overflow)

    def stable_dt(self) -> float:
        return float(self.critical_dt)

    def grid_dofs(self, grid):
        """``(grid, 0)``: nodal dofs ``grid`` ``(..., 2, ny, nx)``, enriched dofs 0 ``(..., capacity, 2)``."""
        return grid, jnp.zeros(grid.shape[:-3] + (self.enrichment.capacity, 2), grid.dtype)

    def _stiffness_ratio(self, E) -> jnp.ndarray:
        """E / E_now: the factor of every element stiffness at Young's modulus ``E`` (Pa)."""
        return jnp.asarray(E, self.dtype) / jnp.asarray(self.material.E, self.dtype)

    def _scale_elements(self, E):
        """The model with every element stiffness (standard and enriched, all ∝ E at fixed ν)
        scaled to Young's modulus ``E`` (Pa), and its stable step by sqrt(E_old / E)."""
        ratio = self._stiffness_ratio(E)
        e = self.enrichment
        return eqx.tree_at(
            lambda m: (m.element_stiffness, m.enrichment.heaviside.stiffness, m.enrichment.tip.stiffness,
                       m.critical_dt),
            self, (self.element_stiffness * ratio, e.heaviside.stiffness * ratio, e.tip.stiffness * ratio,
                   self.critical_dt / jnp.sqrt(ratio)))


class XFEMModel(AbstractLumpedModel):
    """Q4 XFEM on the lattice, explicit dynamics with lumped masses (paper §3, Eq. 21) (final).

    Dofs are ``(standard (2, ny, nx), enriched (capacity, 2))``; ``critical_dt`` is the
    central-difference limit 2/sqrt(λ_max(M⁻¹K)) by power iteration (s). There are no bonds:
    damage is zero and the crack is the stationary enrichment.
    """

    material: Material
    element_stiffness: jnp.ndarray
    enrichment: Enrichment
    mass: tuple
    load: tuple
    free: tuple
    velocity: tuple
    critical_dt: jnp.ndarray
    schedule: Schedule | None = None

    def internal_force(self, dofs, history):
        """Restoring force −K d on both dof blocks (N); the (empty) history passes through."""
        f_u, f_a = self.stiffness(dofs, history)
        return (-f_u, -f_a), history

    def stiffness(self, dofs, history):
        """K d (N) on both dof blocks."""
        return stiffness_action(dofs[0], dofs[1], self.element_stiffness, self.enrichment)

    def elastic_energy(self, dofs, history) -> jnp.ndarray:
        """½ dᵀK d (J) of every element, standard and enriched."""
        return xfe_energy(dofs[0], dofs[1], self.element_stiffness, self.enrichment)

    def damage(self, history) -> jnp.ndarray:
        return jnp.zeros(self.mass[0].shape[1:], self.dtype)

    def n_broken(self, history) -> jnp.ndarray:
        return jnp.zeros((), self.dtype)

    def grid_displacement(self, dofs) -> jnp.ndarray:
        """Standard nodal displacements ``(2, ny, nx)`` (m): exactly the displacement at the nodes,
        since the shifted enrichment vanishes there."""
        return dofs[0]

    def with_parameters(self, *, E=None, s_c=None, G_c=None, load_scale=None) -> "XFEMModel":
        require(s_c is None, "an XFEM model has no bonds: s_c does not apply (give G_c to change the material's)")
        model = self if E is None else self._scale_elements(E)
        material = self.material
        if E is not None:
            material = eqx.tree_at(lambda m: m.E, material, jnp.asarray(E))
        if G_c is not None:
            material = eqx.tree_at(lambda m: m.G_c, material, jnp.asarray(G_c))
        model = eqx.tree_at(lambda m: m.material, model, material)
        if load_scale is not None:
            model = scale_loads(model, load_scale)
        return model

    def parameters(self) -> dict:
        return dict(E=self.material.E, s_c=None, G_c=self.material.G_c)

    def region(self) -> np.ndarray:
        """All nodes are XFE."""
        return np.full(self.mass[0].shape[1:], REGIONS["xfe"], np.int8)

    def counts(self) -> dict:
        ny, nx = self.mass[0].shape[1:]
        return dict(n_bonds=0, n_pd_nodes=0, n_xfe_nodes=ny * nx, n_cut_elements=cut_elements(self.enrichment))


def cut_elements(enrichment: Enrichment) -> int:
    """Number of Heaviside-enriched (cut) elements of ``enrichment`` (host int)."""
    ny, nx = enrichment.shape
    return int(np.sum(np.asarray(enrichment.heaviside.nodes)[:, 0] < ny * nx))


def build_xfem_model(
    lattice: Lattice,
    material: Material,
    *,
    cracks: tuple[Segment, ...] = (),
    tip_enrichment: bool = False,
    load: np.ndarray | None = None,
    velocity_bc: tuple[np.ndarray, np.ndarray] | None = None,
    plane_stress: bool = True,
    dtype=jnp.float32,
    power_iterations: int = 500,
) -> tuple[XFEMModel, None]:
    """Build an :class:`XFEMModel` over the whole lattice and its (empty) initial history.

    ``load``: ``(2, ny, nx)`` nodal forces (N); ``velocity_bc``: ``(mask, velocity)`` each
    ``(2, ny, nx)``, standard dofs driven at a constant velocity (m/s). Enriched dofs are free.
    """
    dtype = jnp.dtype(dtype)
    require_dtype_enabled(dtype)
    layout = classify(lattice, np.ones((lattice.ny - 1, lattice.nx - 1), bool), list(cracks),
                      tip_enrichment=tip_enrichment)
    enrichment = build_enrichment(layout, material, plane_stress=plane_stress, dtype=dtype)
    k_e = jnp.asarray(jax.jit(q4_stiffness, static_argnums=4)(material.E, material.nu, lattice.dx,
                                                               material.thickness, plane_stress), dtype)
    m_u, m_a = jax.jit(lumped_mass)(material, lattice.dx, enrichment)
    shape = (2,) + lattice.shape
    mass = (jnp.broadcast_to(m_u, shape).astype(dtype), jnp.broadcast_to(m_a[:, None], (enrichment.capacity, 2)).astype(dtype))
    mask, vel = velocity_bc if velocity_bc is not None else (np.zeros(shape, bool), np.zeros(shape))
    zeros_a = jnp.zeros((enrichment.capacity, 2), dtype)
    key_u, key_a = jax.random.split(jax.random.PRNGKey(0))
    x0 = (jax.random.normal(key_u, shape, dtype), jax.random.normal(key_a, zeros_a.shape, dtype))
    model = XFEMModel(
        material=material,
        element_stiffness=k_e,
        enrichment=enrichment,
        mass=mass,
        load=(jnp.asarray(np.zeros(shape) if load is None else load, dtype), zeros_a),
        free=(jnp.asarray(~np.asarray(mask, bool), dtype), jnp.ones_like(zeros_a)),
        velocity=(jnp.asarray(np.where(mask, vel, 0.0), dtype), zeros_a),
        critical_dt=np.asarray(0.0),
    )
    dt_crit = float(model_critical_dt(model, None, x0, power_iterations))
    return eqx.tree_at(lambda m: m.critical_dt, model, np.asarray(dt_crit, float)), None
