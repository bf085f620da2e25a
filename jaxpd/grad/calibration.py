"""Gradient-based calibration of the critical stretch (or G_c) against measured crack speeds.

The simulated observable is the smooth crack-tip x position (:func:`~jaxpd.grad.soft_tip_x`)
at every dump; a run is differentiated in forward mode (one parameter: memory independent of the
number of steps) with a differentiable breaking rule, and optax updates log(parameter), which
keeps it positive. The fitted value is verified with a hard-breaking run.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxpd.checks import require, require_choice, require_positive
from jaxpd.grad.adaptive import observe_adaptive
from jaxpd.grad.observables import observe_run, observe_run_reverse, soft_tip_x, tip_observable, window_slope
from jaxpd.pd.breaking import BreakingRule, StraightThroughBreaking
from jaxpd.run import Simulation, run
from jaxpd.solve import DirectAdjoint, RecursiveCheckpointAdjoint

PARAMETERS = ("s_c", "G_c")


@dataclasses.dataclass(frozen=True)
class SpeedHistory:
    """A measured crack-speed history: ``speeds[l]`` (m/s) is the mean speed over
    ``(times[l-1], times[l]]``; ``times`` (s) must be dump times of the simulation."""

    times: np.ndarray
    speeds: np.ndarray


@dataclasses.dataclass(frozen=True)
class MeanSpeed:
    """A measured mean crack speed (m/s) over ``t_start <= t <= t_end`` (s)."""

    speed: float
    t_start: float
    t_end: float

    def __post_init__(self):
        require_positive("target speed", self.speed, "m/s")
        require(np.isfinite(self.t_start) and np.isfinite(self.t_end) and 0 <= self.t_start < self.t_end,
                f"the window must be 0 <= t_start < t_end (s), got [{self.t_start}, {self.t_end}]")


@dataclasses.dataclass
class Calibration:
    """Result of :func:`calibrate`: fitted ``value``, ``history`` of (value, loss) per step,
    and ``verification``, the hard-breaking :class:`~jaxpd.run.Result` at the fitted value."""

    parameter: str
    value: float
    s_c: float
    history: list[tuple[float, float]]
    verification: object

    def summary(self) -> dict:
        ver = self.verification.summary
        return dict(parameter=self.parameter, value=self.value, s_c=self.s_c, n_steps=len(self.history),
                    final_loss=self.history[-1][1], hard_max_speed_m_s=ver["max_speed_m_s"],
                    hard_branch_x_m=ver["branch_x_m"])


def dump_times(sim: Simulation) -> np.ndarray:
    """Times (s) of a simulation's dumps, t = 0 included."""
    n_dumps = sim.n_steps // sim.dump_every
    return np.arange(n_dumps + 1) * sim.dump_every * sim.dt


def synthetic_target(sim: Simulation, s_c=None) -> SpeedHistory:
    """Crack-speed history of a hard-breaking run of ``sim`` at critical stretch ``s_c``
    (default: ``sim``'s own), measured with :func:`~jaxpd.grad.soft_tip_x`.

    ``speeds[0]`` is NaN, ``speeds[l]`` (m/s) the tip advance over dump interval l divided by
    its length: the target of a recovery test of :func:`calibrate`.
    """
    model = sim.model if s_c is None else sim.model.with_parameters(s_c=s_c)
    result = run(dataclasses.replace(sim, model=model), progress=False)
    tip = jax.jit(lambda d: soft_tip_x(d, sim.lattice, sim.cracks[0]))
    tips = np.array([float(tip(d)) for d in result.damage])
    times = dump_times(sim)
    require(len(times) == len(result.times), "synthetic_target needs t_end to be a whole number of dump intervals")
    return SpeedHistory(times=times, speeds=np.concatenate([[np.nan], np.diff(tips) / np.diff(times)]))


def mean_speed(times, speeds, t_start: float, t_end: float) -> float:
    """Mean crack speed (m/s) over ``[t_start, t_end]`` (s) from a per-dump history such as
    :attr:`~jaxpd.observe.CrackHistory.speeds`: the time-weighted mean of the intervals inside."""
    times, speeds = np.asarray(times, float), np.asarray(speeds, float)
    inside = (times[:-1] >= t_start - 1e-15) & (times[1:] <= t_end + 1e-15)
    require(inside.any(), f"the window [{t_start}, {t_end}] s must contain a whole dump interval")
    widths = np.diff(times)[inside]
    return float(np.sum(speeds[1:][inside] * widths) / np.sum(widths))


def with_rule(sim: Simulation, rule: BreakingRule):
    """``(model, history0)``: ``sim``'s model with breaking ``rule`` and its initial bond history."""
    return sim.model.with_breaking_rule(rule, sim.state.bonds)


def _refuse_adaptive(sim: Simulation) -> None:
    require(sim.adapt is None, "an adaptive run switches on the host and cannot be traced whole: use "
            "jaxpd.grad.observe_adaptive (forward mode) or calibrate")


def tip_history(sim: Simulation, s_c, rule: BreakingRule) -> jnp.ndarray:
    """Smooth tip x position (m) at every dump of ``sim`` run with critical stretch ``s_c`` and ``rule``.

    Differentiable in ``s_c``; returns ``(n_dumps + 1,)``.
    """
    _refuse_adaptive(sim)
    require(sim.n_steps % sim.dump_every == 0, "calibration needs t_end to be a whole number of dump intervals")
    model, history0 = with_rule(sim, rule)
    return _tips(sim, model.with_parameters(s_c=s_c), history0)


def _tips(sim, model, history0):
    return observe_run(model, sim.scheme.init(model, history0), sim.dt, sim.n_steps // sim.dump_every,
                       sim.dump_every, tip_observable(sim.lattice, sim.cracks[0]), scheme=sim.scheme)


def speed_function(sim: Simulation, rule: BreakingRule, t_start: float, t_end: float, *, checkpoint: bool = True,
                   snapshots: int | None = None):
    """``(f, model, history0)``: ``f(model, history0, theta)`` is the soft mean crack speed (m/s),
    :func:`~jaxpd.grad.window_slope` over ``[t_start, t_end]`` (s) of the smooth tip
    at every dump, of ``sim`` run with ``rule``; ``theta`` ``(3,)`` = (s_c, E in Pa, load scale).

    ``model`` and ``history0`` (``sim``'s, with ``rule``) are arguments rather than constants, so
    jitted versions of ``f`` count them in their memory and compile fast. ``checkpoint``: nested
    checkpointed scans (:class:`~jaxpd.solve.RecursiveCheckpointAdjoint`) rather than a plain
    scan; with ``snapshots`` (an int) ``f`` runs through :func:`~jaxpd.grad.observe_run_reverse`
    instead: reverse mode only, binomial checkpointing with that many stored states. The nominal
    ``theta`` is :func:`nominal_theta`.
    """
    _refuse_adaptive(sim)
    require(sim.n_steps % sim.dump_every == 0, "needs t_end to be a whole number of dump intervals")
    times = dump_times(sim)
    model, history0 = with_rule(sim, rule)
    observable = tip_observable(sim.lattice, sim.cracks[0])
    adjoint = RecursiveCheckpointAdjoint() if checkpoint else DirectAdjoint()

    def f(model, history0, theta):
        m = model.with_parameters(s_c=theta[0], E=theta[1], load_scale=theta[2])
        n_dumps = sim.n_steps // sim.dump_every
        if snapshots is None:
            tips = observe_run(m, sim.scheme.init(m, history0), sim.dt, n_dumps, sim.dump_every, observable,
                               scheme=sim.scheme, adjoint=adjoint)
        else:
            tips = observe_run_reverse(m, history0, sim.dt, n_dumps, sim.dump_every, observable, snapshots=snapshots,
                                       scheme=sim.scheme)
        return window_slope(times, tips, t_start, t_end)

    return f, model, history0


def nominal_theta(sim: Simulation) -> jnp.ndarray:
    """``(3,)`` (s_c, E in Pa, load scale 1) of ``sim``'s model, in its dtype."""
    p = sim.model.parameters()
    return jnp.asarray([float(p["s_c"]), float(p["E"]), 1.0], sim.model.dtype)


def _tip_loss(sim: Simulation, target):
    """``loss(tips)`` (dimensionless) of the smooth tips (m) at every dump ``(n_dumps + 1,)``: for a
    :class:`SpeedHistory`, the mean squared misfit of the tip advance over the target's total
    advance squared; for a :class:`MeanSpeed`, the squared relative error of the window-slope
    speed (see :func:`calibrate`)."""
    require(sim.n_steps % sim.dump_every == 0, "calibration needs t_end to be a whole number of dump intervals")
    times = dump_times(sim)
    if isinstance(target, SpeedHistory):
        require(len(target.times) == len(times) and np.allclose(target.times, times, rtol=0, atol=1e-12),
                "target times must equal the simulation's dump times")
        advance = np.concatenate([[0.0], np.cumsum(np.asarray(target.speeds[1:]) * np.diff(times))])
        scale = max(float(np.abs(advance).max()), 1e-6)
        return lambda tips: jnp.mean(((tips - tips[0]) - advance) ** 2) / scale**2
    return lambda tips: ((window_slope(times, tips, target.t_start, target.t_end) - target.speed) / target.speed) ** 2


def _value_and_slope(sim: Simulation, target, parameter: str, rule: BreakingRule):
    """``value_and_slope(log_value)``: the loss at ``parameter`` = exp(log_value) and its
    derivative in log_value, by forward mode (a jitted ``jvp`` of the whole run, or for an
    adaptive run :func:`~jaxpd.grad.observe_adaptive` chunk by chunk)."""
    of_tips = _tip_loss(sim, target)
    if sim.adapt is not None:
        observable = tip_observable(sim.lattice, sim.cracks[0])

        def adaptive(log_value):
            value = jnp.exp(log_value)
            tips, tips_t = observe_adaptive(sim, observable, {parameter: value}, {parameter: value}, rule=rule)
            return jax.jvp(of_tips, (tips,), (tips_t,))

        return adaptive
    model, history0 = with_rule(sim, rule)
    loss = lambda p: of_tips(_tips(sim, model.with_parameters(**{parameter: jnp.exp(p)}), history0))  # noqa: E731
    return jax.jit(lambda log_value: jax.jvp(loss, (log_value,), (jnp.ones_like(log_value),)))


def calibrate(sim: Simulation, target, *, parameter: str = "s_c", start: float, steps: int = 40,
              learning_rate: float = 0.05, rule: BreakingRule = StraightThroughBreaking(tau=0.05),
              tolerance: float = 1e-4) -> Calibration:
    """Fit ``parameter`` (``"s_c"`` or ``"G_c"`` in J/m²) of ``sim`` to ``target``.

    ``target`` is a :class:`SpeedHistory` or a :class:`MeanSpeed`; ``start`` the initial value;
    optax Adam on log(value) for at most ``steps`` steps; it stops at the first step whose loss
    is below ``tolerance``. Both losses are squared relative errors, so the default 1e-4 is an
    rms tip-advance error of 1 % of the target's total advance (:class:`SpeedHistory`; 0.5 mm
    for the 50 mm crack of the soda-lime plate, half the Δx = 1 mm to which the hard tip of
    case 1 is quantised) or a 1 % mean-speed error (:class:`MeanSpeed`): further steps would not change the verified
    hard crack.
    Returns a :class:`Calibration` with a hard-breaking verification run.
    """
    require_choice("parameter", parameter, PARAMETERS)
    require_positive("start", start)
    require(isinstance(steps, int) and steps >= 1, f"steps must be an integer >= 1, got {steps!r}")
    require_positive("learning_rate", learning_rate)
    value_and_slope = _value_and_slope(sim, target, parameter, rule)
    optimiser = optax.adam(learning_rate)
    theta = jnp.log(jnp.asarray(start, sim.model.dtype))
    opt_state = optimiser.init(theta)
    history = []
    for _ in range(steps):
        value, slope = value_and_slope(theta)
        history.append((float(jnp.exp(theta)), float(value)))
        if float(value) < tolerance:
            break
        updates, opt_state = optimiser.update(slope, opt_state)
        theta = optax.apply_updates(theta, updates)
    best_value = min(history, key=lambda h: h[1])[0]
    fitted = sim.model.with_parameters(**{parameter: jnp.asarray(best_value, sim.model.dtype)})
    s_c = float(fitted.parameters()["s_c"])
    verification = run(dataclasses.replace(sim, model=fitted), progress=False)
    return Calibration(parameter=parameter, value=best_value, s_c=s_c, history=history, verification=verification)
