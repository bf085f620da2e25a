"""Differentiable runs and smooth crack observables, for gradients with respect to material and load.

With hard breaking the crack position is piecewise constant in s_c; use a relaxed rule
(:class:`~jaxpd.pd.SigmoidBreaking`) or the straight-through rule
(:class:`~jaxpd.pd.StraightThroughBreaking`) together with the smooth observables here.
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from jaxpd.adaptive.model import AdaptiveModel
from jaxpd.checks import require
from jaxpd.geometry import Lattice, Segment
from jaxpd.observe import TIP_THRESHOLD
from jaxpd.solve import (
    AbstractAdjoint, AbstractScheme, BinomialCheckpointAdjoint, CentralDifference, Initial, RecursiveCheckpointAdjoint,
    State, simulate,
)


def tip_observable(lattice: Lattice, crack: Segment) -> Callable:
    """``observable(model, state)`` for :func:`observe_run`: :func:`soft_tip_x` (m) of the state's damage."""

    def observable(model, state: State) -> jnp.ndarray:
        return soft_tip_x(model.damage(state.bonds), lattice, crack)

    return observable


def soft_tip_x(damage: jnp.ndarray, lattice: Lattice, crack: Segment, *, threshold: float = TIP_THRESHOLD,
               width: float = 0.05) -> jnp.ndarray:
    """Smooth crack-tip x position (m) of a crack grown along +x from ``crack``'s end.

    Each node ahead of the tip is cracked with weight w = (σ(z) − σ(z₀))/(1 − σ(z₀)),
    z = (φ − threshold)/width, z₀ its value at φ = 0 (so undamaged nodes weigh exactly 0);
    a column is cracked with probability 1 − Π_rows(1 − w); the tip is the pre-crack end plus
    Δx times the number of cracked columns. On a clean field (φ ∈ {0, 1}) of a crack without
    gaps this is the column count to exp(−(1 − threshold)/width) ≈ 2e-6 Δx per cracked column;
    it is smooth in φ. ``damage``: ``(ny, nx)``.
    """
    x, _ = lattice.coordinates()
    tip = float(crack.end[0])
    ahead = jnp.asarray(x[0] > tip)
    z = (damage - threshold) / width
    # 1 − w = σ(−z)/σ(−z₀), so Π(1 − w) = exp(−Σ (softplus(z) − softplus(z₀))): stable, cheap gradient
    excess = jax.nn.softplus(z) - jax.nn.softplus(jnp.asarray(-threshold / width, damage.dtype))
    column = 1.0 - jnp.exp(-jnp.sum(excess, axis=0))
    return tip + lattice.dx * jnp.sum(jnp.where(ahead, column, 0.0))


def _require_static(model) -> None:
    require(not isinstance(model, AdaptiveModel), "an adaptive model's region moves on the host between chunks: "
            "run it with jaxpd.grad.observe_adaptive (forward mode), not observe_run")


def observe_run(model, state: State, dt, n_dumps: int, steps_per_dump: int, observable: Callable, *,
                scheme: AbstractScheme = CentralDifference(),
                adjoint: AbstractAdjoint = RecursiveCheckpointAdjoint()) -> jnp.ndarray:
    """Run ``n_dumps * steps_per_dump`` steps and return ``observable(model, state)`` (an array or
    a pytree of arrays) at t = 0 and after every dump, stacked to ``(n_dumps + 1, ...)``.

    Differentiable in everything ``model`` holds. Forward mode (``jax.jvp``) needs memory
    independent of the number of steps. For reverse mode the default adjoint nests checkpointed
    scans (:class:`~jaxpd.solve.RecursiveCheckpointAdjoint`); :func:`observe_run_reverse` needs less.
    An adaptive run's region moves on the host: :func:`~jaxpd.grad.observe_adaptive` runs it.
    """
    _require_static(model)
    return simulate(model, state, scheme, dt, n_steps=n_dumps * steps_per_dump, save=observable,
                    save_every=steps_per_dump, save_t0=True, adjoint=adjoint).saved


def observe_run_reverse(model, history0, dt, n_dumps: int, steps_per_dump: int, observable: Callable, *,
                        snapshots: int, scheme: AbstractScheme = CentralDifference()) -> jnp.ndarray:
    """:func:`observe_run` from ``scheme.init(model, history0)``, for reverse mode (``jax.grad``,
    ``jax.vjp``; ``jax.jvp`` is not supported) with binomial checkpointing
    (:class:`~jaxpd.solve.BinomialCheckpointAdjoint` with ``snapshots`` states, the initial one
    rebuilt from the inputs rather than stored).

    The initial state and its observable are built and reversed inside the adjoint's loop
    (:class:`~jaxpd.solve.Initial`), so no residual outlives a step: memory ≈ ``snapshots − 1``
    states plus one step's reverse pass.
    """
    _require_static(model)
    return simulate(model, Initial(history0), scheme, dt, n_steps=n_dumps * steps_per_dump, save=observable,
                    save_every=steps_per_dump, save_t0=True, adjoint=BinomialCheckpointAdjoint(snapshots)).saved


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
