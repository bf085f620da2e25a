"""The adaptive XFE/PD model: XFE elements over the whole lattice, PD bonds evaluated at a list
of PD nodes that the host rewrites between chunks (the paper's §7 future work, "adaptive
divisions of XFE and PD regions"; docs/adaptive.md).

Every array has a fixed capacity, so one compiled step serves a whole run whatever the region:

* the PD nodes sit in a fixed-capacity list of slots (:mod:`jaxpd.adaptive.slots`), each with
  its whole family, whose bonds are evaluated by gathers from the grid: only the PD node's row
  gets the force (paper Eq. 31), and the cost is that of the PD nodes' bonds;
* the bond history (:class:`~jaxpd.adaptive.slots.SlotHistory`) covers the whole lattice
  ``(n_off, ny+2P, nx+2P)`` (as in pure PD), with the slots' bonds beside it: a bond broken while
  its ends were PD stays broken when they turn XFE, and the damage of a converted wake stays in
  the damage map;
* the XFE part is the Q4 stencil on every element with an XFE corner (a data mask) plus a
  fixed-capacity block of Heaviside-enriched elements; the standard rows of PD nodes are zeroed
  (paper Eqs. 32–37), as in :class:`~jaxpd.coupling.CoupledModel`.

Dofs are ``(u (2, ny, nx), a (capacity, 2))`` (m), like :class:`~jaxpd.xfem.XFEMModel`.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxpd.adaptive.slots import SlotHistory, slot_forces
from jaxpd.materials import Material
from jaxpd.model import REGIONS, scale_loads
from jaxpd.pd.bonds import BondFamily
from jaxpd.pd.breaking import BreakingRule, HardBreaking
from jaxpd.pd.force import PDForce
from jaxpd.schedule import Schedule
from jaxpd.xfem.enrichment import Enrichment, stiffness_action, xfe_energy
from jaxpd.xfem.model import AbstractLumpedModel, cut_elements

_read_slots = jax.jit(SlotHistory.of)  # one program (eagerly, each of its operations compiles apart)


class AdaptiveModel(AbstractLumpedModel):
    """XFEM everywhere, PD on a movable set of nodes (final). Built and rebuilt on the host by
    :class:`jaxpd.adaptive.AdaptiveDivision`.

    **Fields**

    - ``material``; ``bonds``: the whole lattice's :class:`~jaxpd.pd.BondFamily` (its ``family``
      and ``breakable`` cover every node: damage and broken counts are taken over it).
    - ``s_c``, ``horizon`` (m), ``rule``: as :class:`~jaxpd.pd.PDForce`.
    - ``slot_nodes`` ``(capacity,)`` int32, ``slot_partners``, ``slot_stores`` ``(capacity, 2 n_off)``
      int32, ``slot_breakable`` ``(capacity, 2 n_off)`` bool: the PD nodes, their bonds' partners,
      places in the lattice history and which may break (:func:`~jaxpd.adaptive.slots.build_slots`);
      ``slot_pass`` () int32: which pass evaluates the filled slots
      (:func:`~jaxpd.adaptive.slots.pass_sizes`; data: a switch compiles nothing).
    - ``xfe_rows``: ``(ny, nx)`` 0/1, the XFE nodes (standard rows kept); ``element_stiffness``
      ``(8, 8)`` (N/m); ``enrichment`` (``standard_mask`` = the XFE elements).
    - ``kinds``: ``(ny, nx)`` int8 region ids (:data:`~jaxpd.model.REGIONS`).
    - ``mass`` (kg), ``load`` (N), ``free``, ``velocity`` (m/s): pairs like the dofs;
      ``critical_dt`` (s); ``schedule``.
    - ``fixed_pass``: static, None or the pass the slots are evaluated with, whatever
      ``slot_pass`` says: a program for this region only, which compiles one pass instead of all
      (the power iteration of the first layout's stable step).
    """

    material: Material
    bonds: BondFamily
    s_c: jnp.ndarray
    horizon: jnp.ndarray
    slot_nodes: jnp.ndarray
    slot_partners: jnp.ndarray
    slot_stores: jnp.ndarray
    slot_breakable: jnp.ndarray
    slot_pass: jnp.ndarray
    xfe_rows: jnp.ndarray
    element_stiffness: jnp.ndarray
    enrichment: Enrichment
    kinds: jnp.ndarray
    mass: tuple
    load: tuple
    free: tuple
    velocity: tuple
    critical_dt: jnp.ndarray
    rule: BreakingRule = HardBreaking()
    schedule: Schedule | None = None
    fixed_pass: int | None = eqx.field(static=True, default=None)

    def _full_force(self) -> PDForce:
        """The PD force over the whole lattice (its bonds, s_c and rule; the slots step its PD nodes' bonds)."""
        return PDForce(bonds=self.bonds, s_c=self.s_c, horizon=self.horizon,
                       rows=jnp.ones(self.kinds.shape, self.dtype), rule=self.rule)

    def _pd(self, u, history, update: bool):
        """``(force (2, ny, nx) (N), history)``: the PD nodes' bond forces, bonds broken first
        (``update``) or held as they are."""
        slots = (self.slot_nodes, self.slot_partners, self.slot_breakable)
        size = self.slot_pass if self.fixed_pass is None else self.fixed_pass
        force, slots = slot_forces(self._full_force(), u, history.slots, slots, size, update)
        return force, SlotHistory(history.lattice, slots, history.stores)

    def _xfe(self, dofs):
        return stiffness_action(dofs[0], dofs[1], self.element_stiffness, self.enrichment, self.xfe_rows)

    def internal_force(self, dofs, history):
        """``(forces, history)``: −K d (N) on both dof blocks, bonds broken first."""
        f_pd, history = self._pd(dofs[0], history, update=True)
        k_u, k_a = self._xfe(dofs)
        return (f_pd - k_u, -k_a), history

    def stiffness(self, dofs, history):
        """K d (N) with the bond state of ``history`` held fixed."""
        f_pd, _ = self._pd(dofs[0], history, update=False)
        k_u, k_a = self._xfe(dofs)
        return k_u - f_pd, k_a

    def elastic_energy(self, dofs, history) -> jnp.ndarray:
        """Elastic energy (J): the PD nodes' share of the bond energies plus the XFE nodes' share of
        the element energies, as :meth:`~jaxpd.coupling.CoupledModel.elastic_energy`."""
        pd = (self.kinds == REGIONS["pd"]) | (self.kinds == REGIONS["coupling_pd"])
        bonds = self._full_force().energy(dofs[0], self.bond_history(history), nodes=pd.astype(self.dtype))
        return bonds + xfe_energy(dofs[0], dofs[1], self.element_stiffness, self.enrichment, self.xfe_rows)

    def damage(self, history) -> jnp.ndarray:
        """Damage φ ``(ny, nx)`` over the whole family: PD nodes and every node that once was PD."""
        return self._full_force().damage(self.bond_history(history))

    def n_broken(self, history) -> jnp.ndarray:
        return self._full_force().n_broken(self.bond_history(history))

    def bond_history(self, history) -> jnp.ndarray:
        """The whole lattice's history ``(n_off, ny+2P, nx+2P)`` (:meth:`pd_window`'s), the slots'
        bonds in their places."""
        return history.merged()

    def slotted(self, lattice_history) -> SlotHistory:
        """The model's history from a whole lattice's ``(n_off, ny+2P, nx+2P)``: its slots read out."""
        return _read_slots(jnp.asarray(lattice_history), self.slot_stores, self.rule.broken(self.dtype))

    def grid_displacement(self, dofs) -> jnp.ndarray:
        """Nodal displacement ``(..., 2, ny, nx)`` (m): the standard dofs (ψ_i(x_i) = 0)."""
        return dofs[0]

    def with_parameters(self, *, E=None, s_c=None, G_c=None, load_scale=None) -> "AdaptiveModel":
        force, material = self._full_force().with_parameters(self.material, E=E, s_c=s_c, G_c=G_c)
        model = self if E is None else self._scale_elements(E)
        model = eqx.tree_at(lambda m: (m.bonds, m.s_c, m.material), model, (force.bonds, force.s_c, material))
        return model if load_scale is None else scale_loads(model, load_scale)

    def parameters(self) -> dict:
        return dict(E=self.material.E, s_c=self.s_c, G_c=self.material.G_c)

    def pd_window(self):
        """The whole lattice's bonds (every bond that may ever be PD), from node (0, 0)."""
        return self._full_force(), (0, 0)

    def with_breaking_rule(self, rule, history):
        _, lattice = self._full_force().with_rule(rule, self.bond_history(history))
        model = eqx.tree_at(lambda m: m.rule, self, rule)
        return model, model.slotted(lattice)

    def _n_bonds(self) -> int:
        """The family bonds with a PD end (each once)."""
        stores = np.asarray(self.slot_stores)
        bonds = np.asarray(self.bonds.family).reshape(-1)
        return int(bonds[np.unique(stores[stores < bonds.size])].sum())

    def region(self) -> np.ndarray:
        return np.asarray(self.kinds, np.int8)

    def counts(self) -> dict:
        kinds = self.region()
        pd = int(np.isin(kinds, (REGIONS["pd"], REGIONS["coupling_pd"])).sum())
        return dict(n_bonds=self._n_bonds(), n_pd_nodes=pd,
                    n_xfe_nodes=int(np.isin(kinds, (REGIONS["xfe"], REGIONS["coupling_xfe"])).sum()),
                    n_cut_elements=cut_elements(self.enrichment))
