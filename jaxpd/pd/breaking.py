"""Bond-breaking rules, held as model data.

A rule owns the per-bond *history* stored in the state and turns it into the bond weight
μ in [0, 1] used by the force. Histories have shape ``(n_off, ny+2P, nx+2P)``.
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax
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

    def broken(self, dtype) -> jnp.ndarray:
        """The history of a bond that starts broken (a scalar array): where padding and empty
        slots sit, their weight 0."""
        return self.initial(jnp.zeros((), bool), dtype)


class HardBreaking(BreakingRule):
    """Irreversible brittle breaking (paper Eq. 6): μ drops to 0 once s ≥ s_c. History: bool μ."""

    def initial(self, intact, dtype):
        return jnp.asarray(intact, bool)

    def update(self, history, stretch, s_c, breakable):
        return history & ~(breakable & (stretch >= s_c))

    def weight(self, history, s_c, dtype):
        return history.astype(dtype)


#: History value of a bond that starts broken (pre-crack) under a relaxed rule: far above any s_c,
#: finite so that gradients through the sigmoid stay exactly zero instead of NaN.
_BROKEN_STRETCH = 1.0e3


class _MaxStretchRule(BreakingRule):
    """Shared history of the relaxed rules: the largest stretch a bond has seen, s_max."""

    tau: float = 0.05

    def initial(self, intact, dtype):
        return jnp.where(jnp.asarray(intact, bool), 0.0, _BROKEN_STRETCH).astype(dtype)

    def update(self, history, stretch, s_c, breakable):
        return jnp.where(breakable, jnp.maximum(history, stretch), history)


class SigmoidBreaking(_MaxStretchRule):
    """Relaxed breaking μ = σ((s_c − s_max)/(τ s_c)): smooth in s_c, E and the load.

    ``tau`` (dimensionless) sets the width of the transition relative to s_c; μ → the hard rule
    as τ → 0. Bonds that may not break keep s_max = 0, i.e. μ = σ(1/τ) ≈ 1.
    """

    def weight(self, history, s_c, dtype):
        return jax.nn.sigmoid((s_c - history) / (self.tau * s_c)).astype(dtype)


@jax.custom_jvp
def _straight_through(s_c, s_max, tau):
    return (s_max < s_c).astype(s_max.dtype)


@_straight_through.defjvp
def _straight_through_jvp(primals, tangents):
    s_c, s_max, tau = primals
    ds_c, ds_max, _ = tangents
    z = (s_c - s_max) / (tau * s_c)
    slope = jax.nn.sigmoid(z) * (1 - jax.nn.sigmoid(z))
    dz = (ds_c - ds_max) / (tau * s_c) - z * ds_c / s_c
    return _straight_through(s_c, s_max, tau), slope * dz


class StraightThroughBreaking(_MaxStretchRule):
    """Hard breaking forward (μ = 1 until s_max ≥ s_c), the sigmoid's tangent backward.

    Written with ``jax.custom_jvp``, so both ``jax.jvp`` and ``jax.grad`` work.
    """

    def weight(self, history, s_c, dtype):
        s_c = jnp.asarray(s_c, history.dtype)
        return _straight_through(s_c, history, jnp.asarray(self.tau, history.dtype)).astype(dtype)
