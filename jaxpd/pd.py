"""Bond-based PMB peridynamics on the lattice: internal force, energy and damage."""

from __future__ import annotations

import equinox as eqx
import jax.numpy as jnp

from jaxpd.bonds import BondFamily
from jaxpd.breaking import BreakingRule, HardBreaking


class PDForce(eqx.Module):
    """The PD internal force of a lattice (linearised PMB bonds, paper Eqs. 2, 9–10).

    The bond stretch is linearised, s = e·η/|ξ|, so the force is exactly the paper's stiffness
    product K u (Eq. 10) while a bond is intact; this keeps the explicit and the implicit
    schemes consistent and the discrete energy exact.

    **Fields**

    - ``bonds``: the :class:`~jaxpd.bonds.BondFamily`.
    - ``s_c``: critical stretch (scalar array).
    - ``rows``: ``(ny, nx)`` 0/1 array, nodes that receive bond forces (PD rows; all 1 in a
      pure-PD model, 0 for XFE nodes in a coupled one: only the PD node's row gets the force).
    - ``rule``: the :class:`~jaxpd.breaking.BreakingRule`.
    """

    bonds: BondFamily
    s_c: jnp.ndarray
    rows: jnp.ndarray
    rule: BreakingRule = HardBreaking()

    def __call__(self, u: jnp.ndarray, history: jnp.ndarray) -> tuple[jnp.ndarray, jnp.ndarray]:
        """Nodal bond forces ``(2, ny, nx)`` (N) at displacement ``u`` ``(2, ny, nx)`` (m).

        Bonds are broken first (with the stretch at ``u``), then the force is summed over the
        surviving ones. Returns ``(force, new_history)``.
        """
        return self._forces(u, history, update=True)

    def frozen(self, u: jnp.ndarray, history: jnp.ndarray) -> jnp.ndarray:
        """Bond forces ``(2, ny, nx)`` (N) with the bond weights of ``history`` held fixed: −K u,
        linear in ``u`` (for Krylov solves and stiffness probes)."""
        return self._forces(u, history, update=False)[0]

    def _forces(self, u, history, update: bool):
        b = self.bonds
        up = b.pad(u)
        force = jnp.zeros_like(u)
        new_history = []
        for n, (di, dj) in enumerate(b.offsets):
            s = b.stretch(up, n)
            h = self.rule.update(history[n], s, self.s_c, b.breakable[n]) if update else history[n]
            w = self.rule.weight(h, self.s_c, u.dtype)
            new_history.append(h)
            f = (b.stiffness[n] * s * w)[None] * b.unit[n][:, None, None]
            force = force + b.interior(f) - b.reaction(f, di, dj)
        return force * self.rows, (jnp.stack(new_history) if update else history)

    def energy(self, u: jnp.ndarray, history: jnp.ndarray) -> jnp.ndarray:
        """Elastic energy ½ Σ_bonds c0 V_k V_j β s² |ξ| (J) of the intact bonds (no breaking)."""
        b = self.bonds
        up = b.pad(u)
        total = jnp.zeros((), u.dtype)
        for n in range(b.n_offsets):
            s = b.stretch(up, n)
            w = self.rule.weight(history[n], self.s_c, u.dtype)
            total = total + 0.5 * b.stiffness[n] * b.length[n] * jnp.sum(w * s * s)
        return total

    def weights(self, history: jnp.ndarray) -> jnp.ndarray:
        """Bond weights μ ``(n_off, ny+2P, nx+2P)``, zero outside the family."""
        dtype = self.bonds.stiffness.dtype
        return jnp.stack([self.rule.weight(h, self.s_c, dtype) for h in history]) * self.bonds.family

    def n_broken(self, history: jnp.ndarray) -> jnp.ndarray:
        """Number of broken family bonds (pre-crack included), Σ (1 − μ)."""
        return jnp.sum(self.bonds.family) - jnp.sum(self.weights(history))

    def damage(self, history: jnp.ndarray) -> jnp.ndarray:
        """Damage φ = 1 − (intact bonds)/(family bonds) per node ``(ny, nx)`` (paper Eq. 8)."""
        b = self.bonds
        weights = self.weights(history)
        n_family = b.n_family()
        return jnp.where(n_family > 0, 1.0 - b.count(weights) / jnp.maximum(n_family, 1), 0.0)
