"""A minimal explicit central-difference step for XFE verification runs."""

from __future__ import annotations

from typing import Callable

import jax


def explicit_step(state, dt, internal_force: Callable, inverse_mass, external=None):
    """One explicit Newmark (central-difference) step on pytrees of dofs.

    u ← u + Δt v + Δt²/2 a;  a' = M⁻¹ (F_ext − K u);  v ← v + Δt/2 (a + a').

    **Arguments**

    - ``state``: ``(u, v, a)``, displacement (m), velocity (m/s) and acceleration (m/s²) pytrees.
    - ``dt``: time step (s); ``internal_force``: ``u -> K u`` (N).
    - ``inverse_mass``: pytree of 1/m (1/kg) broadcastable to ``u``'s leaves; a zero holds a dof
      (a constraint, when it starts at rest).
    - ``external``: optional pytree of applied forces (N).

    **Returns** the new ``(u, v, a)``.
    """
    u, v, a = state
    u = jax.tree.map(lambda u, v, a: u + dt * v + 0.5 * dt**2 * a, u, v, a)
    f = jax.tree.map(lambda x: -x, internal_force(u))
    if external is not None:
        f = jax.tree.map(lambda x, y: x + y, f, external)
    a_new = jax.tree.map(lambda f, m: f * m, f, inverse_mass)
    v = jax.tree.map(lambda v, a, b: v + 0.5 * dt * (a + b), v, a, a_new)
    return u, v, a_new
