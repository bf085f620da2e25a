"""Bond-based PMB peridynamics on the lattice: internal force, energy and damage."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from jaxpd.checks import require_shape
from jaxpd.materials import Material
from jaxpd.model import fracture_parameters
from jaxpd.pd.bonds import BondFamily
from jaxpd.pd.breaking import BreakingRule, HardBreaking


class PDForce(eqx.Module):
    """The PD internal force of a lattice (linearised PMB bonds, paper Eqs. 2, 9–10).

    The bond stretch is linearised, s = e·η/|ξ|, so the force is exactly the paper's stiffness
    product K u (Eq. 10) while a bond is intact; this keeps the explicit and the implicit
    schemes consistent and the discrete energy exact.

    **Fields**

    - ``bonds``: the :class:`~jaxpd.pd.BondFamily`.
    - ``s_c``: critical stretch (scalar array).
    - ``horizon``: δ (m, scalar array), which ties s_c to G_c (:func:`~jaxpd.materials.critical_stretch`).
    - ``rows``: ``(ny, nx)`` 0/1 array, nodes that receive bond forces (PD rows; all 1 in a
      pure-PD model, 0 for XFE nodes in a coupled one: only the PD node's row gets the force).
    - ``rule``: the :class:`~jaxpd.pd.BreakingRule`.
    """

    bonds: BondFamily
    s_c: jnp.ndarray
    horizon: jnp.ndarray
    rows: jnp.ndarray
    rule: BreakingRule = HardBreaking()

    def __call__(self, u: jnp.ndarray, history: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
        """Nodal bond forces ``(2, ny, nx)`` (N) at displacement ``u`` ``(2, ny, nx)`` (m).

        Bonds are broken first (with the stretch at ``u``), then the force is summed over the
        surviving ones. Returns ``(force, new_history)``.
        """
        return self.padded_forces(self.bonds.pad(u), history, update=True)

    def with_parameters(self, material: Material, *, E=None, s_c=None, G_c=None) -> tuple["PDForce", Material]:
        """``(force, material)`` at Young's modulus ``E`` (Pa; the bond stiffness c0 ∝ E scales),
        critical stretch ``s_c`` or fracture energy ``G_c`` (J/m²), with the material's E and G_c
        kept consistent (:func:`~jaxpd.model.fracture_parameters`)."""
        new_material, new_s_c = fracture_parameters(material, self.s_c, self.horizon, E=E, s_c=s_c, G_c=G_c)
        force = self
        if E is not None:
            ratio = jnp.asarray(E, self.bonds.stiffness.dtype) / jnp.asarray(material.E, self.bonds.stiffness.dtype)
            force = eqx.tree_at(lambda f: f.bonds.stiffness, force, self.bonds.stiffness * ratio)
        if new_s_c is not self.s_c:
            force = eqx.tree_at(lambda f: f.s_c, force, jnp.asarray(new_s_c, self.s_c.dtype))
        return force, new_material

    def with_rule(self, rule: BreakingRule, history) -> tuple["PDForce", jnp.ndarray]:
        """``(force, history)`` with breaking ``rule``; the bonds intact in ``history`` start intact."""
        intact = np.asarray(self.weights(history)) > 0.5
        return eqx.tree_at(lambda f: f.rule, self, rule), rule.initial(intact, self.bonds.stiffness.dtype)

    def frozen(self, u: jnp.ndarray, history: jnp.ndarray) -> jnp.ndarray:
        """Bond forces ``(2, ny, nx)`` (N) with the bond weights of ``history`` held fixed: −K u,
        linear in ``u`` (for Krylov solves and stiffness probes)."""
        return self.padded_forces(self.bonds.pad(u), history, update=False)[0]

    def padded_forces(self, up: jnp.ndarray, history: jnp.ndarray, update: bool):
        """``(force (2, ny, nx) (N), history)`` from the displacement ``up`` already padded by 2P
        (:meth:`BondFamily.pad`, or a slab with its neighbours' columns: :mod:`jaxpd.pd.slabs`)."""
        b = self.bonds

        def bond(n, force):
            di, dj = b.offsets[n]
            s = b.stretch(up, n)
            h = self.rule.update(history[n], s, self.s_c, b.breakable[n]) if update else history[n]
            w = self.rule.weight(h, self.s_c, up.dtype)
            f = (b.stiffness[n] * s * w)[None] * b.unit[n][:, None, None]
            return force + b.interior(f) - b.reaction(f, di, dj), (h if update else None)

        zero = jnp.zeros_like(b.interior(b.interior(up)))  # (2, ny, nx): 2P off each side
        force, new_history = b.fold(bond, zero, history if update else None)
        return force * self.rows, (new_history if update else history)

    def energy(self, u: jnp.ndarray, history: jnp.ndarray, nodes: jnp.ndarray | None = None) -> jnp.ndarray:
        """Elastic energy ½ Σ_bonds c0 V_k V_j β s² |ξ| (J) of the intact bonds (no breaking).

        ``nodes``: optional ``(ny, nx)`` 0/1, the nodes whose share is wanted: each bond's energy
        is split evenly between its two ends, so a bond with one end in ``nodes`` counts half (the
        PD side of a coupled plate, docs/adaptive.md)."""
        up = self.bonds.pad(u)
        if nodes is None:
            return self.padded_energy(up, history)
        require_shape("nodes", nodes, u.shape[1:])
        return self.padded_energy(up, history, ends=self.bonds.pad(jnp.asarray(nodes, u.dtype)[None]))

    def padded_energy(self, up: jnp.ndarray, history: jnp.ndarray, owned: jnp.ndarray | None = None,
                      ends: jnp.ndarray | None = None) -> jnp.ndarray:
        """:meth:`energy` from a displacement padded by 2P; ``owned``, an optional 0/1 mask
        ``(ny+2P, nx+2P)``, keeps the bonds of some owners only (a slab's own columns); ``ends``, an
        optional 0/1 mask ``(1, ny+4P, nx+4P)`` padded like ``up``, weighs each bond by the mean of
        its two ends' values (:meth:`energy`'s ``nodes``)."""
        b = self.bonds

        def bond(n, total):
            s = b.stretch(up, n)
            w = self.rule.weight(history[n], self.s_c, up.dtype)
            if owned is not None:
                w = w * owned
            if ends is not None:
                at_k, at_j = b.ends(ends, n)
                w = w * (0.5 * (at_k[0] + at_j[0]))
            return total + 0.5 * b.stiffness[n] * b.length[n] * jnp.sum(w * s * s), None

        return b.fold(bond, jnp.zeros((), up.dtype))[0]

    def weights(self, history: jnp.ndarray) -> jnp.ndarray:
        """Bond weights μ ``(n_off, ny+2P, nx+2P)``, zero outside the family (one elementwise pass
        over the whole history, so reverse mode builds no per-offset cotangents)."""
        return self.rule.weight(history, self.s_c, self.bonds.stiffness.dtype) * self.bonds.family

    def n_broken(self, history: jnp.ndarray) -> jnp.ndarray:
        """Number of broken family bonds (pre-crack included), Σ (1 − μ)."""
        return jnp.sum(self.bonds.family) - jnp.sum(self.weights(history))

    def damage(self, history: jnp.ndarray) -> jnp.ndarray:
        """Damage φ = 1 − (intact bonds)/(family bonds) per node ``(ny, nx)`` (paper Eq. 8)."""
        b = self.bonds
        intact = b.count(self.weights(history))
        n_family = b.n_family()
        return jnp.where(n_family > 0, 1.0 - intact / jnp.maximum(n_family, 1), 0.0)
