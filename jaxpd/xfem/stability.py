"""Critical explicit time step of a lumped-mass system by matrix-free power iteration."""

from __future__ import annotations

from functools import partial
from typing import Callable

import jax
import jax.numpy as jnp


def max_eigenvalue(apply_k: Callable, mass, x0, n_iter: int = 2000) -> jnp.ndarray:
    """Largest eigenvalue (1/s²) of M⁻¹ K by power iteration on M^-1/2 K M^-1/2.

    **Arguments**

    - ``apply_k``: ``x -> K x`` on a pytree of dofs (e.g. displacements (m) to forces (N)).
    - ``mass``: pytree of lumped masses (kg), each leaf broadcastable to the matching leaf of ``x0``;
      dofs with zero mass are left out.
    - ``x0``: starting pytree (random, so it contains the highest mode); ``n_iter``: iterations.

    Returns the Rayleigh quotient xᵀ(M^-1/2 K M^-1/2)x of the ``n_iter + 1``-th normalised
    iterate. It approaches λ_max from below, so the step derived from it is an upper
    estimate; the error falls like 1/n_iter when the top of the spectrum is dense.
    """
    def inv_sqrt(m, x):
        return jnp.broadcast_to(jnp.where(m > 0, 1 / jnp.sqrt(jnp.where(m > 0, m, 1)), 0), x.shape)

    s = jax.tree.map(inv_sqrt, mass, x0)

    def op(x):
        return jax.tree.map(jnp.multiply, s, apply_k(jax.tree.map(jnp.multiply, s, x)))

    def dot(x, y):
        return sum(jnp.vdot(a, b) for a, b in zip(jax.tree.leaves(x), jax.tree.leaves(y)))

    def normalise(x):
        norm = jnp.sqrt(dot(x, x))
        return jax.tree.map(lambda a: a / norm, x)

    def body(_, carry):  # the operator appears once in the program: its compile dominates the cost
        x, _ = carry
        y = op(x)
        return normalise(y), dot(x, y)

    start = normalise(x0)
    _, rayleigh = jax.lax.fori_loop(0, n_iter + 2, body, (start, dot(start, start)))
    return rayleigh


def critical_time_step(apply_k: Callable, mass, x0, n_iter: int = 2000) -> jnp.ndarray:
    """Central-difference stability limit Δt_crit = 2 / sqrt(λ_max(M⁻¹ K)) (s); see :func:`max_eigenvalue`."""
    return 2 / jnp.sqrt(max_eigenvalue(apply_k, mass, x0, n_iter))


@partial(jax.jit, static_argnames="n_iter")
def model_critical_dt(model, history, x0, n_iter: int) -> jnp.ndarray:
    """:func:`critical_time_step` of a model's stiffness action (``model.stiffness(d, history)``,
    bonds held as in ``history``) and lumped ``model.mass`` (s), from the start ``x0`` (a dof pytree).

    One jitted function at module level, with the model and the history as arguments: a
    rebuilt model of the same shapes (a sweep's members, a notebook's rebuild) reuses the
    compiled power iteration instead of compiling it again."""
    return critical_time_step(lambda d: model.stiffness(d, history), model.mass, x0, n_iter)
