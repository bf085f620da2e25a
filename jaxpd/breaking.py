"""Bond-breaking rules, held as model data.

A rule owns the per-bond *history* stored in the state and turns it into the bond weight
μ in [0, 1] used by the force. Histories have shape ``(n_off, ny+2P, nx+2P)``.
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax.numpy as jnp


class BreakingRule(eqx.Module):
    """A bond-breaking rule: ``initial`` history and one ``step`` of it."""

    @abc.abstractmethod
    def initial(self, intact: jnp.ndarray, dtype) -> jnp.ndarray:
        """History at t = 0 from the bool ``intact`` mask (pre-cracked bonds are False)."""

    @abc.abstractmethod
    def update(self, history, stretch, s_c, breakable):
        """History of one offset after a step with bond ``stretch``.

        ``history``, ``stretch``, ``breakable``: ``(ny+2P, nx+2P)``.
        """

    @abc.abstractmethod
    def weight(self, history, s_c, dtype):
        """Bond weight μ of one offset's ``history``, as ``dtype``."""


class HardBreaking(BreakingRule):
    """Irreversible brittle breaking (paper Eq. 6): μ drops to 0 once s ≥ s_c. History: bool μ."""

    def initial(self, intact, dtype):
        return jnp.asarray(intact, bool)

    def update(self, history, stretch, s_c, breakable):
        return history & ~(breakable & (stretch >= s_c))

    def weight(self, history, s_c, dtype):
        return history.astype(dtype)
