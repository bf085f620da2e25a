"""Differentiable breaking rules, smooth crack observables and gradients through a run (DESIGN.md §6)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxpd
from jaxpd.grad.calibration import nominal_theta, speed_function, with_rule
from jaxpd.grad.observables import observe_run, observe_run_reverse, reach_time, soft_tip_x, tip_observable, window_slope
from jaxpd.observe import crack_state
from jaxpd.pd.breaking import HardBreaking, SigmoidBreaking, StraightThroughBreaking
from jaxpd.solve import initial_state
from jaxpd.solve.adjoint import ADJOINT, ADVANCE, RESTORE, STORE, _sweeps, checkpoint_levels, revolve_schedule

S_C = 1e-3
HISTORY = jnp.array([0.0, 0.5e-3, 0.99e-3, 1.01e-3, 2e-3, 1e3])  # s_max; 1e3 marks a pre-cracked bond


def test_breaking_rule_weights():
    hard = HardBreaking().weight(HISTORY < S_C, S_C, jnp.float32)
    sigmoid = SigmoidBreaking(tau=0.05).weight(HISTORY, S_C, jnp.float32)
    sharp = SigmoidBreaking(tau=1e-4).weight(HISTORY, S_C, jnp.float32)
    ste = StraightThroughBreaking(tau=0.05).weight(HISTORY, S_C, jnp.float32)
    np.testing.assert_array_equal(ste, hard)
    assert np.all((sigmoid > 0) & (sigmoid < 1) | (sigmoid == 0) | (sigmoid == 1))
    assert np.all(np.diff(np.asarray(sigmoid)) < 0) and sigmoid[-1] == 0.0
    np.testing.assert_allclose(sharp, hard, atol=1e-6)


def test_straight_through_tangent_is_the_sigmoid_tangent():
    def tangent(rule):
        return jax.jvp(lambda s_c: rule.weight(HISTORY, s_c, jnp.float32), (S_C,), (S_C,))[1]

    ste, sig = tangent(StraightThroughBreaking(tau=0.05)), tangent(SigmoidBreaking(tau=0.05))
    np.testing.assert_allclose(ste, sig, rtol=1e-5, atol=1e-7)
    grad = jax.grad(lambda s_c: StraightThroughBreaking(tau=0.05).weight(HISTORY, s_c, jnp.float32).sum())(S_C)
    np.testing.assert_allclose(grad * S_C, ste.sum(), rtol=1e-5)


@pytest.mark.slow
def test_straight_through_run_equals_hard_run_and_has_a_tangent():
    sim = jaxpd.crack_speed(1, t_end=14e-6)
    hard = jaxpd.run(sim, progress=False)
    model, history0 = with_rule(sim, StraightThroughBreaking(tau=0.05))
    observe = tip_observable(sim.lattice, sim.cracks[0])

    @jax.jit
    def run(s_c):
        m = model.with_parameters(s_c=s_c)
        return observe_run(m, initial_state(m, history0), sim.dt, sim.n_steps // sim.dump_every, sim.dump_every,
                           lambda mm, s: (mm.pd.n_broken(s.bonds), mm.pd.weights(s.bonds), observe(mm, s)))

    (n_broken, weights, _), (_, _, tips_dot) = jax.jvp(run, (model.pd.s_c,), (model.pd.s_c,))
    np.testing.assert_array_equal(np.asarray(n_broken), hard.n_broken)
    hard_weights = np.asarray(sim.model.pd.weights(hard.state.bonds))
    np.testing.assert_array_equal(np.asarray(weights[-1]), hard_weights)
    assert hard.summary["tip_x_m"][0] > 60e-3  # the crack has grown
    assert np.all(np.isfinite(tips_dot)) and np.abs(tips_dot).max() > 1e-4  # m per unit log s_c


def test_soft_tip_x_counts_cracked_columns_on_a_clean_field(x64):
    sim = jaxpd.crack_speed(1, t_end=1e-6)
    lattice, crack = sim.lattice, sim.cracks[0]
    x, y = lattice.coordinates()
    row = int(np.argmin(np.abs(y[:, 0] - 20e-3)))
    for n_columns in (0, 1, 17, 50):
        field = np.zeros(lattice.shape)
        field[row, (x[row] > crack.end[0]) & (x[row] < crack.end[0] + n_columns * lattice.dx)] = 1.0
        soft = float(soft_tip_x(jnp.asarray(field, jnp.float64), lattice, crack))
        tolerance = 3e-6 * lattice.dx * max(n_columns, 1)
        assert soft == pytest.approx(crack.end[0] + n_columns * lattice.dx, abs=tolerance)
        if n_columns:  # the hard tip is the last cracked node, half a cell behind the column edge
            hard_tip = crack_state(field, lattice, crack).tips[0, 0]
            assert soft - 0.5 * lattice.dx == pytest.approx(hard_tip, abs=tolerance)


def test_window_slope_of_a_linear_series():
    times = np.arange(11) * 2e-6
    values = jnp.asarray(0.05 + 1580.0 * times)
    assert float(window_slope(times, values, 6e-6, 16e-6)) == pytest.approx(1580.0, rel=1e-5)
    with pytest.raises(ValueError, match="at least two dumps"):
        window_slope(times, values, 5e-6, 5.5e-6)


def test_reach_time():
    times = np.arange(11) * 1.0
    tips = jnp.asarray(0.1 * times)
    sharp = float(reach_time(times, tips, 0.45, width=1e-4))
    assert 4.0 <= sharp <= 5.0  # the tip passes 0.45 between t = 4 and t = 5
    smooth = jax.grad(lambda x: reach_time(times, tips + x, 0.45, width=0.05))(0.0)
    assert float(smooth) < 0  # a tip further ahead reaches the target earlier
    assert float(reach_time(times, tips, 5.0, width=1e-4)) == pytest.approx(10.0)  # never: the last dump


def test_checkpoint_levels():
    assert checkpoint_levels(80) == (4, 4, 5) and checkpoint_levels(20) == (4, 5)
    assert checkpoint_levels(1) == () and checkpoint_levels(7) == (7,) and checkpoint_levels(8) == (2, 4)
    for n in range(1, 200):
        assert int(np.prod(checkpoint_levels(n))) == n


def _replay(n_steps, snapshots):
    """Run ``revolve_schedule`` on step indices: the adjoints' order and the runs of each step."""
    stores, actions = revolve_schedule(n_steps, snapshots)
    slots = {int(slot): i for i, slot in enumerate(stores) if slot >= 0}
    assert stores[0] == 0 and len(slots) == np.count_nonzero(stores >= 0)
    runs, here, adjoints = np.ones(n_steps, int), None, []
    for kind, arg in actions:
        if kind == ADVANCE:
            runs[here] += 1
            here += 1
        elif kind == STORE:
            slots[int(arg)] = here
        elif kind == RESTORE:
            here = slots[int(arg)]
        else:
            assert kind == ADJOINT and arg == here  # the adjoint of step i needs state i in hand
            adjoints.append(int(arg))
    assert set(slots) <= set(range(snapshots))
    return adjoints, runs


# one snapshot reruns quadratically: its 1600-step schedule is left out
@pytest.mark.parametrize("n_steps, snapshots", [(n, s) for n in (1, 2, 7, 80, 1600) for s in (1, 2, 3, 8)
                                                if not (s == 1 and n > 80)])
def test_revolve_schedule_reverses_every_step_within_its_sweeps(n_steps, snapshots):
    adjoints, runs = _replay(n_steps, snapshots)
    assert adjoints == list(range(n_steps - 1, -1, -1))
    bound = n_steps if snapshots == 1 else _sweeps(n_steps, snapshots - 1) + 1
    assert runs.max() <= bound


def test_revolve_schedule_for_the_benchmark():
    _, runs = _replay(1600, 8)
    assert runs.max() == 6 and runs.sum() / 1600 < 5.3  # 7 free slots: C(13, 6) = 1716 >= 1600
    with pytest.raises(ValueError, match="snapshots"):
        revolve_schedule(10, 0)


@pytest.fixture(scope="module")
def relaxed64():
    """Soda-lime case 1, float64, 16 µs, sigmoid breaking: ``(f, model, history0, theta)`` with
    ``f(model, history0, theta)`` the soft mean speed over 6–16 µs (model as an argument: fast compile)."""
    previous = jax.config.jax_enable_x64
    jax.config.update("jax_enable_x64", True)
    sim = jaxpd.crack_speed(1, dtype="float64", t_end=16e-6)
    f, model, history0 = speed_function(sim, SigmoidBreaking(tau=0.05), 6e-6, 16e-6)
    yield f, model, history0, nominal_theta(sim)
    jax.config.update("jax_enable_x64", previous)


@pytest.mark.slow
def test_jvp_matches_central_differences(x64, relaxed64):
    f, model, history0, theta = relaxed64
    value = jax.jit(f)
    jvp = jax.jit(lambda m, h, p, e: jax.jvp(lambda q: f(m, h, q), (p,), (e,)))
    for i, name in enumerate(("s_c", "E", "load_scale")):
        e = jnp.zeros(3).at[i].set(theta[i])  # d speed / d log(parameter)
        v0, slope = jvp(model, history0, theta, e)
        h = 1e-5
        fd = (value(model, history0, theta + h * e) - value(model, history0, theta - h * e)) / (2 * h)
        print(f"{name}: jvp {float(slope):.6g}, fd {float(fd):.6g}, rel {abs(float(slope - fd) / float(fd)):.1e}")
        assert 1000 < float(v0) < 3000
        assert abs(float(slope)) > 100.0, name  # m/s per unit log parameter
        assert abs(float(slope - fd)) <= 1e-3 * abs(float(fd)), (name, float(slope), float(fd))


@pytest.mark.slow
def test_forward_and_reverse_mode_agree(x64, relaxed64):
    f, model, history0, theta = relaxed64
    jac = jax.jit(jax.jacfwd(f, argnums=2))(model, history0, theta)
    grad = jax.jit(jax.grad(f, argnums=2))(model, history0, theta)  # nested checkpointed scans
    print("reverse (nested) vs forward, relative:", np.abs((grad - jac) / jac))
    np.testing.assert_allclose(grad * theta, jac * theta, rtol=1e-6)
    sim = jaxpd.crack_speed(1, dtype="float64", t_end=16e-6)
    binomial = speed_function(sim, SigmoidBreaking(tau=0.05), 6e-6, 16e-6, snapshots=3)[0]
    value, grad = jax.jit(jax.value_and_grad(binomial, argnums=2))(model, history0, theta)
    print("reverse (binomial, 3 snapshots) vs forward, relative:", np.abs((grad - jac) / jac))
    assert float(value) == pytest.approx(float(f(model, history0, theta)), rel=1e-12)
    np.testing.assert_allclose(grad * theta, jac * theta, rtol=1e-6)


@pytest.mark.slow
def test_binomial_reverse_mode_differentiates_the_initial_history(x64):
    sim = jaxpd.crack_speed(1, dtype="float64", t_end=4e-6)
    rule = SigmoidBreaking(tau=0.05)
    model, history0 = with_rule(sim, rule)
    n_dumps = sim.n_steps // sim.dump_every

    def observe(m, state):  # total damage: it moves with every bond's history
        return jnp.sum(m.damage(state.bonds))

    def totals(h, snapshots):
        if snapshots is None:
            return observe_run(model, initial_state(model, h), sim.dt, n_dumps, sim.dump_every, observe)
        return observe_run_reverse(model, h, sim.dt, n_dumps, sim.dump_every, observe, snapshots=snapshots)

    direction = jnp.asarray(np.random.default_rng(0).uniform(0.0, float(model.pd.s_c), history0.shape))
    history = history0 + direction  # s_max in (0, s_c): the sigmoid is not saturated
    weights = jnp.arange(n_dumps + 1.0)
    slope = jax.jvp(lambda h: weights @ totals(h, None), (history,), (direction,))[1]
    grad = jax.grad(lambda h: weights @ totals(h, 4))(history)
    assert abs(float(slope)) > 1.0
    assert float(jnp.vdot(grad, direction)) == pytest.approx(float(slope), rel=1e-6)
