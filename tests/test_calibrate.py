"""Calibration of s_c / G_c against crack speeds, and the memory of gradients through a run."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxpd
from jaxpd.grad.calibration import (
    MeanSpeed, calibrate, dump_times, mean_speed, nominal_theta, speed_function, synthetic_target,
    tip_history,
)
from jaxpd.grad.observables import window_slope
from jaxpd.pd.breaking import SigmoidBreaking, StraightThroughBreaking


def test_dump_times_and_mean_speed():
    sim = jaxpd.crack_speed(1, t_end=8e-6)
    times = dump_times(sim)
    np.testing.assert_allclose(times, [0, 2e-6, 4e-6, 6e-6, 8e-6], atol=1e-15)
    speeds = np.array([np.nan, 0.0, 1000.0, 2000.0, 3000.0])
    assert mean_speed(times, speeds, 2e-6, 8e-6) == pytest.approx(2000.0)
    assert mean_speed(times, speeds, 0.0, 4e-6) == pytest.approx(500.0)
    with pytest.raises(ValueError, match="whole dump interval"):
        mean_speed(times, speeds, 1e-6, 3e-6)


@pytest.mark.slow
def test_synthetic_target_is_the_hard_soft_tip_history():
    sim = jaxpd.crack_speed(1, t_end=16e-6)
    target = synthetic_target(sim)
    np.testing.assert_allclose(target.times, dump_times(sim), atol=1e-15)
    assert np.isnan(target.speeds[0]) and np.all(np.isfinite(target.speeds[1:]))
    advance = np.sum(target.speeds[1:] * np.diff(target.times))
    hard = jaxpd.run(sim, progress=False).summary["tip_x_m"][0] - sim.cracks[0].end[0]
    assert hard > 5e-3 and advance == pytest.approx(hard + 0.5e-3, abs=1.5e-3)  # column edge vs node, ±1 Δx
    tougher = synthetic_target(sim, s_c=1.3 * float(sim.model.pd.s_c))
    assert np.nansum(tougher.speeds) < np.nansum(target.speeds)


@pytest.mark.slow
def test_calibrate_stops_once_below_tolerance():
    sim = jaxpd.crack_speed(1, t_end=16e-6)
    target = synthetic_target(sim)
    s_c = float(sim.model.pd.s_c)
    cal = calibrate(sim, target, start=s_c, steps=40)
    assert len(cal.history) == 1 and cal.history[0][1] < 1e-4
    assert cal.value == pytest.approx(s_c, rel=1e-6) and cal.verification.summary["status"] == "ok"
    with pytest.raises(ValueError, match="parameter"):
        calibrate(sim, target, parameter="E", start=1.0)


def _ratios(sim, snapshots):
    f, model, history0 = speed_function(sim, SigmoidBreaking(tau=0.05), 2e-6, sim.n_steps * sim.dt)
    binomial = speed_function(sim, SigmoidBreaking(tau=0.05), 2e-6, sim.n_steps * sim.dt, snapshots=snapshots)[0]
    theta = nominal_theta(sim)
    tangent = jnp.zeros_like(theta).at[0].set(theta[0])
    modes = dict(plain=f, forward=lambda m, h, p: jax.jvp(lambda q: f(m, h, q), (p,), (tangent,)),
                 reverse=lambda m, h, p: jax.value_and_grad(lambda q: binomial(m, h, q))(p))
    nbytes = {}
    for name, fn in modes.items():
        mem = jax.jit(fn).lower(model, history0, theta).compile().memory_analysis()
        nbytes[name] = mem.temp_size_in_bytes + mem.argument_size_in_bytes + mem.output_size_in_bytes
    return nbytes["forward"] / nbytes["plain"], nbytes["reverse"] / nbytes["plain"]


@pytest.mark.slow
def test_gradient_memory_ratios():
    """Forward mode ≤ 3× the plain run; reverse mode with 8 binomial snapshots ≤ 4× (2.3× / 3.83×
    here, 2.5× / 3.84× for the full 1600-step case 1 run of scripts/bench_gradients.py)."""
    sim = jaxpd.crack_speed(1, horizon=2e-3, t_end=8e-6, dump_interval=2e-6)  # 320 steps, 6 offsets
    forward, reverse = _ratios(sim, snapshots=8)
    assert forward <= 3.0
    assert reverse <= 4.0


@pytest.mark.slow
@pytest.mark.parametrize("factor", [1.4, 0.7])
def test_recovers_critical_stretch_from_a_synthetic_history(factor):
    sim = jaxpd.crack_speed(1)
    s_c_star = float(sim.model.pd.s_c)
    cal = calibrate(sim, synthetic_target(sim), start=factor * s_c_star, steps=40, learning_rate=0.05)
    print(f"start {factor}: s_c/s_c* = {cal.value / s_c_star:.4f} after {len(cal.history)} steps, "
          f"loss {cal.history[-1][1]:.2e}")
    assert abs(cal.value / s_c_star - 1.0) <= 0.05
    assert len(cal.history) <= 40


@pytest.mark.slow
def test_fits_G_c_to_a_mean_crack_speed():
    sim = jaxpd.crack_speed(1)
    target = MeanSpeed(1580.0, 10e-6, 30e-6)
    rule = StraightThroughBreaking(tau=0.05)
    cal = calibrate(sim, target, parameter="G_c", start=float(sim.model.material.G_c), steps=40, rule=rule)
    soft = float(window_slope(dump_times(sim), tip_history(sim, cal.s_c, rule), target.t_start, target.t_end))
    hard = cal.verification.cracks[0]
    hard_mean = mean_speed(hard.times, hard.speeds, target.t_start, target.t_end)
    print(f"G_c = {cal.value:.2f} J/m^2, soft mean {soft:.0f} m/s, hard mean {hard_mean:.0f} m/s, "
          f"hard max {hard.max_speed:.0f} m/s")
    assert abs(soft / target.speed - 1.0) <= 0.05
    assert np.isfinite(hard_mean) and hard_mean > 0
