"""Time integration: explicit central-difference Newmark as an ``(init, step)`` pair, and a
jitted ``lax.scan`` that advances a state by a chunk of steps."""

from __future__ import annotations

from functools import partial

import equinox as eqx
import jax
import jax.numpy as jnp


class State(eqx.Module):
    """The state of a run.

    - ``u``, ``v``, ``a``: displacement (m), velocity (m/s), acceleration (m/s²): ``(2, ny, nx)``
      for a PD model, a pytree of dof blocks for others (e.g. XFEM: standard and enriched dofs).
    - ``bonds``: bond history (see :mod:`jaxpd.breaking`).
    - ``t``: time (s); ``step``: steps taken.
    - ``failed_step``: first step that was not :func:`healthy` (unstable), −1 while the run is healthy.
    """

    u: jnp.ndarray
    v: jnp.ndarray
    a: jnp.ndarray
    bonds: jnp.ndarray
    t: jnp.ndarray
    step: jnp.ndarray
    failed_step: jnp.ndarray


def tree_apply(fn, *trees):
    """``fn`` applied leaf by leaf to dof pytrees of one structure."""
    return jax.tree.map(fn, *trees)


def _acceleration(model, u, history):
    force, history = model.internal_force(u, history)
    return tree_apply(lambda f, load, free, inv: free * (f + load) * inv, force, model.load, model.free,
                 model.inverse_mass), history


def healthy(model, v) -> jnp.ndarray:
    """Whether every dof speed of the velocities ``v`` is below the bar wave speed sqrt(E/ρ) (m/s).

    A particle speed v means a strain of about v/c: a stable small-strain run stays far below
    it, while an unstable one passes it within a few steps, long before its numbers overflow
    (a NaN or inf fails the test too).
    """
    limit = jnp.sqrt(model.material.E / model.material.rho)
    peak = jnp.max(jnp.stack([jnp.max(jnp.abs(leaf), initial=0.0) for leaf in jax.tree.leaves(v)]))
    return peak < limit


@eqx.filter_jit
def initial_state(model, history, u0=None) -> State:
    """State at t = 0: ``u0`` (default 0), prescribed velocities, a0 = M⁻¹(F − K u0)."""
    u0 = tree_apply(jnp.zeros_like, model.mass) if u0 is None else tree_apply(lambda x: jnp.asarray(x, model.dtype), u0)
    a0, history = _acceleration(model, u0, history)
    return State(
        u=u0,
        v=tree_apply(lambda free, vel: (1 - free) * vel, model.free, model.velocity),
        a=a0,
        bonds=history,
        t=jnp.zeros((), model.dtype),
        step=jnp.zeros((), jnp.int32),
        failed_step=jnp.full((), -1, jnp.int32),
    )


def central_difference_step(model, state: State, dt) -> State:
    """One explicit central-difference (Newmark β = 0, γ = ½) step of size ``dt`` (s)."""
    u = tree_apply(lambda u, v, a: u + dt * v + (0.5 * dt * dt) * a, state.u, state.v, state.a)
    a, history = _acceleration(model, u, state.bonds)
    v = tree_apply(lambda v, a0, a1: v + (0.5 * dt) * (a0 + a1), state.v, state.a, a)
    step = state.step + 1
    failed = jnp.where((state.failed_step < 0) & ~healthy(model, v), step, state.failed_step)
    return State(u=u, v=v, a=a, bonds=history, t=state.t + dt, step=step, failed_step=failed)


@partial(jax.jit, static_argnames="n_steps")
def advance(model, state: State, dt, n_steps: int) -> State:
    """Advance ``state`` by ``n_steps`` central-difference steps of ``dt`` (s) in one ``lax.scan``."""

    def body(s, _):
        return central_difference_step(model, s, dt), None

    return jax.lax.scan(body, state, None, length=n_steps)[0]
