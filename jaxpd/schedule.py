"""Loads and prescribed velocities that vary in time, as arrays (so they can be vmapped and
differentiated): each is a fixed nodal pattern times a piecewise-linear amplitude a(t).

The paper's loads are steps (constant from t = 0); a model keeps those in its ``load`` and
``velocity`` fields and has no schedule, so their arithmetic is exactly the step load's.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp


class TimeTable(eqx.Module):
    """``k`` piecewise-linear amplitudes a_k(t) (dimensionless), held at their first value before
    ``times[:, 0]`` and at their last value after ``times[:, -1]``.

    - ``times``: ``(k, n)`` s, increasing along each row; ``values``: ``(k, n)``.
    """

    times: jnp.ndarray
    values: jnp.ndarray

    def __call__(self, t) -> jnp.ndarray:
        """``(k,)`` amplitudes at time ``t`` (s)."""
        return jax.vmap(lambda ts, vs: jnp.interp(t, ts, vs))(self.times, self.values)


def _combine(patterns, amplitudes: jnp.ndarray):
    """Σ_k amplitudes[k] · pattern_k for a dof pytree whose leaves are stacked ``(k, ...)``."""
    return jax.tree.map(lambda p: jnp.tensordot(amplitudes.astype(p.dtype), p, axes=1), patterns)


class Schedule(eqx.Module):
    """The timed part of a model's loads (paper loads are steps and need none).

    - ``forces``: dof pytree with leaves ``(k, ...)``: k nodal force patterns (N), or None;
      ``force_amplitude``: their :class:`TimeTable` (k rows).
    - ``velocities``: dof pytree with leaves ``(m, ...)``: m prescribed-velocity patterns (m/s) on
      dofs that are not free, or None; ``velocity_amplitude``: their :class:`TimeTable`.
    """

    forces: object = None
    force_amplitude: TimeTable | None = None
    velocities: object = None
    velocity_amplitude: TimeTable | None = None

    def force(self, t):
        """The timed nodal forces at ``t`` (N), a dof pytree, or None."""
        return None if self.forces is None else _combine(self.forces, self.force_amplitude(t))

    def velocity(self, t):
        """The timed prescribed velocities at ``t`` (m/s), or None."""
        return None if self.velocities is None else _combine(self.velocities, self.velocity_amplitude(t))

    def scaled(self, factor) -> "Schedule":
        """The schedule with its forces times ``factor`` (the velocities kept)."""
        if self.forces is None:
            return self
        return eqx.tree_at(lambda s: s.forces, self, jax.tree.map(lambda p: p * factor, self.forces))
