"""The state of a run, its start at t = 0, and the health check every scheme applies after a step."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

from jaxpd.model import AbstractModel, tree_apply
from jaxpd.solve.results import RESULTS, all_finite


class State(eqx.Module):
    """The state of a run.

    - ``u``, ``v``, ``a``: displacement (m), velocity (m/s), acceleration (m/s²): ``(2, ny, nx)``
      for a PD model, a pytree of dof blocks for others (e.g. XFEM: standard and enriched dofs).
    - ``bonds``: bond history (see :mod:`jaxpd.pd.breaking`).
    - ``t``: time (s); ``step``: steps taken.
    - ``result``: a :class:`~jaxpd.solve.RESULTS` item, ``successful`` while the run is healthy;
      ``failed_step``: the first step that was not, −1 while it is.
    """

    u: object
    v: object
    a: object
    bonds: object
    t: jnp.ndarray
    step: jnp.ndarray
    failed_step: jnp.ndarray
    result: RESULTS


class Initial(eqx.Module):
    """A start at t = 0 for :func:`~jaxpd.solve.simulate`, built inside it by the scheme's ``init``:
    the bond ``history`` and, optionally, the displacement ``u0`` (m). Lets an adjoint reverse the
    initial state together with the steps (:class:`~jaxpd.solve.BinomialCheckpointAdjoint`)."""

    history: object
    u0: object = None


def acceleration(model: AbstractModel, u, history, t):
    """``(a, history)`` at time ``t`` (s): M⁻¹(F(t) − K u) on the free dofs (0 on prescribed ones),
    bonds broken at ``u`` first."""
    force, history = model.internal_force(u, history)
    return _accelerations(model, force, t), history


def _accelerations(model: AbstractModel, force, t):
    """M⁻¹(F(t) + ``force``) on the free dofs, 0 on prescribed ones (m/s²)."""
    return tree_apply(lambda f, load, free, inv: free * (f + load) * inv, force, model.external_force(t), model.free,
                      model.inverse_mass)


def impose_velocity(model: AbstractModel, u0, v0, t1, dt):
    """``(u1, v1)`` of the prescribed dofs of a velocity that varies in time, over a step of ``dt``
    (s) to ``t1``: v1 = v(t1) and u1 = u0 + Δt (v0 + v1)/2 (exact for the piecewise-linear
    amplitudes of :mod:`jaxpd.schedule`); 0 on free dofs."""
    v1 = tree_apply(lambda free, v: (1 - free) * v, model.free, model.prescribed_velocity(t1))
    u1 = tree_apply(lambda free, u, a, b: (1 - free) * (u + (0.5 * dt) * (a + b)), model.free, u0, v0, v1)
    return u1, v1


def step_outcome(model: AbstractModel, u, v) -> RESULTS:
    """What a step's end state says: ``non_finite`` if any of ``u``, ``v`` is NaN or infinite, else
    ``unstable`` if a dof speed reached the bar wave speed sqrt(E/ρ) (m/s), else ``successful``.

    A particle speed v means a strain of about v/c: a stable small-strain run stays far below
    it, while an unstable one passes it within a few steps, long before its numbers overflow.

    A healthy step is told by one fused test, |v| < c and |u| < ∞ everywhere (both false for
    NaN), and only a failed one is told apart (a ``lax.cond``): 5–11 % off a step of the coupled
    and adaptive models on the CPU against ``isfinite`` and a max per leaf (docs/performance.md).
    """
    limit = jnp.sqrt(model.material.E / model.material.rho)
    healthy = jnp.all(jnp.stack([jnp.all(jnp.abs(leaf) < limit) for leaf in jax.tree.leaves(v)]
                                + [jnp.all(jnp.abs(leaf) < jnp.inf) for leaf in jax.tree.leaves(u)]))

    def failure():
        return RESULTS.where(all_finite((u, v)), RESULTS.unstable, RESULTS.non_finite)

    return jax.lax.cond(healthy, lambda: RESULTS.successful, failure)


@eqx.filter_jit
def initial_state(model: AbstractModel, history, u0=None) -> State:
    """State at t = 0: ``u0`` (default 0), prescribed velocities, a0 = M⁻¹(F − K u0).

    A plate at rest (``u0`` None) has no internal force and breaks no bond (the model contract,
    :meth:`~jaxpd.model.AbstractModel.internal_force`), so a0 = M⁻¹F(0) is formed without the
    force: this program then holds no bond loop, and compiles in a fraction of the time.

    A model whose fixed-capacity tables overflowed starts with ``RESULTS.capacity_overflow``.
    """
    t0 = jnp.zeros((), model.dtype)
    if u0 is None:
        u0 = tree_apply(jnp.zeros_like, model.mass)
        a0 = _accelerations(model, tree_apply(jnp.zeros_like, model.mass), t0)
    else:
        u0 = tree_apply(lambda x: jnp.asarray(x, model.dtype), u0)
        a0, history = acceleration(model, u0, history, t0)
    return State(
        u=u0,
        v=tree_apply(lambda free, vel: (1 - free) * vel, model.free, model.prescribed_velocity(t0)),
        a=a0,
        bonds=history,
        t=t0,
        step=jnp.zeros((), jnp.int32),
        failed_step=jnp.where(model.overflow(), 0, -1).astype(jnp.int32),
        result=RESULTS.where(model.overflow(), RESULTS.capacity_overflow, RESULTS.successful),
    )
