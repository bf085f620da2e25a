"""The pure-PD model: bonds, masses, loads and boundary conditions on one lattice."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxpd.checks import require, require_dtype_enabled, require_model_inputs, require_positive, require_shape
from jaxpd.geometry import Lattice, Segment
from jaxpd.materials import Material, critical_stretch, micromodulus
from jaxpd.model import REGIONS, AbstractModel, scale_loads
from jaxpd.pd.bonds import build_family
from jaxpd.pd.breaking import BreakingRule, HardBreaking
from jaxpd.pd.force import PDForce
from jaxpd.schedule import Schedule


class PDModel(AbstractModel):
    """A discretised pure-PD plate, ready to integrate (final).

    **Fields** (vector fields are ``(2, ny, nx)``)

    - ``material``: the :class:`~jaxpd.materials.Material`.
    - ``pd``: the :class:`~jaxpd.pd.PDForce` (bonds, s_c, horizon, breaking rule).
    - ``mass``: nodal masses ρV (kg).
    - ``load``: constant external nodal force (N), applied from t = 0 (a step load).
    - ``free``: 1 for free dofs, 0 for dofs with a prescribed velocity.
    - ``velocity``: prescribed velocity of the non-free dofs (m/s).
    - ``schedule``: loads and velocities that vary in time (:mod:`jaxpd.schedule`), or None.
    """

    material: Material
    pd: PDForce
    mass: jnp.ndarray
    load: jnp.ndarray
    free: jnp.ndarray
    velocity: jnp.ndarray
    schedule: Schedule | None = None

    def internal_force(self, u, history):
        """``(force, history)``: restoring bond forces −K u (N), bonds broken at ``u`` first."""
        return self.pd(u, history)

    def stiffness(self, u, history):
        """K u (N): the linear stiffness action with the bond state of ``history`` held fixed."""
        return -self.pd.frozen(u, history)

    def damage(self, history) -> jnp.ndarray:
        return self.pd.damage(history)

    def n_broken(self, history) -> jnp.ndarray:
        return self.pd.n_broken(history)

    def grid_displacement(self, u) -> jnp.ndarray:
        return u

    def with_parameters(self, *, E=None, s_c=None, G_c=None, load_scale=None) -> "PDModel":
        pd, material = self.pd.with_parameters(self.material, E=E, s_c=s_c, G_c=G_c)
        model = eqx.tree_at(lambda m: (m.pd, m.material), self, (pd, material))
        return model if load_scale is None else scale_loads(model, load_scale)

    def elastic_energy(self, u, history) -> jnp.ndarray:
        """Elastic energy ½ Σ_bonds c0 V_k V_j β s² |ξ| (J) of the intact bonds (:meth:`PDForce.energy`)."""
        return self.pd.energy(u, history)

    def stable_dt(self) -> float:
        """Silling–Askari stable step of the bonds (s), host float (:meth:`BondFamily.stable_dt`)."""
        return self.pd.bonds.stable_dt(float(jnp.min(self.mass)))

    def parameters(self) -> dict:
        return dict(E=self.material.E, s_c=self.pd.s_c, G_c=self.material.G_c)

    def pd_window(self):
        return self.pd, (0, 0)

    def with_breaking_rule(self, rule, history):
        pd, history = self.pd.with_rule(rule, history)
        return eqx.tree_at(lambda m: m.pd, self, pd), history

    def region(self) -> np.ndarray:
        """PD, except lattice nodes without bonds (outside the body: a hole, sweep padding)."""
        return np.where(self.pd.bonds.bonded(), REGIONS["pd"], REGIONS["outside"]).astype(np.int8)

    def counts(self) -> dict:
        return dict(n_bonds=int(np.asarray(self.pd.bonds.family).sum()),
                    n_pd_nodes=int(self.pd.bonds.bonded().sum()), n_xfe_nodes=0,
                    n_cut_elements=0)


def traction_load(lattice: Lattice, side: str, traction: float, component: int | None = None) -> np.ndarray:
    """Nodal forces ``(2, ny, nx)`` (N) of a uniform traction (Pa) on one edge.

    The traction acts on the outermost node row/column as a body force σ/Δx, i.e. a nodal force
    σ Δx h, pulling outwards (positive ``traction`` = tension) along the edge normal unless
    ``component`` (0 = x, 1 = y) is given, in which case it acts along +``component``.
    """
    mask = lattice.edge(side)
    force = np.zeros((2,) + lattice.shape)
    normal = {"left": (0, -1.0), "right": (0, 1.0), "bottom": (1, -1.0), "top": (1, 1.0)}[side]
    comp, sign = normal if component is None else (component, 1.0)
    force[comp][mask] = sign * traction * lattice.dx * lattice.thickness
    return force


def build_model(
    lattice: Lattice,
    material: Material,
    horizon: float,
    *,
    cracks: tuple[Segment, ...] = (),
    no_fail: np.ndarray | None = None,
    load: np.ndarray | None = None,
    velocity_bc: tuple[np.ndarray, np.ndarray] | None = None,
    partial_volume: str = "full",
    s_c: float | None = None,
    rule: BreakingRule = HardBreaking(),
    periodic_y: bool = False,
    exists: np.ndarray | None = None,
    schedule: Schedule | None = None,
    dtype=jnp.float32,
) -> tuple[PDModel, jnp.ndarray]:
    """Build a :class:`PDModel` and its initial bond history.

    **Arguments**

    - ``lattice``, ``material``: the plate; ``lattice.thickness`` must equal ``material.thickness``.
    - ``horizon``: δ (m), ≥ Δx.
    - ``cracks``: pre-crack segments (bonds crossing them start broken).
    - ``no_fail``: ``(ny, nx)`` bool point set whose bonds never break.
    - ``load``: ``(2, ny, nx)`` constant nodal forces (N), e.g. from :func:`traction_load`.
    - ``velocity_bc``: ``(mask, velocity)``, each ``(2, ny, nx)``: dofs moved at a constant
      velocity (m/s) from t = 0.
    - ``partial_volume``: ``"full"``, ``"linear"`` or ``"exact"``.
    - ``s_c``: critical stretch; default sqrt(4π G_c / (9 E δ)).
    - ``rule``: bond-breaking rule.
    - ``periodic_y``: wrap the lattice around in y (verification strips).
    - ``exists``: ``(ny, nx)`` bool, the nodes of the body (default all): the others get no bonds
      and no free dofs (a hole, or the lattice around a non-rectangular body).
    - ``schedule``: loads and velocities that vary in time (:mod:`jaxpd.schedule`), or None.
    - ``dtype``: ``jnp.float32`` or ``jnp.float64`` (the latter needs ``jax_enable_x64``).

    **Returns** ``(model, history0)``.
    """
    require(isinstance(material, Material), f"material must be a jaxpd Material (e.g. jaxpd.duran50()), got "
            f"{material!r} ({type(material).__name__})")
    dtype = jnp.dtype(dtype)
    require(dtype in (jnp.dtype("float32"), jnp.dtype("float64")), f"dtype must be float32 or float64, got {dtype}")
    require_dtype_enabled(dtype)
    require(
        abs(float(material.thickness) - lattice.thickness) <= 1e-12,
        f"lattice thickness {lattice.thickness} m must equal the material thickness {float(material.thickness)} m",
    )
    if s_c is not None:
        require_positive("s_c", s_c)
    require_model_inputs(lattice.shape, no_fail=no_fail, load=load, velocity_bc=velocity_bc)
    c0 = micromodulus(material, horizon)
    family, intact = build_family(
        lattice, horizon, c0, partial_volume=partial_volume, cracks=cracks, no_fail=no_fail,
        periodic_y=periodic_y, exists=exists, dtype=dtype,
    )
    shape = (2,) + lattice.shape
    mask, vel = velocity_bc if velocity_bc is not None else (np.zeros(shape, bool), np.zeros(shape))
    if exists is not None:  # nodes outside the body stay at rest
        require_shape("exists", exists, lattice.shape)
        mask = np.asarray(mask, bool) | ~np.asarray(exists, bool)[None]
        vel = np.where(np.asarray(exists, bool)[None], vel, 0.0)
    force = PDForce(bonds=family, s_c=jnp.asarray(critical_stretch(material, horizon), dtype),
                    horizon=jnp.asarray(horizon, dtype), rows=jax.device_put(np.ones(lattice.shape, dtype)), rule=rule)
    if s_c is not None:
        force, material = force.with_parameters(material, s_c=s_c)
    fields = jax.device_put(dict(  # built and converted on the host: one transfer, nothing to compile
        mass=np.full(shape, np.asarray(material.rho * lattice.volume), dtype),
        load=np.asarray(np.zeros(shape) if load is None else load, dtype),
        free=np.asarray(~np.asarray(mask, bool), dtype),
        velocity=np.asarray(np.where(mask, vel, 0.0), dtype),
    ))
    model = PDModel(material=material, pd=force, schedule=schedule, **fields)
    return model, rule.initial(intact, dtype)
