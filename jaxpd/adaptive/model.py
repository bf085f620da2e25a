"""The adaptive XFE/PD model: XFE elements over the whole lattice, PD bonds evaluated in a few
fixed-size windows that the host moves between chunks (the paper's §7 future work, "adaptive
divisions of XFE and PD regions"; docs/adaptive.md).

Every array has a fixed capacity, so one compiled step serves a whole run whatever the region:

* the bond history covers the whole lattice ``(n_off, ny+2P, nx+2P)`` (as in pure PD): a bond
  broken while its ends were PD stays broken when they turn XFE, and the damage of a converted
  wake stays in the damage map;
* ``K`` windows of ``(Hw, Ww)`` nodes each, at origins that are data, hold the PD nodes; each
  window's family is the bonds with an end among its own PD nodes (the other end may be an XFE
  node or another window's PD node), and only its own PD rows get the force (paper Eq. 31);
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

from jaxpd.materials import Material
from jaxpd.model import REGIONS, scale_loads
from jaxpd.pd.bonds import BondFamily
from jaxpd.pd.breaking import BreakingRule, HardBreaking
from jaxpd.pd.force import PDForce
from jaxpd.schedule import Schedule
from jaxpd.xfem.enrichment import Enrichment, stiffness_action
from jaxpd.xfem.model import AbstractLumpedModel, cut_elements


class AdaptiveModel(AbstractLumpedModel):
    """XFEM everywhere, PD in movable windows (final). Built and rebuilt on the host by
    :class:`jaxpd.adaptive.AdaptiveDivision`.

    **Fields**

    - ``material``; ``bonds``: the whole lattice's :class:`~jaxpd.pd.BondFamily` (its ``family``
      and ``breakable`` cover every node: damage and broken counts are taken over it).
    - ``s_c``, ``horizon`` (m), ``rule``: as :class:`~jaxpd.pd.PDForce`.
    - ``window_shape``: static ``(Hw, Ww)`` nodes of every window; ``origins`` ``(K, 2)`` int32, the
      lattice row and column of each window's first node; ``n_active`` () int32: the windows that
      hold PD nodes, which come first (the others are not visited).
    - ``window_family``, ``window_breakable``: ``(K, n_off, Hw+2P, Ww+2P)`` bool, the bonds each
      window evaluates; ``window_rows``: ``(K, Hw, Ww)`` 0/1, its own PD nodes.
    - ``xfe_rows``: ``(ny, nx)`` 0/1, the XFE nodes (standard rows kept); ``element_stiffness``
      ``(8, 8)`` (N/m); ``enrichment`` (``standard_mask`` = the XFE elements).
    - ``kinds``: ``(ny, nx)`` int8 region ids (:data:`~jaxpd.model.REGIONS`).
    - ``mass`` (kg), ``load`` (N), ``free``, ``velocity`` (m/s): pairs like the dofs;
      ``critical_dt`` (s); ``schedule``.
    """

    material: Material
    bonds: BondFamily
    s_c: jnp.ndarray
    horizon: jnp.ndarray
    window_shape: tuple[int, int] = eqx.field(static=True)
    origins: jnp.ndarray
    n_active: jnp.ndarray
    window_family: jnp.ndarray
    window_breakable: jnp.ndarray
    window_rows: jnp.ndarray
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

    def _full_force(self) -> PDForce:
        """The PD force over the whole lattice (for damage, counts and the bond table; never stepped)."""
        return PDForce(bonds=self.bonds, s_c=self.s_c, horizon=self.horizon,
                       rows=jnp.ones(self.kinds.shape, self.dtype), rule=self.rule)

    def _window_force(self, family, breakable, rows) -> PDForce:
        """The PD force of one window from its ``family``, ``breakable`` ``(n_off, Hw+2P, Ww+2P)``
        and own ``rows`` ``(Hw, Ww)``."""
        b = self.bonds
        bonds = BondFamily(offsets=b.offsets, halo=b.halo, unit=b.unit, length=b.length, stiffness=b.stiffness,
                           family=family, breakable=breakable)
        return PDForce(bonds=bonds, s_c=self.s_c, horizon=self.horizon, rows=rows, rule=self.rule)

    def _windows(self, u, history, update: bool):
        """``(force (2, ny, nx) (N), history (n_off, ny+2P, nx+2P))``: the bond forces of every
        window added to zeros, and the history after breaking (``update``) or as it was.

        The first ``n_active`` windows, those holding PD nodes, are visited one after another by a
        ``lax.fori_loop`` (one window body to compile, whatever K; its trip count is data, so the
        program does not change when the region needs fewer windows, and the empty ones cost
        nothing). Each visit runs in a ``lax.cond`` on the window holding a PD node, which
        always holds for a visited window: the cond keeps the window's bond loop a computation
        of its own. The cond's operands are the window's own slices (displacement,
        history, family, breakable, rows), cut out before it and written back after it: as
        buffers of their own they keep the bond loop as fast as a static window's (a slice at a
        traced index fused into every offset's arithmetic made it about 4x slower), and XLA
        updates the whole-lattice arrays in place instead of copying them through the branches."""
        hw, ww = self.window_shape
        p = self.bonds.halo
        broken = self.rule.initial(jnp.zeros((), bool), self.dtype)

        def visit(k, carry):
            total, history = carry
            at = (jnp.zeros((), self.origins.dtype), self.origins[k, 0], self.origins[k, 1])
            own = [jax.lax.dynamic_index_in_dim(a, k, keepdims=False)
                   for a in (self.window_family, self.window_breakable, self.window_rows)]

            def window(h_w, u_w, family, breakable, rows):
                force = self._window_force(family, breakable, rows)
                f_w, h_new = force.padded_forces(force.bonds.pad(u_w), jnp.where(family, h_w, broken), update)
                return f_w, jnp.where(family, h_new, h_w)

            def idle(h_w, *_):
                return jnp.zeros((2, hw, ww), u.dtype), h_w

            h_w = jax.lax.dynamic_slice(history, at, (history.shape[0], hw + 2 * p, ww + 2 * p))
            u_w = jax.lax.dynamic_slice(u, at, (2, hw, ww))
            f_w, h_w = jax.lax.cond(own[2].any(), window, idle, h_w, u_w, *own)
            if update:
                history = jax.lax.dynamic_update_slice(history, h_w, at)
            total = jax.lax.dynamic_update_slice(total, jax.lax.dynamic_slice(total, at, (2, hw, ww)) + f_w, at)
            return total, history

        return jax.lax.fori_loop(0, self.n_active, visit, (jnp.zeros_like(u), history))

    def _xfe(self, dofs):
        return stiffness_action(dofs[0], dofs[1], self.element_stiffness, self.enrichment, self.xfe_rows)

    def internal_force(self, dofs, history):
        """``(forces, history)``: −K d (N) on both dof blocks, bonds broken first."""
        f_pd, history = self._windows(dofs[0], history, update=True)
        k_u, k_a = self._xfe(dofs)
        return (f_pd - k_u, -k_a), history

    def stiffness(self, dofs, history):
        """K d (N) with the bond state of ``history`` held fixed."""
        f_pd, _ = self._windows(dofs[0], history, update=False)
        k_u, k_a = self._xfe(dofs)
        return k_u - f_pd, k_a

    def damage(self, history) -> jnp.ndarray:
        """Damage φ ``(ny, nx)`` over the whole family: PD nodes and every node that once was PD."""
        return self._full_force().damage(history)

    def n_broken(self, history) -> jnp.ndarray:
        return self._full_force().n_broken(history)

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
        force, history = self._full_force().with_rule(rule, history)
        return eqx.tree_at(lambda m: m.rule, self, rule), history

    def region(self) -> np.ndarray:
        return np.asarray(self.kinds, np.int8)

    def counts(self) -> dict:
        kinds = self.region()
        pd = int(np.isin(kinds, (REGIONS["pd"], REGIONS["coupling_pd"])).sum())
        return dict(n_bonds=int(np.asarray(self.window_family).sum()), n_pd_nodes=pd,
                    n_xfe_nodes=int(np.isin(kinds, (REGIONS["xfe"], REGIONS["coupling_xfe"])).sum()),
                    n_cut_elements=cut_elements(self.enrichment))
