"""Gradient-based calibration of the critical stretch (or G_c) against measured crack speeds.

The simulated observable is the smooth crack-tip x position (:func:`~jaxpd.differentiable.soft_tip_x`)
at every dump; a run is differentiated in forward mode (one parameter: memory independent of the
number of steps) with a differentiable breaking rule, and optax updates log(parameter), which
keeps it positive. The fitted value is verified with a hard-breaking run.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from jaxpd.breaking import BreakingRule, StraightThroughBreaking
from jaxpd.checks import require, require_choice, require_positive
from jaxpd.differentiable import dump_speeds, observe_run, soft_tip_x, window_slope, with_parameters
from jaxpd.integrate import initial_state
from jaxpd.materials import critical_stretch
from jaxpd.runner import run
from jaxpd.simulation import Simulation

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


@dataclasses.dataclass
class Calibration:
    """Result of :func:`calibrate`: fitted ``value``, ``history`` of (value, loss) per step,
    and ``verification``, the hard-breaking :class:`~jaxpd.runner.Result` at the fitted value."""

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


def with_rule(sim: Simulation, rule: BreakingRule):
    """``(model, history0)``: ``sim``'s model with breaking ``rule`` and its initial bond history."""
    intact = np.asarray(sim.model.pd.weights(sim.state.bonds)) > 0.5
    model = eqx.tree_at(lambda m: m.pd.rule, sim.model, rule)
    return model, rule.initial(intact, model.dtype)


def tip_history(sim: Simulation, s_c, rule: BreakingRule) -> jnp.ndarray:
    """Smooth tip x position (m) at every dump of ``sim`` run with critical stretch ``s_c`` and ``rule``.

    Differentiable in ``s_c``; returns ``(n_dumps + 1,)``.
    """
    require(sim.n_steps % sim.dump_every == 0, "calibration needs t_end to be a whole number of dump intervals")
    model, history0 = with_rule(sim, rule)
    return _tips(sim, model, history0, s_c)


def _tips(sim, model, history0, s_c):
    model = with_parameters(model, s_c=s_c)
    crack, lattice = sim.cracks[0], sim.model.lattice

    def observable(m, s):
        return soft_tip_x(m.damage(s.bonds), lattice, crack)

    return observe_run(model, initial_state(model, history0), sim.dt, sim.n_steps // sim.dump_every,
                       sim.dump_every, observable)


def _loss_fn(sim: Simulation, target, rule: BreakingRule):
    require(sim.n_steps % sim.dump_every == 0, "calibration needs t_end to be a whole number of dump intervals")
    times = dump_times(sim)
    model, history0 = with_rule(sim, rule)
    if isinstance(target, SpeedHistory):
        require(len(target.times) == len(times) and np.allclose(target.times, times, rtol=0, atol=1e-12),
                "target times must equal the simulation's dump times")
        advance = np.concatenate([[0.0], np.cumsum(np.asarray(target.speeds[1:]) * np.diff(times))])
        scale = max(float(np.abs(advance).max()), 1e-6)

        def loss(s_c):
            tips = _tips(sim, model, history0, s_c)
            return jnp.mean(((tips - tips[0]) - advance) ** 2) / scale**2
    else:
        require_positive("target speed", target.speed, "m/s")

        def loss(s_c):
            v = window_slope(times, _tips(sim, model, history0, s_c), target.t_start, target.t_end)
            return ((v - target.speed) / target.speed) ** 2

    return loss


def calibrate(sim: Simulation, target, *, parameter: str = "s_c", start: float, steps: int = 40,
              learning_rate: float = 0.05, rule: BreakingRule = StraightThroughBreaking(tau=0.05),
              tolerance: float = 1e-8) -> Calibration:
    """Fit ``parameter`` (``"s_c"`` or ``"G_c"`` in J/m²) of ``sim`` to ``target``.

    ``target`` is a :class:`SpeedHistory` or a :class:`MeanSpeed`; ``start`` the initial value;
    optax Adam on log(value) for at most ``steps`` steps (stops early once the loss is below
    ``tolerance``). Returns a :class:`Calibration` with a hard-breaking verification run.
    """
    require_choice("parameter", parameter, PARAMETERS)
    require_positive("start", start)
    require(steps >= 1, f"steps must be >= 1, got {steps}")
    loss = _loss_fn(sim, target, rule)
    horizon = float(sim.config["horizon_m"])
    material = sim.model.material

    def to_s_c(log_value):
        value = jnp.exp(log_value)
        return value if parameter == "s_c" else critical_stretch(material.replace(G_c=value), horizon)

    @jax.jit
    def value_and_slope(log_value):
        return jax.jvp(lambda p: loss(to_s_c(p)), (log_value,), (jnp.ones_like(log_value),))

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
    s_c = float(to_s_c(jnp.log(jnp.asarray(best_value, sim.model.dtype))))
    verification = run(dataclasses.replace(sim, model=with_parameters(sim.model, s_c=s_c)), progress=False)
    return Calibration(parameter=parameter, value=best_value, s_c=s_c, history=history, verification=verification)
