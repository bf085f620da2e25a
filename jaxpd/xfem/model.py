"""A pure-XFEM plate as a model for the shared integrator (:mod:`jaxpd.integrate`) and runner.

Dofs are the pair ``(u, a)``: standard nodal displacements ``(2, ny, nx)`` and the enriched-dof
table ``(capacity, 2)`` (m). There are no bonds: damage is zero and the crack is the stationary
enrichment.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxpd.checks import require
from jaxpd.geometry import Lattice, Segment
from jaxpd.materials import Material
from jaxpd.xfem.cut import classify
from jaxpd.xfem.element import q4_stiffness
from jaxpd.xfem.enrichment import Enrichment, build_enrichment, internal_force
from jaxpd.xfem.mass import inverse_mass, lumped_mass
from jaxpd.xfem.stability import critical_time_step


class LumpedModel(eqx.Module):
    """Fields and properties shared by the models whose dofs include XFE blocks (lumped masses).

    - ``lattice`` (static), ``material``.
    - ``element_stiffness``: ``(8, 8)`` standard Q4 stiffness (N/m); ``enrichment``: the enriched blocks.
    - ``mass`` (kg), ``load`` (N, constant from t = 0), ``free`` (1 free, 0 prescribed velocity),
      ``velocity`` (m/s, prescribed values): pytrees shaped like the dofs.
    - ``critical_dt``: static, the stable step (s).
    """

    lattice: Lattice = eqx.field(static=True)
    material: Material
    element_stiffness: jnp.ndarray
    enrichment: Enrichment
    mass: tuple
    load: tuple
    free: tuple
    velocity: tuple
    critical_dt: float = eqx.field(static=True)

    @property
    def dtype(self):
        return self.element_stiffness.dtype

    @property
    def inverse_mass(self) -> tuple:
        """1/m per dof (1/kg), 0 for massless (padded) dofs."""
        return jax.tree.map(inverse_mass, self.mass)

    def stable_dt(self) -> float:
        return self.critical_dt


class XFEMModel(LumpedModel):
    """Q4 XFEM on the lattice, explicit dynamics with lumped masses (paper §3, Eq. 21).

    Dofs are ``(standard (2, ny, nx), enriched (capacity, 2))``; ``critical_dt`` is the
    central-difference limit 2/sqrt(λ_max(M⁻¹K)) by power iteration (s). Fields: see
    :class:`LumpedModel`.
    """

    @property
    def n_bonds(self) -> int:
        return 0

    @property
    def n_pd_nodes(self) -> int:
        return 0

    @property
    def n_xfe_nodes(self) -> int:
        return self.lattice.n_nodes

    @property
    def n_cut_elements(self) -> int:
        return int(np.sum(np.asarray(self.enrichment.heaviside.nodes)[:, 0] < self.lattice.n_nodes))

    def internal_force(self, dofs, history):
        """Restoring force −K d on both dof blocks (N); the (empty) history passes through."""
        f_u, f_a = internal_force(dofs[0], dofs[1], self.element_stiffness, self.enrichment)
        return (-f_u, -f_a), history

    def stiffness(self, dofs, history):
        """K d (N) on both dof blocks."""
        return internal_force(dofs[0], dofs[1], self.element_stiffness, self.enrichment)

    def damage(self, history) -> jnp.ndarray:
        return jnp.zeros(self.lattice.shape, self.dtype)

    def n_broken(self, history) -> jnp.ndarray:
        return jnp.zeros((), self.dtype)

    def region(self) -> np.ndarray:
        """Region id per node ``(ny, nx)``: all XFE (:data:`jaxpd.io.REGIONS`)."""
        return np.ones(self.lattice.shape, np.int8)

    def grid_displacement(self, dofs) -> jnp.ndarray:
        """Standard nodal displacements ``(2, ny, nx)`` (m): exactly the displacement at the nodes,
        since the shifted enrichment vanishes there."""
        return dofs[0]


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
    require(jnp.zeros((), dtype).dtype == dtype,
            "dtype float64 needs 64-bit JAX: call jax.config.update('jax_enable_x64', True) first")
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

    def stiffness(d):
        return internal_force(d[0], d[1], k_e, enrichment)

    dt_crit = float(jax.jit(lambda x: critical_time_step(stiffness, mass, x, power_iterations))(x0))
    model = XFEMModel(
        lattice=lattice,
        material=material,
        element_stiffness=k_e,
        enrichment=enrichment,
        mass=mass,
        load=(jnp.asarray(np.zeros(shape) if load is None else load, dtype), zeros_a),
        free=(jnp.asarray(~np.asarray(mask, bool), dtype), jnp.ones_like(zeros_a)),
        velocity=(jnp.asarray(np.where(mask, vel, 0.0), dtype), zeros_a),
        critical_dt=dt_crit,
    )
    return model, None
