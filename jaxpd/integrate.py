"""Time integration: explicit central-difference Newmark as an ``(init, step)`` pair, and a
jitted ``lax.scan`` that advances a state by a chunk of steps."""

from __future__ import annotations

from functools import partial

import equinox as eqx
import jax
import jax.numpy as jnp


class State(eqx.Module):
    """The state of a run. Vector fields are ``(2, ny, nx)``.

    - ``u``, ``v``, ``a``: displacement (m), velocity (m/s), acceleration (m/s²).
    - ``bonds``: bond history (see :mod:`jaxpd.breaking`).
    - ``t``: time (s); ``step``: steps taken.
    - ``failed_step``: first step whose state was not finite, −1 while the run is healthy.
    """

    u: jnp.ndarray
    v: jnp.ndarray
    a: jnp.ndarray
    bonds: jnp.ndarray
    t: jnp.ndarray
    step: jnp.ndarray
    failed_step: jnp.ndarray


def _acceleration(model, u, history):
    force, history = model.internal_force(u, history)
    return model.free * (force + model.load) / model.mass, history


def initial_state(model, history, u0=None) -> State:
    """State at t = 0: ``u0`` (default 0), prescribed velocities, a0 = M⁻¹(F − K u0)."""
    u0 = jnp.zeros_like(model.mass) if u0 is None else jnp.asarray(u0, model.dtype)
    a0, history = _acceleration(model, u0, history)
    return State(
        u=u0,
        v=(1 - model.free) * model.velocity,
        a=a0,
        bonds=history,
        t=jnp.zeros((), model.dtype),
        step=jnp.zeros((), jnp.int32),
        failed_step=jnp.full((), -1, jnp.int32),
    )


def central_difference_step(model, state: State, dt) -> State:
    """One explicit central-difference (Newmark β = 0, γ = ½) step of size ``dt`` (s)."""
    u = state.u + dt * state.v + (0.5 * dt * dt) * state.a
    a, history = _acceleration(model, u, state.bonds)
    v = state.v + (0.5 * dt) * (state.a + a)
    step = state.step + 1
    healthy = jnp.isfinite(jnp.sum(a)) & jnp.isfinite(jnp.sum(u))
    failed = jnp.where((state.failed_step < 0) & ~healthy, step, state.failed_step)
    return State(u=u, v=v, a=a, bonds=history, t=state.t + dt, step=step, failed_step=failed)


@partial(jax.jit, static_argnames="n_steps")
def advance(model, state: State, dt, n_steps: int) -> State:
    """Advance ``state`` by ``n_steps`` central-difference steps of ``dt`` (s) in one ``lax.scan``."""

    def body(s, _):
        return central_difference_step(model, s, dt), None

    return jax.lax.scan(body, state, None, length=n_steps)[0]
