"""Differentiable runs and crack observables, for gradients with respect to material and load.

With hard breaking the crack position is piecewise constant in s_c; use a relaxed rule
(:class:`~jaxpd.breaking.SigmoidBreaking`) or the straight-through rule
(:class:`~jaxpd.breaking.StraightThroughBreaking`) together with the smooth observables here.
"""

from __future__ import annotations

from typing import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxpd.geometry import Lattice, Segment
from jaxpd.integrate import State, central_difference_step
from jaxpd.observe import TIP_THRESHOLD


def with_parameters(model, *, s_c=None, E=None, load_scale=None):
    """A copy of a PD ``model`` with new critical stretch, Young's modulus (Pa) or load scale.

    The bond stiffness scales with E (c0 ∝ E); ``load_scale`` multiplies the external load.
    All three may be traced (jit / vmap / jvp / grad).
    """
    if s_c is not None:
        model = eqx.tree_at(lambda m: m.pd.s_c, model, jnp.asarray(s_c, model.dtype))
    if E is not None:
        ratio = jnp.asarray(E, model.dtype) / model.material.E
        model = eqx.tree_at(lambda m: (m.pd.bonds.stiffness, m.material.E), model,
                            (model.pd.bonds.stiffness * ratio, jnp.asarray(E, model.dtype)))
    if load_scale is not None:
        model = eqx.tree_at(lambda m: m.load, model, model.load * load_scale)
    return model


def soft_tip_x(damage: jnp.ndarray, lattice: Lattice, crack: Segment, *, threshold: float = TIP_THRESHOLD,
               width: float = 0.05) -> jnp.ndarray:
    """Smooth crack-tip x position (m) of a crack grown along +x from ``crack``'s end.

    Each node ahead of the tip is cracked with weight σ((φ − threshold)/width); a column is
    cracked with probability 1 − Π_rows(1 − weight); the tip is the pre-crack end plus Δx times
    the number of cracked columns. Exact (to the column) for a crack that has no gaps, smooth
    in φ. ``damage``: ``(ny, nx)``.
    """
    x, _ = lattice.coordinates()
    tip = float(crack.end[0])
    ahead = jnp.asarray(x[0] > tip)
    cracked = jax.nn.sigmoid((damage - threshold) / width)
    column = 1.0 - jnp.prod(1.0 - cracked, axis=0)
    return tip + lattice.dx * jnp.sum(jnp.where(ahead, column, 0.0))


def observe_run(model, state: State, dt, n_dumps: int, steps_per_dump: int, observable: Callable,
                *, checkpoint: bool = True) -> jnp.ndarray:
    """Run ``n_dumps * steps_per_dump`` steps and return ``observable(model, state)`` at t = 0 and
    after every dump, stacked to ``(n_dumps + 1, ...)``.

    Differentiable in everything ``model`` holds. Forward mode (``jax.jvp``) needs memory
    independent of the number of steps; for reverse mode ``checkpoint`` recomputes each dump's
    steps instead of storing them (memory ∝ n_dumps + steps_per_dump states).
    """

    def chunk(s, _):
        s = jax.lax.scan(lambda c, _: (central_difference_step(model, c, dt), None), s, None,
                         length=steps_per_dump)[0]
        return s, observable(model, s)

    body = jax.checkpoint(chunk) if checkpoint else chunk
    _, values = jax.lax.scan(body, state, None, length=n_dumps)
    first = observable(model, state)
    return jnp.concatenate([first[None], values])


def window_slope(times, values, t_start: float, t_end: float) -> jnp.ndarray:
    """Least-squares slope of ``values`` vs ``times`` over ``t_start <= t <= t_end`` (units/s)."""
    times = np.asarray(times, float)
    mask = (times >= t_start - 1e-15) & (times <= t_end + 1e-15)
    if mask.sum() < 2:
        raise ValueError(f"the window [{t_start}, {t_end}] s must contain at least two dumps")
    t = jnp.asarray(times[mask] - times[mask].mean(), values.dtype)
    v = values[np.flatnonzero(mask)]
    return jnp.sum(t * (v - v.mean())) / jnp.sum(t * t)


def dump_speeds(times, tips) -> jnp.ndarray:
    """Crack speed between consecutive dumps, (x_l − x_{l−1})/(t_l − t_{l−1}), ``(n − 1,)`` (m/s)."""
    return jnp.diff(tips) / jnp.asarray(np.diff(np.asarray(times, float)), tips.dtype)


def reach_time(times, tips, x_target: float, *, width: float) -> jnp.ndarray:
    """Smooth time (s) at which the tip passes ``x_target`` (m): Σ_l Δt σ((x_target − x_l)/width)."""
    times = np.asarray(times, float)
    step = jnp.asarray(np.diff(times), tips.dtype)
    return times[0] + jnp.sum(step * jax.nn.sigmoid((x_target - tips[1:]) / width))
