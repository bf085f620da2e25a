"""The XFEM/PD coupled model of the paper's §4, on one lattice, without overlap.

Columns of the lattice, left to right (REFERENCE.md §0, §6):

* Ω3 and the coupling XFE column: XFE nodes, columns ``[0, n_xfe)``;
* Ω2's PD columns and Ω1: PD nodes, columns ``[n_xfe, nx)``.

PD nodes bond to every node in their horizon, XFE nodes included; only the PD node's row receives
the bond force (Eq. 31). XFE nodes receive forces from the Q4 elements of columns ``[0, n_xfe)``;
the last of them (the coupling elements) have PD corners, whose standard rows are zeroed for
stiffness and mass while their enriched rows are kept (Eqs. 32–37). The pre-crack is Heaviside
enrichment in the XFE region and removed bonds (PD–PD and PD–XFE) in PD; every crack tip must lie
in PD.

For speed the PD force is evaluated only on the column window ``[n_xfe − m, nx)`` (PD nodes and the
XFE nodes they bond to) and the XFE force on ``[0, n_xfe]``. The grid dofs are stored split at the
window's first column, ``(left, right)``, so that the PD force feeds its block directly (slicing
one full-grid array and padding the PD force back measured 3× slower on the CPU).
"""

from __future__ import annotations

import dataclasses
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxpd.checks import require, require_model_inputs, require_positive
from jaxpd.geometry import Lattice, Segment
from jaxpd.materials import Material, critical_stretch, micromodulus
from jaxpd.model import REGIONS
from jaxpd.pd.bonds import build_family
from jaxpd.pd.breaking import BreakingRule, HardBreaking
from jaxpd.pd.force import PDForce
from jaxpd.xfem.cut import classify
from jaxpd.xfem.element import q4_stiffness
from jaxpd.xfem.enrichment import Enrichment, build_enrichment
from jaxpd.xfem.enrichment import stiffness_action as xfe_stiffness
from jaxpd.xfem.mass import lumped_mass
from jaxpd.xfem.model import AbstractLumpedModel, cut_elements
from jaxpd.xfem.stability import critical_time_step


class CoupledModel(AbstractLumpedModel):
    """XFEM far field + PD near field (final).

    Dofs: ``(left (2, ny, pd_start), right (2, ny, nx − pd_start), a (capacity, 2))`` (m): the grid
    displacement split at column ``pd_start``, and the enriched dofs.

    **Fields**

    - ``material``.
    - ``n_xfe``: static, number of XFE node columns; ``pd_start``: static, first column of the PD
      window; ``pd``: the :class:`~jaxpd.pd.PDForce` of the window (``rows`` = PD nodes).
    - ``element_stiffness`` ``(8, 8)`` (N/m), ``enrichment`` (XFE window ``[0, n_xfe]``),
      ``xfe_rows`` ``(ny, n_xfe + 1)`` 1 on XFE nodes (standard rows kept), 0 on the PD column.
    - ``mass`` (kg), ``load`` (N), ``free``, ``velocity`` (m/s): triples like the dofs.
    - ``critical_dt``: stable step (s): min of the PD Silling–Askari step and 0.95 × the
      power-iteration estimate of 2/sqrt(λ_max(M⁻¹K)) of the coupled operator.
    """

    material: Material
    n_xfe: int = eqx.field(static=True)
    pd_start: int = eqx.field(static=True)
    pd: PDForce
    xfe_rows: jnp.ndarray
    element_stiffness: jnp.ndarray
    enrichment: Enrichment
    mass: tuple
    load: tuple
    free: tuple
    velocity: tuple
    critical_dt: jnp.ndarray

    @property
    def shape(self) -> tuple[int, int]:
        """Lattice shape ``(ny, nx)``."""
        left, right = self.mass[0], self.mass[1]
        return left.shape[1], left.shape[2] + right.shape[2]

    def _combine(self, k_pd, dofs):
        """K d on the three dof blocks from the PD window's K u (``k_pd``) and the XFE elements."""
        left, right, a = dofs
        shared = self.n_xfe + 1 - self.pd_start
        k_x, k_a = xfe_stiffness(jnp.concatenate([left, right[:, :, :shared]], axis=-1), a, self.element_stiffness,
                             self.enrichment, self.xfe_rows)
        k_right = k_pd + jnp.pad(k_x[:, :, self.pd_start :], ((0, 0), (0, 0), (0, right.shape[-1] - shared)))
        return k_x[:, :, : self.pd_start], k_right, k_a

    def internal_force(self, dofs, history):
        """``(forces, history)``: restoring forces −K d (N) on the three dof blocks, bonds broken first."""
        f_pd, history = self.pd(dofs[1], history)
        return jax.tree.map(jnp.negative, self._combine(-f_pd, dofs)), history

    def stiffness(self, dofs, history):
        """K d (N) with the bond state of ``history`` held fixed."""
        return self._combine(-self.pd.frozen(dofs[1], history), dofs)

    def damage(self, history) -> jnp.ndarray:
        """Damage φ ``(ny, nx)`` of the PD nodes (0 on XFE nodes)."""
        d = self.pd.damage(history) * self.pd.rows
        return jnp.pad(d, ((0, 0), (self.pd_start, 0)))

    def n_broken(self, history) -> jnp.ndarray:
        return self.pd.n_broken(history)

    def grid_displacement(self, dofs) -> jnp.ndarray:
        """Nodal displacement ``(2, ny, nx)`` (m)."""
        return jnp.concatenate([dofs[0], dofs[1]], axis=-1)

    def split(self, grid: jnp.ndarray) -> tuple:
        """A ``(2, ny, nx)`` grid field as the ``(left, right)`` dof blocks."""
        return grid[:, :, : self.pd_start], grid[:, :, self.pd_start :]

    def with_parameters(self, *, E=None, s_c=None, G_c=None, load_scale=None) -> "CoupledModel":
        pd, material = self.pd.with_parameters(self.material, E=E, s_c=s_c, G_c=G_c)
        model = self if E is None else self._scale_elements(E)
        model = eqx.tree_at(lambda m: (m.pd, m.material), model, (pd, material))
        if load_scale is not None:
            model = eqx.tree_at(lambda m: m.load, model, jax.tree.map(lambda f: f * load_scale, model.load))
        return model

    def parameters(self) -> dict:
        return dict(E=self.material.E, s_c=self.pd.s_c, G_c=self.material.G_c)

    def with_breaking_rule(self, rule, history):
        pd, history = self.pd.with_rule(rule, history)
        return eqx.tree_at(lambda m: m.pd, self, pd), history

    def region(self) -> np.ndarray:
        """Region id per node ``(ny, nx)`` (:data:`jaxpd.model.REGIONS`)."""
        m = self.n_xfe - self.pd_start
        region = np.full(self.shape, REGIONS["pd"], np.int8)
        region[:, : self.n_xfe - 1] = REGIONS["xfe"]
        region[:, self.n_xfe - 1] = REGIONS["coupling_xfe"]
        region[:, self.n_xfe : self.n_xfe + m] = REGIONS["coupling_pd"]
        return region

    def counts(self) -> dict:
        ny, nx = self.shape
        return dict(n_bonds=int(np.asarray(self.pd.bonds.family).sum()), n_pd_nodes=(nx - self.n_xfe) * ny,
                    n_xfe_nodes=self.n_xfe * ny, n_cut_elements=cut_elements(self.enrichment))


def _window(lattice: Lattice, start: int, stop: int) -> Lattice:
    x0, y0 = lattice.origin
    return Lattice(nx=stop - start, ny=lattice.ny, dx=lattice.dx, thickness=lattice.thickness,
                   origin=(x0 + start * lattice.dx, y0))


def build_coupled_model(
    lattice: Lattice,
    material: Material,
    horizon: float,
    interface_x: float,
    *,
    cracks: tuple[Segment, ...] = (),
    no_fail: np.ndarray | None = None,
    load: np.ndarray | None = None,
    velocity_bc: tuple[np.ndarray, np.ndarray] | None = None,
    partial_volume: str = "full",
    s_c: float | None = None,
    rule: BreakingRule = HardBreaking(),
    dtype=jnp.float32,
    power_iterations: int = 200,
) -> tuple[CoupledModel, jnp.ndarray]:
    """Build a :class:`CoupledModel` and its initial bond history.

    **Arguments** as :func:`jaxpd.model.build_model` (``s_c`` too), plus ``interface_x`` (m): nodes left of it
    are XFE nodes, nodes right of it PD nodes. ``load`` and ``velocity_bc`` act on the grid dofs.
    """
    dtype = jnp.dtype(dtype)
    if s_c is not None:
        require_positive("s_c", s_c)
    require_model_inputs(lattice.shape, no_fail=no_fail, load=load, velocity_bc=velocity_bc)
    require(jnp.zeros((), dtype).dtype == dtype,
            "dtype float64 needs 64-bit JAX: call jax.config.update('jax_enable_x64', True) first")
    x, _ = lattice.coordinates()
    n_xfe = int(np.sum(x[0] < interface_x))
    m = int(math.ceil(horizon / lattice.dx - 1e-9))
    require(2 <= n_xfe and n_xfe + m < lattice.nx,
            f"interface_x must leave at least 2 XFE columns and {m} PD columns, got {interface_x} m")
    ny, nx = lattice.shape
    pd_start = n_xfe - m
    # PD: the window of PD nodes and the XFE nodes they bond to
    pd_lattice = _window(lattice, pd_start, nx)
    pd_nodes = np.zeros(pd_lattice.shape, bool)
    pd_nodes[:, m:] = True
    x_window = pd_lattice.origin[0]
    pd_cracks = tuple(c for c in (crack.clip_x(x_window) for crack in cracks) if c is not None)
    c0 = micromodulus(material, horizon)
    family, intact = build_family(
        pd_lattice, horizon, c0, partial_volume=partial_volume, cracks=pd_cracks,
        no_fail=None if no_fail is None else np.asarray(no_fail)[:, pd_start:], pd_nodes=pd_nodes, dtype=dtype,
    )
    pd = PDForce(bonds=family, s_c=jnp.asarray(critical_stretch(material, horizon), dtype),
                 horizon=jnp.asarray(horizon, dtype), rows=jnp.asarray(pd_nodes, dtype), rule=rule)
    if s_c is not None:
        pd, material = pd.with_parameters(material, s_c=s_c)
    # XFE: elements of columns [0, n_xfe), corners [0, n_xfe]; the last node column is PD
    xfe_lattice = _window(lattice, 0, n_xfe + 1)
    layout = classify(xfe_lattice, np.ones((ny - 1, n_xfe), bool), list(cracks))
    enrichment = build_enrichment(layout, material, dtype=dtype)
    k_e = jnp.asarray(jax.jit(q4_stiffness, static_argnums=4)(material.E, material.nu, lattice.dx, material.thickness,
                                                               True), dtype)
    xfe_rows = np.ones(xfe_lattice.shape, bool)
    xfe_rows[:, -1] = False
    m_u, m_a = jax.jit(lumped_mass)(material, lattice.dx, enrichment, jnp.asarray(xfe_rows))
    grid_mass = np.full(lattice.shape, float(material.rho) * lattice.volume)
    grid_mass[:, :n_xfe] = np.asarray(m_u)[:, :n_xfe]
    shape = (2,) + lattice.shape
    mask, vel = velocity_bc if velocity_bc is not None else (np.zeros(shape, bool), np.zeros(shape))
    zeros_a = jnp.zeros((enrichment.capacity, 2), dtype)

    def blocks(grid, enriched):  # a (2, ny, nx) host field and an enriched block as the three dof blocks
        grid = jnp.asarray(np.broadcast_to(grid, shape), dtype)
        return grid[:, :, :pd_start], grid[:, :, pd_start:], enriched

    model = CoupledModel(
        material=material, n_xfe=n_xfe, pd_start=pd_start, pd=pd, element_stiffness=k_e,
        enrichment=enrichment, xfe_rows=jnp.asarray(xfe_rows, dtype),
        mass=blocks(grid_mass, jnp.broadcast_to(m_a[:, None], zeros_a.shape).astype(dtype)),
        load=blocks(np.zeros(shape) if load is None else load, zeros_a),
        free=blocks(~np.asarray(mask, bool), jnp.ones_like(zeros_a)),
        velocity=blocks(np.where(mask, vel, 0.0), zeros_a),
        critical_dt=np.asarray(0.0),
    )
    history = rule.initial(intact, dtype)
    pd_dt = family.stable_dt(float(material.rho) * lattice.volume)
    key_u, key_a = jax.random.split(jax.random.PRNGKey(0))
    x0 = blocks(np.asarray(jax.random.normal(key_u, shape, dtype)), jax.random.normal(key_a, zeros_a.shape, dtype))
    power_dt = float(jax.jit(lambda x, mdl: critical_time_step(lambda d: mdl.stiffness(d, history), mdl.mass, x,
                                                                power_iterations))(x0, model))
    return dataclasses.replace(model, critical_dt=np.asarray(min(pd_dt, 0.95 * power_dt))), history
