"""The pure-PD model: bonds, masses, loads and boundary conditions on one lattice."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from jaxpd.bonds import build_family
from jaxpd.breaking import BreakingRule, HardBreaking
from jaxpd.checks import require, require_positive
from jaxpd.geometry import Lattice, Segment
from jaxpd.materials import Material, critical_stretch, micromodulus
from jaxpd.pd import PDForce


class Model(eqx.Module):
    """A discretised PD plate, ready to integrate.

    **Fields** (vector fields are ``(2, ny, nx)``)

    - ``lattice``: the :class:`~jaxpd.geometry.Lattice` (static).
    - ``material``: the :class:`~jaxpd.materials.Material`.
    - ``pd``: the :class:`~jaxpd.pd.PDForce` (bonds, s_c, breaking rule).
    - ``mass``: nodal masses ρV (kg).
    - ``load``: constant external nodal force (N), applied from t = 0 (a step load).
    - ``free``: 1 for free dofs, 0 for dofs with a prescribed velocity.
    - ``velocity``: prescribed velocity of the non-free dofs (m/s).
    """

    lattice: Lattice = eqx.field(static=True)
    material: Material
    pd: PDForce
    mass: jnp.ndarray
    load: jnp.ndarray
    free: jnp.ndarray
    velocity: jnp.ndarray

    @property
    def dtype(self):
        return self.mass.dtype

    @property
    def inverse_mass(self) -> jnp.ndarray:
        """1/m per dof (1/kg)."""
        return 1.0 / self.mass

    @property
    def n_pd_nodes(self) -> int:
        return self.lattice.n_nodes

    @property
    def n_xfe_nodes(self) -> int:
        return 0

    @property
    def n_cut_elements(self) -> int:
        return 0

    @property
    def n_bonds(self) -> int:
        """Number of bonds in the family (each counted once)."""
        return int(np.asarray(self.pd.bonds.family).sum())

    def region(self) -> np.ndarray:
        """Region id per node ``(ny, nx)`` (:data:`jaxpd.io.REGIONS`): all PD."""
        return np.zeros(self.lattice.shape, np.int8)

    def grid_displacement(self, u) -> jnp.ndarray:
        """Nodal displacement ``(2, ny, nx)`` (m) of the dofs ``u``."""
        return u

    def n_broken(self, history) -> jnp.ndarray:
        """Broken bonds (pre-crack included)."""
        return self.pd.n_broken(history)

    def internal_force(self, u, history):
        """``(force, history)``: nodal internal force (N) and the updated bond history."""
        return self.pd(u, history)

    def stiffness(self, u, history):
        """K u (N): the linear stiffness action with the bond state of ``history`` held fixed."""
        return -self.pd.frozen(u, history)

    def damage(self, history) -> jnp.ndarray:
        """Damage φ per node, ``(ny, nx)``."""
        return self.pd.damage(history)

    def elastic_energy(self, u, history) -> jnp.ndarray:
        """Elastic energy (J)."""
        return self.pd.energy(u, history)

    def stable_dt(self) -> float:
        """Silling–Askari stable step of the bonds (s), host float (:meth:`BondFamily.stable_dt`)."""
        return self.pd.bonds.stable_dt(float(jnp.min(self.mass)))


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
    dtype=jnp.float32,
) -> tuple[Model, jnp.ndarray]:
    """Build a pure-PD :class:`Model` and its initial bond history.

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
    - ``dtype``: ``jnp.float32`` or ``jnp.float64`` (the latter needs ``jax_enable_x64``).

    **Returns** ``(model, history0)``.
    """
    dtype = jnp.dtype(dtype)
    require(dtype in (jnp.dtype("float32"), jnp.dtype("float64")), f"dtype must be float32 or float64, got {dtype}")
    require(
        jnp.zeros((), dtype).dtype == dtype,
        "dtype float64 needs 64-bit JAX: call jax.config.update('jax_enable_x64', True) first",
    )
    require(
        abs(float(material.thickness) - lattice.thickness) <= 1e-12,
        f"lattice thickness {lattice.thickness} m must equal the material thickness {float(material.thickness)} m",
    )
    if s_c is not None:
        require_positive("s_c", s_c)
    c0 = micromodulus(material, horizon)
    family, intact = build_family(
        lattice, horizon, c0, partial_volume=partial_volume, cracks=cracks, no_fail=no_fail,
        periodic_y=periodic_y, dtype=dtype,
    )
    shape = (2,) + lattice.shape
    mask, vel = velocity_bc if velocity_bc is not None else (np.zeros(shape, bool), np.zeros(shape))
    model = Model(
        lattice=lattice,
        material=material,
        pd=PDForce(
            bonds=family,
            s_c=jnp.asarray(critical_stretch(material, horizon) if s_c is None else s_c, dtype),
            rows=jnp.ones(lattice.shape, dtype),
            rule=rule,
        ),
        mass=jnp.full(shape, material.rho * lattice.volume, dtype),
        load=jnp.asarray(np.zeros(shape) if load is None else load, dtype),
        free=jnp.asarray(~np.asarray(mask, bool), dtype),
        velocity=jnp.asarray(np.where(mask, vel, 0.0), dtype),
    )
    return model, rule.initial(intact, dtype)
