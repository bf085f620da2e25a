"""How :func:`~jaxpd.solve.simulate` loops over steps, and so how reverse mode differentiates it.

- :class:`DirectAdjoint`: a plain ``lax.scan``; forward mode needs no extra memory, reverse mode
  keeps every step's residuals.
- :class:`RecursiveCheckpointAdjoint`: nested scans along :func:`checkpoint_levels`, each level
  rematerialised (``jax.checkpoint``): reverse mode keeps Σ levels states.
- :class:`BinomialCheckpointAdjoint`: binomial (Griewank–Walther "Revolve") checkpointing with a
  fixed number of stored states, reverse mode only, in one custom VJP.

Every adjoint computes the same forward numbers. ``step(args, state, k) -> (state, stats)`` is one
step (``k``: its index in the call) and ``save(args, state)`` the value saved every ``save_every``
steps; ``args`` is the pytree of everything traced that they read (model, scheme, Δt), so that
the functions themselves close over nothing traced.
"""

from __future__ import annotations

import abc
import functools
import math
from typing import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxpd.solve.state import Initial


def _begin(init: Callable, args, start):
    """The state to step from: ``start`` itself, or ``init(args, start)`` for an :class:`Initial`."""
    return init(args, start) if isinstance(start, Initial) else start


def _with_first(first, saved):
    """``saved`` with ``first`` (the value at the start, or None) put in front."""
    return saved if first is None else jax.tree.map(lambda a, b: jnp.concatenate([a[None], b]), first, saved)


def _chunks(step: Callable, init: Callable, args, start, n_steps: int, save_every: int, save, save_t0: bool,
            scan: Callable):
    """``(state, saved, stats)`` of ``n_steps`` steps from ``start`` with ``save`` after every
    ``save_every`` (and at the start if ``save_t0``), looping with ``scan(body, carry, xs)``
    (``lax.scan``'s signature)."""
    state = _begin(init, args, start)
    ks = jnp.arange(n_steps, dtype=jnp.int32)
    if save is None:
        state, stats = scan(lambda s, k: step(args, s, k), state, ks)
        return state, None, stats
    first = save(args, state) if save_t0 else None

    def chunk(s, row):
        s, stats = scan(lambda s_, k: step(args, s_, k), s, row)
        return s, (save(args, s), stats)

    state, (saved, stats) = scan(chunk, state, ks.reshape(-1, save_every))
    return state, _with_first(first, saved), jax.tree.map(lambda x: x.reshape((n_steps,) + x.shape[2:]), stats)


class AbstractAdjoint(eqx.Module):
    """A way to loop over the steps of :func:`~jaxpd.solve.simulate`."""

    @abc.abstractmethod
    def loop(self, step: Callable, init: Callable, args, start, n_steps: int, save_every: int, save,
             save_t0: bool) -> tuple:
        """``(state, saved, stats)`` from ``start`` (a State, or an :class:`Initial` that
        ``init(args, start)`` turns into one): the final state, the ``save`` values
        ``(n_steps // save_every (+ 1 with save_t0), ...)`` (None without ``save``) and the per-step
        stats stacked to ``(n_steps, ...)``."""


class DirectAdjoint(AbstractAdjoint):
    """A plain ``lax.scan`` (the fastest forward run; reverse mode stores every step)."""

    def loop(self, step, init, args, start, n_steps, save_every, save, save_t0):
        return _chunks(step, init, args, start, n_steps, save_every, save, save_t0, jax.lax.scan)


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


def _nested_scan(body: Callable, carry, xs, levels: tuple[int, ...]):
    """``lax.scan(body, carry, xs)`` over ``prod(levels)`` entries as nested scans, every level's
    body rematerialised (``jax.checkpoint``), so reverse mode keeps only each level's input carries."""
    if len(levels) <= 1:
        return jax.lax.scan(jax.checkpoint(body), carry, xs)
    inner = jax.checkpoint(lambda c, x: _nested_scan(body, c, x, levels[1:]))
    rows = jax.tree.map(lambda x: x.reshape((levels[0], -1) + x.shape[1:]), xs)
    carry, ys = jax.lax.scan(inner, carry, rows)
    return carry, jax.tree.map(lambda y: y.reshape((-1,) + y.shape[2:]), ys)


class RecursiveCheckpointAdjoint(AbstractAdjoint):
    """Nested checkpointed scans over the saves and over the steps between saves, along
    :func:`checkpoint_levels`: reverse-mode memory ∝ Σ levels states (22 for 20 saves × 80 steps
    instead of 1600 steps' residuals) at one extra forward pass per level."""

    def loop(self, step, init, args, start, n_steps, save_every, save, save_t0):
        def scan(body, carry, xs):
            return _nested_scan(body, carry, xs, checkpoint_levels(len(xs)))

        return _chunks(step, init, args, start, n_steps, save_every, save, save_t0, scan)


class BinomialCheckpointAdjoint(AbstractAdjoint):
    """Binomial checkpointing with ``snapshots`` stored states (≥ 1), for reverse mode
    (``jax.grad``, ``jax.vjp``; ``jax.jvp`` is not supported), following :func:`revolve_schedule`.

    The forward pass keeps ``snapshots`` states, the first of them the initial state, which is
    not stored but built again from the inputs when the backward pass returns to it (an
    ``initial_state``, no step); the backward pass reruns steps from them, so memory ≈
    ``snapshots − 1`` states plus one step's reverse pass. 8 snapshots reverse 1600 steps at
    ≤ 6 runs of each step. The initial state (built there from an :class:`Initial`) and its saved
    value are reversed inside the same loop, so no residual outlives a step. Per-step stats are
    not kept (``stats`` is empty).
    """

    snapshots: int = eqx.field(static=True, default=8)

    def loop(self, step, init, args, start, n_steps, save_every, save, save_t0):
        inputs = jax.tree.map(  # integer and bool leaves must enter the custom rule unperturbed
            lambda x: jax.lax.stop_gradient(x) if eqx.is_array(x) and not eqx.is_inexact_array(x) else x,
            (args, start))
        state, saved = _revolve_run(inputs, step, init, save_every, (save, save_t0), (n_steps, self.snapshots))
        return state, saved, {}


#: Kinds of the backward-pass actions of :func:`revolve_schedule` (``START``: the initial state's
#: adjoint; ``RESTART``: ``RESTORE`` of slot 0, the initial state built again from the inputs).
ADVANCE, STORE, RESTORE, ADJOINT, START, RESTART = range(6)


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
def _revolve_run(inputs, step, init, save_every, saving, schedule):
    """``(state, saved)`` of ``schedule[0]`` steps from ``inputs = (args, start)``, ``saving = (save,
    save_t0)``; reverse mode follows :func:`revolve_schedule` ``(*schedule)``, ``schedule = (n_steps,
    snapshots)``."""
    state, saved, _ = _revolve_forward(inputs, step, init, save_every, saving, schedule)
    return state, saved


def _revolve_forward(inputs, step, init, save_every, saving, schedule):
    """``(state, saved, slots)``: the final state, the saved values and the states kept in ``slots``
    (stacked, ``(max(snapshots − 1, 1), ...)``: row k − 1 holds slot k; slot 0, the initial state,
    is not stored)."""
    args, start = inputs
    save, save_t0 = saving
    state = _begin(init, args, start)
    first = save(args, state) if save is not None and save_t0 else None
    stores = revolve_schedule(*schedule)[0].reshape(-1, save_every)
    slots = jax.tree.map(lambda x: jnp.zeros((max(schedule[1] - 1, 1),) + x.shape, x.dtype), state)

    def one(carry, slot):
        s, slots = carry
        slots = jax.lax.cond(slot >= 1, lambda: _put(slots, slot - 1, s), lambda: slots)
        return (step(args, s, 0)[0], slots), None

    def chunk(carry, slot_row):
        carry = jax.lax.scan(one, carry, slot_row)[0]
        return carry, (None if save is None else save(args, carry[0]))

    (state, slots), saved = jax.lax.scan(chunk, (state, slots), jnp.asarray(stores))
    return state, (None if save is None else _with_first(first, saved)), slots


def _put(slots, k, state):
    """``slots`` with ``state`` in slot ``k``."""
    return jax.tree.map(lambda b, x: jax.lax.dynamic_update_index_in_dim(b, x, k, 0), slots, state)


def _take(slots, k):
    """The state in slot ``k`` of ``slots``."""
    return jax.tree.map(lambda b: jax.lax.dynamic_index_in_dim(b, k, 0, keepdims=False), slots)


def _floats(tree):
    """The floating-point leaves of ``tree`` (others None)."""
    return eqx.filter(tree, eqx.is_inexact_array)


@_revolve_run.def_fwd
def _revolve_fwd(perturbed, inputs, step, init, save_every, saving, schedule):
    state, saved, slots = _revolve_forward(inputs, step, init, save_every, saving, schedule)
    return (state, saved), slots


@_revolve_run.def_bwd
def _revolve_bwd(slots, ct_out, perturbed, inputs, step, init, save_every, saving, schedule):
    """Cotangents of ``(args, start)`` (floating leaves): the schedule's actions, then ``START``
    (the initial state's own adjoint), in one ``fori_loop`` (XLA cannot hoist reruns out of it,
    and every branch shares the loop's memory)."""
    args, start = inputs
    save, save_t0 = saving
    offset = 1 if save_t0 else 0  # saved[offset + l] is the value after save interval l
    m_diff, m_rest = eqx.partition(args, eqx.is_inexact_array)
    shapes = jax.eval_shape(lambda: _revolve_run(inputs, step, init, save_every, saving, schedule))
    ct_final, ct_saved = jax.tree.map(lambda v, c: jnp.zeros(v.shape, v.dtype) if c is None else c, shapes, ct_out,
                                      is_leaf=lambda x: x is None)

    def pull(s, ct_s, i, with_value):
        """Cotangents of (args, state i) of step i (and of the saved value after it)."""
        s_diff, s_rest = eqx.partition(s, eqx.is_inexact_array)

        def f(m_diff, s_diff):
            m = eqx.combine(m_diff, m_rest)
            s1 = step(m, eqx.combine(s_diff, s_rest), 0)[0]
            return _floats(s1), (save(m, s1) if with_value else None)

        ct_v = jax.tree.map(lambda c: c[offset + i // save_every], ct_saved) if with_value else None
        return jax.vjp(f, m_diff, s_diff)[1]((ct_s, ct_v))

    def adjoint(i, s, ct_s, ct_m):
        if save is None:
            g_m, g_s = pull(s, ct_s, i, False)
        else:
            g_m, g_s = jax.lax.cond((i + 1) % save_every == 0, lambda: pull(s, ct_s, i, True),
                                    lambda: pull(s, ct_s, i, False))
        return s, g_s, jax.tree.map(jnp.add, ct_m, g_m)

    def begin(i, s, ct_s, ct_m):
        """The adjoint of the start: the initial state built from an :class:`Initial` (its
        cotangent goes into ``ct_s.bonds`` and, for a given ``u0``, ``ct_s.u``, shaped like it) or
        the given state, and the value saved there."""
        h_diff, h_rest = eqx.partition(start, eqx.is_inexact_array)

        def f(m_diff, h_diff):
            m, h = eqx.combine(m_diff, m_rest), eqx.combine(h_diff, h_rest)
            s0 = _begin(init, m, h)
            return _floats(s0), (save(m, s0) if save is not None and save_t0 else None)

        ct_v = jax.tree.map(lambda c: c[0], ct_saved) if save is not None and save_t0 else None
        g_m, g_h = jax.vjp(f, m_diff, h_diff)[1]((ct_s, ct_v))
        if isinstance(start, Initial):
            ct_s = jax.tree.map(jnp.zeros_like, ct_s)
            if g_h is not None and g_h.history is not None:
                ct_s = eqx.tree_at(lambda c: c.bonds, ct_s, g_h.history)
            if g_h is not None and g_h.u0 is not None:
                ct_s = eqx.tree_at(lambda c: c.u, ct_s, g_h.u0)
        else:
            ct_s = g_h
        return s, ct_s, jax.tree.map(jnp.add, ct_m, g_m)

    branches = [  # indexed by ADVANCE, STORE, RESTORE, ADJOINT, START, RESTART; slots stay out of them (no copies)
        lambda i, s, ct_s, ct_m: (step(args, s, 0)[0], ct_s, ct_m),
        lambda i, *c: c,
        lambda i, *c: c,
        adjoint,
        begin,
        lambda i, s, ct_s, ct_m: (_begin(init, args, start), ct_s, ct_m),
    ]
    actions = np.concatenate([revolve_schedule(*schedule)[1], [[START, 0]]])
    actions[(actions[:, 0] == RESTORE) & (actions[:, 1] == 0), 0] = RESTART
    actions = jnp.asarray(actions, jnp.int32)

    def act(k, carry):
        s, slots, ct_s, ct_m = carry
        kind, arg = actions[k, 0], actions[k, 1]
        row = jnp.maximum(arg - 1, 0)  # slot arg's row (STORE and RESTORE name slots ≥ 1; others: any row)
        kept = _take(slots, row)
        s = jax.tree.map(lambda x, y: jnp.where(kind == RESTORE, y, x), s, kept)
        slots = _put(slots, row, jax.tree.map(lambda x, y: jnp.where(kind == STORE, x, y), s, kept))
        s, ct_s, ct_m = jax.lax.switch(kind, branches, arg, s, ct_s, ct_m)
        return s, slots, ct_s, ct_m

    placeholder = _take(slots, 0)  # any state of the right shapes: the first action restores or restarts
    ct_m0 = jax.tree.map(jnp.zeros_like, m_diff)
    _, _, ct_s, ct_m = jax.lax.fori_loop(0, actions.shape[0], act, (placeholder, slots, _floats(ct_final), ct_m0))
    if not isinstance(start, Initial):
        return ct_m, ct_s
    h_floats = _floats(start)
    return ct_m, Initial(history=None if h_floats.history is None else ct_s.bonds,
                         u0=None if h_floats.u0 is None else ct_s.u)
