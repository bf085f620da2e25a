"""Differentiable runs and crack observables, for gradients with respect to material and load.

With hard breaking the crack position is piecewise constant in s_c; use a relaxed rule
(:class:`~jaxpd.breaking.SigmoidBreaking`) or the straight-through rule
(:class:`~jaxpd.breaking.StraightThroughBreaking`) together with the smooth observables here.
"""

from __future__ import annotations

import functools
import math
from typing import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxpd.geometry import Lattice, Segment
from jaxpd.integrate import State, central_difference_step, initial_state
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
    at the cost of one extra forward pass per level. :func:`observe_run_reverse` needs less.
    """

    def step(s):
        return central_difference_step(model, s, dt), None

    def chunk(s):
        s = _nested_scan(step, s, checkpoint_levels(steps_per_dump), checkpoint)[0]
        return s, observable(model, s)

    _, values = _nested_scan(chunk, state, checkpoint_levels(n_dumps), checkpoint)
    first = observable(model, state)
    return jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a[None], b]), first, values)


def observe_run_reverse(model, history0: jnp.ndarray, dt, n_dumps: int, steps_per_dump: int,
                        observable: Callable, *, snapshots: int) -> jnp.ndarray:
    """:func:`observe_run` from ``initial_state(model, history0)``, for reverse mode (``jax.grad``,
    ``jax.vjp``; ``jax.jvp`` is not supported) with binomial checkpointing.

    The forward pass keeps ``snapshots`` states (≥ 1); the backward pass follows
    :func:`revolve_schedule`, rerunning steps from them, and also reverses the initial state and
    the observables inside its one loop, so no residual outlives a step: memory ≈ ``snapshots``
    states plus one step's reverse pass. 8 snapshots reverse 1600 steps at ≤ 6 runs of each step.
    """
    inputs = jax.tree_util.tree_map(  # integer and bool leaves must enter the custom rule unperturbed
        lambda x: jax.lax.stop_gradient(x) if eqx.is_array(x) and not eqx.is_inexact_array(x) else x,
        (model, history0))
    return _revolve_run(inputs, dt, steps_per_dump, observable, (n_dumps * steps_per_dump, snapshots))


#: Kinds of the backward-pass actions of :func:`revolve_schedule` (``START``: the initial state's adjoint).
ADVANCE, STORE, RESTORE, ADJOINT, START = range(5)


def _sweeps(n: int, free: int) -> int:
    """Fewest forward sweeps t with C(free + t, t) ≥ ``n``: reversing ``n`` steps with ``free`` snapshots."""
    t = 0
    while math.comb(free + t, t) < n:
        t += 1
    return t


@functools.lru_cache(maxsize=16)
def revolve_schedule(n_steps: int, snapshots: int) -> tuple[np.ndarray, np.ndarray]:
    """Binomial checkpointing (Griewank & Walther) of ``n_steps`` steps with ``snapshots`` stored states.

    Returns ``(stores, actions)``: ``stores`` ``(n_steps,)`` int32, the slot in which the forward
    pass keeps state i (the input of step i; −1: none; slot 0 holds state 0), and ``actions``
    ``(n_actions, 2)`` int32 rows ``(kind, argument)`` of the backward pass, which starts with
    the forward pass's slots: ``ADVANCE`` (one step), ``STORE``/``RESTORE`` slot, and ``ADJOINT`` i
    (the adjoint of step i, state i in hand), for i = n_steps − 1 down to 0. With s ≥ 1 free
    slots a stretch of n steps is split after m = max(1, n − C(s − 1 + t, t)) steps
    (t = :func:`_sweeps`), the state there stored and the two parts reversed right first: the
    right part fits s − 1 slots and t sweeps, the left one s slots and t − 1, so no step runs
    more than t + 1 times (forward pass included). One snapshot reruns from state 0 per step.
    """
    if n_steps < 1 or snapshots < 1:
        raise ValueError(f"need n_steps >= 1 and snapshots >= 1, got {n_steps} and {snapshots}")
    actions, here = [], [0]

    def bring(a, slot):
        if here[0] != a:
            actions.append((RESTORE, slot))
            here[0] = a

    def advance(k):
        actions.extend([(ADVANCE, 0)] * k)
        here[0] += k

    def reverse(a, b, slot, free):
        while b - a > 1 and free:  # the left part [a, a + m) reuses the free slots once the right one is done
            m = max(1, b - a - math.comb(len(free) - 1 + _sweeps(b - a, len(free)), len(free) - 1))
            bring(a, slot)
            advance(m)
            actions.append((STORE, free[0]))
            reverse(a + m, b, free[0], free[1:])
            b = a + m
        for i in range(b - 1, a - 1, -1):
            bring(a, slot)
            advance(i - a)
            actions.append((ADJOINT, i))

    reverse(0, n_steps, 0, list(range(1, snapshots)))
    first = next(k for k, (kind, _) in enumerate(actions) if kind == ADJOINT)
    stores = np.full(n_steps, -1, np.int32)
    stores[0], position = 0, 0
    for kind, arg in actions[:first]:
        position += kind == ADVANCE
        if kind == STORE:
            stores[position] = arg
    last = max(np.flatnonzero(stores >= 0))
    start = [(RESTORE, int(stores[last]))] + [(ADVANCE, 0)] * (position - last)
    actions = np.asarray(start + actions[first:], np.int32).reshape(-1, 2)
    stores.flags.writeable = actions.flags.writeable = False  # cached
    return stores, actions


@eqx.filter_custom_vjp
def _revolve_run(inputs, dt, steps_per_dump, observable, schedule):
    """The observables ``(n_dumps + 1, ...)`` of a run from ``inputs = (model, history0)``; reverse
    mode follows :func:`revolve_schedule` ``(*schedule)``, ``schedule = (n_steps, snapshots)``."""
    return _revolve_forward(inputs, dt, steps_per_dump, observable, schedule)[0]


def _revolve_forward(inputs, dt, steps_per_dump, observable, schedule):
    """``(values, slots)``: the observables and the states kept in ``slots`` (stacked, ``(snapshots, ...)``)."""
    model, history0 = inputs
    state = initial_state(model, history0)
    stores = revolve_schedule(*schedule)[0].reshape(-1, steps_per_dump)
    slots = jax.tree_util.tree_map(lambda x: jnp.zeros((schedule[1],) + x.shape, x.dtype), state)

    def step(carry, slot):
        s, slots = carry
        slots = jax.lax.cond(slot >= 0, lambda: _put(slots, slot, s), lambda: slots)
        return (central_difference_step(model, s, dt), slots), None

    def dump(carry, slot_row):
        carry = jax.lax.scan(step, carry, slot_row)[0]
        return carry, observable(model, carry[0])

    (_, slots), values = jax.lax.scan(dump, (state, slots), jnp.asarray(stores))
    first = observable(model, state)
    return jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a[None], b]), first, values), slots


def _put(slots, k, state):
    """``slots`` with ``state`` in slot ``k``."""
    return jax.tree_util.tree_map(lambda b, x: jax.lax.dynamic_update_index_in_dim(b, x, k, 0), slots, state)


def _take(slots, k):
    """The state in slot ``k`` of ``slots``."""
    return jax.tree_util.tree_map(lambda b: jax.lax.dynamic_index_in_dim(b, k, 0, keepdims=False), slots)


def _floats(tree):
    """The floating-point leaves of ``tree`` (others None)."""
    return eqx.filter(tree, eqx.is_inexact_array)


@_revolve_run.def_fwd
def _revolve_fwd(perturbed, inputs, dt, steps_per_dump, observable, schedule):
    return _revolve_forward(inputs, dt, steps_per_dump, observable, schedule)


@_revolve_run.def_bwd
def _revolve_bwd(slots, ct_values, perturbed, inputs, dt, steps_per_dump, observable, schedule):
    """Cotangents of ``(model, history0)`` (floating leaves): the schedule's actions, then
    ``START``, in one ``fori_loop`` (XLA cannot hoist reruns out of it)."""
    model, history0 = inputs
    m_diff, m_rest = eqx.partition(model, eqx.is_inexact_array)
    shapes = jax.eval_shape(lambda: _revolve_forward(inputs, dt, steps_per_dump, observable, schedule)[0])
    ct_values = jax.tree_util.tree_map(lambda v, c: jnp.zeros(v.shape, v.dtype) if c is None else c, shapes,
                                       ct_values, is_leaf=lambda x: x is None)

    def pull(s, ct_s, i, with_value):
        """Cotangents of (model, state i) of step i (and of the observable after it, at a dump)."""
        s_diff, s_rest = eqx.partition(s, eqx.is_inexact_array)

        def f(m_diff, s_diff):
            m = eqx.combine(m_diff, m_rest)
            s1 = central_difference_step(m, eqx.combine(s_diff, s_rest), dt)
            return _floats(s1), (observable(m, s1) if with_value else None)

        ct_o = jax.tree_util.tree_map(lambda c: c[(i + 1) // steps_per_dump], ct_values) if with_value else None
        return jax.vjp(f, m_diff, s_diff)[1]((ct_s, ct_o))

    def adjoint(i, s, ct_s, ct_m):
        g_m, g_s = jax.lax.cond((i + 1) % steps_per_dump == 0, lambda: pull(s, ct_s, i, True),
                                lambda: pull(s, ct_s, i, False))
        return s, g_s, jax.tree_util.tree_map(jnp.add, ct_m, g_m)

    def start(i, s, ct_s, ct_m):
        """Adjoint of the initial state and its observable; the history0 cotangent goes to ``ct_s.bonds``."""
        h_diff, h_rest = eqx.partition(history0, eqx.is_inexact_array)

        def f(m_diff, h_diff):
            m = eqx.combine(m_diff, m_rest)
            s0 = initial_state(m, eqx.combine(h_diff, h_rest))
            return _floats(s0), observable(m, s0)

        g_m, g_h = jax.vjp(f, m_diff, h_diff)[1]((ct_s, jax.tree_util.tree_map(lambda c: c[0], ct_values)))
        ct_s = jax.tree_util.tree_map(jnp.zeros_like, ct_s)
        ct_s = ct_s if g_h is None else eqx.tree_at(lambda c: c.bonds, ct_s, g_h)
        return s, ct_s, jax.tree_util.tree_map(jnp.add, ct_m, g_m)

    branches = [  # indexed by ADVANCE, STORE, RESTORE, ADJOINT, START; slots stay out of them (no copies)
        lambda i, s, ct_s, ct_m: (central_difference_step(model, s, dt), ct_s, ct_m),
        lambda i, *c: c,
        lambda i, *c: c,
        adjoint,
        start,
    ]
    actions = jnp.asarray(np.concatenate([revolve_schedule(*schedule)[1], [[START, 0]]]), jnp.int32)

    def act(k, carry):
        s, slots, ct_s, ct_m = carry
        kind, arg = actions[k, 0], actions[k, 1]
        kept = _take(slots, arg)
        s = jax.tree_util.tree_map(lambda x, y: jnp.where(kind == RESTORE, y, x), s, kept)
        slots = _put(slots, arg, jax.tree_util.tree_map(lambda x, y: jnp.where(kind == STORE, x, y), s, kept))
        s, ct_s, ct_m = jax.lax.switch(kind, branches, arg, s, ct_s, ct_m)
        return s, slots, ct_s, ct_m

    state = _take(slots, 0)
    zeros = jax.tree_util.tree_map(jnp.zeros_like, (m_diff, _floats(state)))
    _, _, ct_s, ct_m = jax.lax.fori_loop(0, actions.shape[0], act, (state, slots, zeros[1], zeros[0]))
    return ct_m, (ct_s.bonds if eqx.is_inexact_array(history0) else None)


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
