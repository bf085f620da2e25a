"""The model contract: what every discretised plate offers the schemes, the runner, sweeps and gradients.

A model is an Equinox module whose leaves are arrays (anything one may vmap over or differentiate:
stiffnesses, masses, loads, s_c, the stable step) and whose static fields hold only structure
(shapes, bond offsets, halo widths, column counts). Host-side facts that are not dynamics (the
lattice's spacing and origin, the case name) belong to the :class:`~jaxpd.run.Simulation`.

Degrees of freedom are a pytree: one ``(2, ny, nx)`` array for pure PD, a tuple of blocks for the
models with XFE parts. ``mass``, ``load``, ``free`` and ``velocity`` are pytrees of that structure.
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxpd.checks import require
from jaxpd.materials import Material, critical_stretch, fracture_energy

#: Region ids per node (written to the output, drawn by the plots): paper §4's Ω1 (PD),
#: Ω3 (XFE) and the two kinds of node of the coupling elements Ω2; lattice nodes outside the body
#: (a hole) are "outside".
REGIONS = {"pd": 0, "xfe": 1, "coupling_pd": 2, "coupling_xfe": 3, "outside": -1}


def tree_apply(fn, *trees):
    """``fn`` applied leaf by leaf to dof pytrees of one structure."""
    return jax.tree.map(fn, *trees)


def safe_inverse(mass: jnp.ndarray) -> jnp.ndarray:
    """1/m where m > 0, else 0 (massless dofs, e.g. padded enriched rows, stay at rest) (1/kg)."""
    positive = mass > 0
    return jnp.where(positive, 1 / jnp.where(positive, mass, 1), 0)


def scale_loads(model, factor):
    """``model`` with its external loads, the step ``load`` and the schedule's forces, times ``factor``."""
    model = eqx.tree_at(lambda m: m.load, model, jax.tree.map(lambda f: f * factor, model.load))
    if model.schedule is None:
        return model
    return eqx.tree_at(lambda m: m.schedule, model, model.schedule.scaled(factor))


class AbstractModel(eqx.Module):
    """The declared contract of a discretised plate (every concrete model is final).

    **Fields every model has**

    - ``material``: the :class:`~jaxpd.materials.Material` (arrays).
    - ``mass`` (kg), ``load`` (N, constant from t = 0, a step load), ``free`` (1 free, 0 for a
      prescribed velocity), ``velocity`` (m/s, the prescribed values): pytrees like the dofs.
    - ``schedule``: the loads and velocities that vary in time (:class:`~jaxpd.schedule.Schedule`),
      or None (every load a step): :meth:`external_force` and :meth:`prescribed_velocity` add them.

    **Dynamics** (traced; jit, vmap and differentiate through them)

    - :meth:`internal_force`: the restoring force −K d (N) with bonds broken first, and the new history.
    - :meth:`stiffness`: K d (N), the linear action with the bond state held fixed.
    - :meth:`damage`, :meth:`n_broken`, :meth:`elastic_energy`, :meth:`kinetic_energy`,
      :meth:`grid_displacement` (also of velocities: it is linear), :meth:`overflow`;
      :meth:`pd_window` gives the bonds to list them (:mod:`jaxpd.pd.table`).
    - :meth:`with_parameters`: the same model at another E, s_c, G_c or load scale;
      :meth:`parameters` reads them; :meth:`with_breaking_rule` swaps the bond-breaking rule.

    **Host facts**: :meth:`stable_dt` (s), :meth:`region` (ids of :data:`REGIONS`), :meth:`counts`.
    """

    material: eqx.AbstractVar[Material]
    mass: eqx.AbstractVar[object]
    load: eqx.AbstractVar[object]
    free: eqx.AbstractVar[object]
    velocity: eqx.AbstractVar[object]
    # every model also has a ``schedule`` field (default None); it is not an AbstractVar, whose
    # place in the field order would put a defaulted field before the models' own fields

    @property
    def dtype(self):
        """The floating dtype of the dofs."""
        return jax.tree.leaves(self.mass)[0].dtype

    @property
    def inverse_mass(self):
        """1/m per dof (1/kg), 0 for massless dofs."""
        return tree_apply(safe_inverse, self.mass)

    def external_force(self, t):
        """The external nodal force at time ``t`` (s): ``load`` plus the schedule's (N)."""
        timed = None if self.schedule is None else self.schedule.force(t)
        return self.load if timed is None else tree_apply(jnp.add, self.load, timed)

    def prescribed_velocity(self, t):
        """The velocity of the prescribed dofs at ``t`` (m/s; 0 on free dofs)."""
        timed = None if self.schedule is None else self.schedule.velocity(t)
        return self.velocity if timed is None else tree_apply(jnp.add, self.velocity, timed)

    @property
    def timed_velocity(self) -> bool:
        """Whether a prescribed velocity varies in time (then the schemes impose it on its dofs each step)."""
        return self.schedule is not None and self.schedule.velocities is not None

    @abc.abstractmethod
    def internal_force(self, dofs, history):
        """``(force, history)``: the restoring force −K d (N) on every dof block, and the bond
        history after breaking at ``dofs`` (bonds are broken before the force is summed).

        At rest (d = 0) the force is zero and no bond breaks: :func:`~jaxpd.solve.initial_state`
        relies on it (tested for every model in ``tests/test_contract.py``)."""

    @abc.abstractmethod
    def stiffness(self, dofs, history):
        """K d (N) with the bond state of ``history`` held fixed (linear in ``dofs``)."""

    @abc.abstractmethod
    def damage(self, history) -> jnp.ndarray:
        """Damage φ per node ``(ny, nx)`` (paper Eq. 8; 0 where there are no bonds)."""

    @abc.abstractmethod
    def n_broken(self, history) -> jnp.ndarray:
        """Number of broken bonds (pre-crack included), a scalar."""

    def elastic_energy(self, dofs, history) -> jnp.ndarray:
        """Elastic energy (J) at ``dofs`` with the bond state of ``history``: a function of the
        strains alone (rigid translations leave it unchanged); ½ dᵀK d where K is symmetric."""
        raise ValueError(f"{type(self).__name__} does not define elastic_energy")

    def kinetic_energy(self, velocity) -> jnp.ndarray:
        """Kinetic energy ½ Σ m v² (J) of the dof ``velocity`` pytree (m/s), with the lumped ``mass``."""
        return 0.5 * sum(jnp.sum(m * v * v) for m, v in zip(jax.tree.leaves(self.mass), jax.tree.leaves(velocity)))

    @abc.abstractmethod
    def grid_displacement(self, dofs) -> jnp.ndarray:
        """Nodal displacement ``(2, ny, nx)`` (m) of the dofs (a linear map: of velocity dofs, the
        nodal velocity in m/s)."""

    def grid_dofs(self, grid):
        """The dof pytree whose nodal dofs are ``grid`` ``(..., 2, ny, nx)`` and any other dofs 0
        (leading axes kept): how grid patterns such as timed loads enter the model."""
        require(not isinstance(self.mass, (tuple, list)), f"{type(self).__name__} must define grid_dofs: its "
                "dofs are not one grid")
        return grid

    @abc.abstractmethod
    def with_parameters(self, *, E=None, s_c=None, G_c=None, load_scale=None) -> "AbstractModel":
        """A copy at Young's modulus ``E`` (Pa), critical stretch ``s_c`` or fracture energy
        ``G_c`` (J/m²; sets s_c through :func:`~jaxpd.materials.critical_stretch`), and with the
        external load times ``load_scale``. Every stiffness of the model (bonds, elements,
        enrichment) scales with E. Any argument may be traced (jit, vmap, jvp, grad)."""

    @abc.abstractmethod
    def parameters(self) -> dict:
        """The current ``E`` (Pa), ``s_c`` (None without bonds) and ``G_c`` (J/m²): what
        :meth:`with_parameters` changes."""

    def with_breaking_rule(self, rule, history):
        """``(model, history)``: the model with bond-breaking ``rule`` (:mod:`jaxpd.pd.breaking`) and
        ``history`` converted to it (bonds intact in ``history`` start intact)."""
        raise ValueError(f"{type(self).__name__} has no bonds to break")

    def pd_window(self):
        """``(force, (row, column))``: the :class:`~jaxpd.pd.PDForce` of the model's bonds and the
        lattice node where its window starts (its history: :meth:`bond_history`); None without bonds."""
        return None

    def bond_history(self, history):
        """The model's bond ``history`` as :meth:`pd_window`'s force reads it (the history itself,
        unless the model keeps its bonds in another layout while it steps)."""
        return history

    def overflow(self) -> jnp.ndarray:
        """Whether a fixed-capacity table of the model was too small (entries were dropped)."""
        return jnp.zeros((), bool)

    @abc.abstractmethod
    def stable_dt(self) -> float:
        """The largest stable central-difference step (s), a host float."""

    @abc.abstractmethod
    def region(self) -> np.ndarray:
        """Region id per node ``(ny, nx)`` int8 (:data:`REGIONS`), host numpy."""

    @abc.abstractmethod
    def counts(self) -> dict:
        """Host counts: ``n_bonds``, ``n_pd_nodes``, ``n_xfe_nodes``, ``n_cut_elements``."""


def fracture_parameters(material: Material, s_c_now, horizon, *, E=None, s_c=None, G_c=None):
    """``(material, s_c)`` after a change of E (Pa), s_c or G_c (J/m²), kept consistent in one place.

    The critical stretch of record is s_c; the material's G_c is the one it implies,
    G_c = 9 E δ s_c² / (4π) (:func:`~jaxpd.materials.fracture_energy`, the inverse of
    :func:`~jaxpd.materials.critical_stretch`). Giving ``G_c`` sets s_c from it (at the new E if
    one is given); a new E alone keeps s_c and updates the implied G_c; giving both s_c and G_c
    is an error. ``s_c_now``: the model's current s_c; ``horizon``: δ (m).
    """
    require(s_c is None or G_c is None, "give s_c or G_c, not both")
    if E is not None:
        material = eqx.tree_at(lambda m: m.E, material, jnp.asarray(E))
    if G_c is not None:
        material = eqx.tree_at(lambda m: m.G_c, material, jnp.asarray(G_c))
        return material, critical_stretch(material, horizon)
    if s_c is None and E is None:
        return material, s_c_now
    s_c = s_c_now if s_c is None else jnp.asarray(s_c)
    return eqx.tree_at(lambda m: m.G_c, material, fracture_energy(material, s_c, horizon)), s_c
