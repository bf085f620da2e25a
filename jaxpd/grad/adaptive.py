"""Forward-mode tangents through an adaptive run (docs/adaptive.md).

An adaptive run switches its region on the host between chunks of the jitted loop, so it cannot
be traced whole. :func:`observe_adaptive` runs the chunks one by one as ``jvp``'s of the stepping
program and lets the host switch on the primal state. The switch is piecewise constant in the
parameters (where PD is, which wake is converted); the state transfer is linear in the fields
(grid dofs kept, enriched rows carried or set from the jump across the crack, a float bond
history moved to the new PD nodes' slots), so the tangents cross it through the same map, and
the acceleration after it, recomputed by the next chunk's zero-size first step, is
differentiated with the new operator. Memory does not grow with the
number of steps.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import equinox as eqx
import jax
import jax.numpy as jnp

from jaxpd.checks import require
from jaxpd.run import Simulation
from jaxpd.run.runner import _pieces, raise_for
from jaxpd.solve import DirectAdjoint, simulate

#: The parameters whose tangents :func:`observe_adaptive` carries: they live in the model's
#: ``s_c`` and ``material`` only, which every model the division builds inherits.
ADAPTIVE_PARAMETERS = ("s_c", "G_c")


@eqx.filter_jit
def _chunk(model, state, model_t, state_t, scheme, dt, n_steps: int):
    """``(state, state_t)`` after ``n_steps`` steps (the first of size zero, as a run's chunks:
    :func:`jaxpd.run`), with their tangents."""
    return eqx.filter_jvp(lambda m, s: simulate(m, s, scheme, dt, n_steps=n_steps, adjoint=DirectAdjoint(),
                                                restart=True).state, (model, state), (model_t, state_t))


@eqx.filter_jit
def _observe(observable, model, state, model_t, state_t):
    """``(value, tangent)`` of ``observable``; the tangent is None on a primal run (``model_t`` None)."""
    if model_t is None:
        return observable(model, state), None
    return eqx.filter_jvp(observable, (model, state), (model_t, state_t))


def _inherit(model, tangent):
    """The tangent of ``model`` (just built by the division) from the run's parameter ``tangent``:
    zero except its ``s_c`` and ``material``."""
    zero = jax.tree.map(jnp.zeros_like, eqx.filter(model, eqx.is_inexact_array))
    return eqx.tree_at(lambda m: (m.s_c, m.material), zero, (tangent.s_c, tangent.material))


def observe_adaptive(sim: Simulation, observable: Callable, parameters: dict, tangents: dict | None = None, *,
                     rule=None):
    """``(values, tangents)``: ``observable(model, state)`` at t = 0 and after every dump of the
    adaptive run ``sim`` with its model's ``parameters`` (keywords of ``with_parameters``:
    ``s_c``, or ``G_c`` in J/m²) and breaking ``rule`` (default the run's), stacked to
    ``(n_dumps + 1, ...)``; and their forward-mode tangents along ``tangents`` (some of the same
    keys; None: the primal run alone, and the second item is None).

    The division starts again from the first region (:meth:`~jaxpd.adaptive.AdaptiveDivision.reset`);
    afterwards it holds this run's switch log. Raises a :class:`~jaxpd.run.RunError` as
    :func:`jaxpd.run` does when the state stops being healthy.
    """
    require(sim.adapt is not None, "observe_adaptive needs an adaptive run (model.kind = 'adaptive'); use "
            "observe_run for the others")
    require(set(parameters) <= set(ADAPTIVE_PARAMETERS),
            f"an adaptive run's parameters must be among {ADAPTIVE_PARAMETERS}, got {sorted(parameters)}")
    require(tangents is None or set(tangents) <= set(parameters),
            f"tangents must be along given parameters ({sorted(parameters)}), got {sorted(tangents or {})}")
    require(sim.n_steps % sim.dump_every == 0, "needs t_end to be a whole number of dump intervals")
    first, history0 = sim.model, sim.state.bonds
    if rule is not None:
        first, history0 = first.with_breaking_rule(rule, history0)
    if tangents is None:
        model, model_t = first.with_parameters(**parameters), None
    else:
        model, model_t = eqx.filter_jvp(lambda p: first.with_parameters(**p), (parameters,),
                                        ({k: tangents.get(k, jnp.zeros_like(v)) for k, v in parameters.items()},))
    model = sim.adapt.reset(model)
    if model_t is None:
        state, state_t = sim.scheme.init(model, history0), None
    else:
        state, state_t = eqx.filter_jvp(lambda m: sim.scheme.init(m, history0), (model,), (model_t,))
    observed = [_observe(observable, model, state, model_t, state_t)]
    for _ in range(sim.n_steps // sim.dump_every):
        for piece in _pieces(sim.dump_every, sim.adapt.switch_every):
            model, state, model_t, state_t = _piece(sim, piece, model, state, model_t, state_t)
        observed.append(_observe(observable, model, state, model_t, state_t))
    values, values_t = zip(*observed)
    return _stack(values), (None if tangents is None else _stack(values_t))


def _stack(items):
    return jax.tree.map(lambda *a: jnp.stack(a), *items)


def _piece(sim: Simulation, n_steps: int, model, state, model_t, state_t):
    """``(model, state, model_t, state_t)`` after the switch before a chunk (none before the
    run's first) and the ``n_steps`` steps of the chunk, as :func:`jaxpd.run` takes them;
    ``model_t``, ``state_t`` None on a primal run."""
    division = sim.adapt
    if int(state.step) > 0:
        new, moved = division.switch(model, state)
        if new is not model and model_t is not None:
            model_t = _inherit(new, model_t)
            rows = division.transfer_rows
            state_t = dataclasses.replace(state_t, u=(state_t.u[0], rows(state_t.u[0], state_t.u[1])),
                                          v=(state_t.v[0], rows(state_t.v[0], state_t.v[1])),
                                          bonds=division.transfer_bonds(state_t.bonds))
        model, state = new, moved
    if model_t is None:
        division.stepped(n_steps, model, state)
        state = simulate(model, state, sim.scheme, sim.dt, n_steps=n_steps, adjoint=DirectAdjoint(), restart=True).state
    else:
        state, state_t = _chunk(model, state, model_t, state_t, sim.scheme, sim.dt, n_steps)
    raise_for(state.result, int(state.failed_step), sim)
    return model, state, model_t, state_t
