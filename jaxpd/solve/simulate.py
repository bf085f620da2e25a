"""One jitted entry point for every run: :func:`simulate` advances a state with a scheme and
returns a :class:`Solution` (final state, saved values, per-step stats, result)."""

from __future__ import annotations

from functools import partial
from typing import Callable

import equinox as eqx
import jax

from jaxpd.model import AbstractModel
from jaxpd.solve.adjoint import AbstractAdjoint, DirectAdjoint
from jaxpd.solve.results import RESULTS
from jaxpd.solve.schemes import AbstractScheme, CentralDifference
from jaxpd.solve.state import Initial, State


class Solution(eqx.Module):
    """What :func:`simulate` returns.

    - ``state``: the final :class:`~jaxpd.solve.State`.
    - ``saved``: ``save(model, state)`` after every ``save_every`` steps, stacked to
      ``(n_steps // save_every, ...)`` (one more, first, with ``save_t0``); None without ``save``.
    - ``stats``: the scheme's per-step stats stacked to ``(n_steps,)`` (e.g. the implicit scheme's
      ``krylov_iterations``, ``krylov_residual``; empty for the explicit scheme).
    - ``result``: a :class:`~jaxpd.solve.RESULTS` item (``state.result``).
    """

    state: State
    saved: object
    stats: dict
    result: RESULTS


def _step(args, state: State, k):
    """One step of ``args = (model, scheme, dt, quota)``; with a ``quota``, steps ``k >= quota``
    leave the state exactly as it is and do not count (:meth:`AbstractScheme.masked_step`)."""
    model, scheme, dt, quota = args
    if quota is None:
        return scheme.step(model, state, dt)
    return scheme.masked_step(model, state, dt, k < quota)


def _restarting_step(args, state: State, k):
    """Step ``k - 1`` of ``args = (model, scheme, dt, None)``; ``k = 0`` is a step of size zero that
    is not counted (:meth:`CentralDifference.masked_step`): u, v and t stay, the bonds break at u
    and the acceleration is M⁻¹(F − K u) with ``model``."""
    model, scheme, dt, _ = args
    return scheme.masked_step(model, state, dt, k > 0)


def _init(args, start: Initial) -> State:
    model, scheme = args[0], args[1]
    return scheme.init(model, start.history, start.u0)


def _save(save: Callable):
    return lambda args, state: save(args[0], state)


@partial(jax.jit, static_argnames=("n_steps", "save", "save_every", "save_t0", "adjoint", "restart"))
def simulate(model: AbstractModel, state: State, scheme: AbstractScheme, dt, *,
             n_steps: int, save: Callable | None = None, save_every: int | None = None, save_t0: bool = False,
             quota=None,
             adjoint: AbstractAdjoint = DirectAdjoint(), restart: bool = False) -> Solution:
    """Advance ``state`` by ``n_steps`` steps of ``scheme`` with step ``dt`` (s), in one jitted loop.

    **Arguments**

    - ``model``: any :class:`~jaxpd.model.AbstractModel`; ``state``: e.g. ``scheme.init(model, history)``,
      or :class:`~jaxpd.solve.Initial` ``(history)`` to build the state at t = 0 inside the loop.
    - ``scheme``: :class:`~jaxpd.solve.CentralDifference` or
      :class:`~jaxpd.solve.ImplicitNewmark`; ``dt``: step (s), may be traced (vmap over it).
    - ``n_steps``: static number of steps.
    - ``save``: ``save(model, state) -> pytree``, evaluated after every ``save_every`` steps
      (``save_every`` must divide ``n_steps``; default ``n_steps``) and, with ``save_t0``, at the start.
    - ``quota``: optional int scalar ≤ ``n_steps``: only the first ``quota`` steps advance the
      state (sweeps: members of one program with different step counts). Direct adjoint only.
    - ``adjoint``: how the loop is differentiated (:mod:`jaxpd.solve.adjoint`).
    - ``restart``: the loop starts with a step of size zero, not counted: ``state``'s bonds break
      at its displacement and its acceleration is recomputed with ``model`` before the ``n_steps``
      steps. For a state whose model has changed since it was stepped (an adaptive switch,
      :mod:`jaxpd.adaptive`); on a state the same model stepped it changes no bit. The explicit
      scheme only (:meth:`CentralDifference.masked_step`), with ``DirectAdjoint`` and no ``save``
      or ``quota``.

    A run that fails (see :class:`~jaxpd.solve.RESULTS`) keeps stepping; ``Solution.result`` and
    ``state.failed_step`` say what happened first. Check them between chunks on the host.
    """
    args = (model, scheme, dt, quota)
    if restart:
        if not (isinstance(scheme, CentralDifference) and isinstance(adjoint, DirectAdjoint) and save is None
                and quota is None):
            raise ValueError("restart needs the explicit scheme (CentralDifference), adjoint=DirectAdjoint() and no "
                             "save or quota")
        state, saved, stats = adjoint.loop(_restarting_step, _init, args, state, n_steps + 1, n_steps + 1, None, False)
        return Solution(state=state, saved=saved, stats=stats, result=state.result)
    if save_every is None:
        save_every = n_steps
    if n_steps % save_every:
        raise ValueError(f"save_every ({save_every}) must divide n_steps ({n_steps})")
    if quota is not None and not isinstance(adjoint, DirectAdjoint):
        raise ValueError("quota needs adjoint=DirectAdjoint()")
    state, saved, stats = adjoint.loop(_step, _init, args, state, n_steps, save_every,
                                       None if save is None else _save(save), save_t0)
    return Solution(state=state, saved=saved, stats=stats, result=state.result)
