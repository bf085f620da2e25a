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


def damage(model, history: jnp.ndarray) -> jnp.ndarray:
    """Damage φ per node ``(ny, nx)``, equal to ``model.damage(history)``.

    The per-offset weights are taken with ``jnp.split`` rather than indexing, whose transpose
    would build one full ``(n_off, ny+2P, nx+2P)`` cotangent per offset: this keeps the
    reverse-mode memory of the observable at a few bond arrays.
    """
    pd, b = model.pd, model.pd.bonds
    weights = pd.rule.weight(history, pd.s_c, b.stiffness.dtype) * b.family
    intact = 0.0
    for w, (di, dj) in zip(jnp.split(weights, b.n_offsets), b.offsets):
        intact = intact + b.interior(w[0]) + b.reaction(w[0], di, dj)
    n_family = b.n_family()
    return jnp.where(n_family > 0, 1.0 - intact / jnp.maximum(n_family, 1), 0.0)


def tip_observable(lattice: Lattice, crack: Segment) -> Callable:
    """``observable(model, state)`` for :func:`observe_run`: :func:`soft_tip_x` (m) of the state's damage."""

    def observable(model, state: State) -> jnp.ndarray:
        return soft_tip_x(damage(model, state.bonds), lattice, crack)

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


def checkpoint_levels(n: int) -> tuple[int, ...]:
    """Scan lengths of the nested checkpointed scans over ``n`` steps: ``n``'s prime factors with
    pairs of 2s merged into 4s (same Σ, one level fewer), ascending; their product is ``n``.

    Reverse mode then stores Σ levels states instead of ``n`` and recomputes the forward
    pass once per level. ``(n,)`` for a prime ``n``; ``()`` for ``n = 1``.
    """
    factors, k, rest = [], 2, n
    while k * k <= rest:
        while rest % k == 0:
            factors.append(k)
            rest //= k
        k += 1
    if rest > 1:
        factors.append(rest)
    twos = factors.count(2)
    return tuple(sorted([4] * (twos // 2) + [2] * (twos % 2) + [f for f in factors if f != 2]))


def _nested_scan(body: Callable, carry, levels: tuple[int, ...], checkpoint: bool):
    """Apply ``body: carry -> (carry, y)`` ``prod(levels)`` times; ``ys`` stacked to ``(prod(levels), ...)``.

    With ``checkpoint`` every level's body is rematerialised (``jax.checkpoint``), so reverse
    mode keeps only each level's input carries.
    """
    leaf = jax.checkpoint(body) if checkpoint else body
    if len(levels) <= 1:
        return jax.lax.scan(lambda c, _: leaf(c), carry, None, length=levels[0] if levels else 1)
    inner = lambda c: _nested_scan(body, c, levels[1:], checkpoint)  # noqa: E731
    inner = jax.checkpoint(inner) if checkpoint else inner
    carry, ys = jax.lax.scan(lambda c, _: inner(c), carry, None, length=levels[0])
    return carry, jax.tree_util.tree_map(lambda y: y.reshape((-1,) + y.shape[2:]), ys)


def observe_run(model, state: State, dt, n_dumps: int, steps_per_dump: int, observable: Callable,
                *, checkpoint: bool = True) -> jnp.ndarray:
    """Run ``n_dumps * steps_per_dump`` steps and return ``observable(model, state)`` (an array or
    a pytree of arrays) at t = 0 and after every dump, stacked to ``(n_dumps + 1, ...)``.

    Differentiable in everything ``model`` holds. Forward mode (``jax.jvp``) needs memory
    independent of the number of steps. For reverse mode ``checkpoint`` nests the scans over
    dumps and over the steps of a dump along :func:`checkpoint_levels` and rematerialises every
    level: memory ∝ Σ levels states (22 for 20 dumps × 80 steps instead of 1600 steps' residuals)
    at the cost of one extra forward pass per level.
    """

    def step(s):
        return central_difference_step(model, s, dt), None

    def chunk(s):
        s = _nested_scan(step, s, checkpoint_levels(steps_per_dump), checkpoint)[0]
        return s, observable(model, s)

    _, values = _nested_scan(chunk, state, checkpoint_levels(n_dumps), checkpoint)
    first = observable(model, state)
    return jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a[None], b]), first, values)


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
