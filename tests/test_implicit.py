"""The implicit average-acceleration Newmark scheme (paper §5) and its BiCGSTAB solver."""

import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from runs import advance, energy_drift

import jaxpd
from jaxpd.solve import ImplicitNewmark
from jaxpd.solve.krylov import bicgstab

DX, DT = 1e-3, 25e-9


def _strip(nx, ny, s_c=1.0, **kw):
    lattice = jaxpd.Lattice(nx=nx, ny=ny, dx=DX, thickness=1e-3)
    return lattice, *jaxpd.build_model(lattice, jaxpd.duran50(), 4 * DX, s_c=s_c, dtype=jnp.float64, **kw)


def _bump_state(lattice, model, history):
    x, y = lattice.coordinates()
    c = (0.5 * lattice.nx * DX, 0.5 * lattice.ny * DX)
    bump = 1e-6 * np.exp(-(((x - c[0]) ** 2 + (y - c[1]) ** 2) / (5e-3) ** 2))
    return jaxpd.initial_state(model, history, np.stack([bump, 0.5 * bump]))


def advance_implicit(model, state, dt, n_steps, scheme=ImplicitNewmark()):
    """``(state, iterations, residuals)`` after ``n_steps`` implicit steps (:func:`jaxpd.simulate`)."""
    solution = jaxpd.simulate(model, state, scheme, dt, n_steps=n_steps)
    return solution.state, solution.stats["krylov_iterations"], solution.stats["krylov_residual"]


def _rel(a, b):
    return float(jnp.linalg.norm(a - b) / jnp.linalg.norm(b))


def test_bicgstab_solves_nonsymmetric_pytree_system(x64):
    rng = np.random.default_rng(0)
    n1, n2 = 12, 6  # a (2, 6) block and a (6,) block
    a = rng.normal(size=(n1 + n2, n1 + n2))
    a += np.diag(np.abs(a).sum(1) + rng.uniform(1, 5, n1 + n2))  # non-symmetric, diagonally dominant
    b = rng.normal(size=n1 + n2)
    mat = jnp.asarray(a)

    def split(v):
        return (v[:n1].reshape(2, 6), v[n1:])

    def matvec(x):
        return split(mat @ jnp.concatenate([x[0].ravel(), x[1]]))

    zero = split(jnp.zeros(n1 + n2))
    x, iterations, residual = jax.jit(lambda b: bicgstab(matvec, b, zero, split(jnp.asarray(1 / np.diag(a))),
                                                         1e-12, 100))(split(jnp.asarray(b)))
    expected = np.linalg.solve(a, b)
    np.testing.assert_allclose(np.concatenate([np.ravel(x[0]), x[1]]), expected, rtol=1e-9, atol=1e-12)
    assert 0 < int(iterations) < n1 + n2 and float(residual) <= 1e-12


def test_step_is_the_trapezoidal_rule_and_satisfies_motion(x64):
    lattice, model, history = _strip(20, 12)
    state = _bump_state(lattice, model, history)
    step = jax.jit(lambda s: ImplicitNewmark(tol=1e-13).step(model, s, DT))
    for _ in range(3):  # move off the rest state
        state = step(state)[0]
    new, stats = step(state)
    iterations, residual = stats["krylov_iterations"], stats["krylov_residual"]
    assert int(iterations) < 100 and float(residual) <= 1e-13
    # α = ¼, δ = ½: δ₁ − δ₀ = Δt (v₀ + v₁)/2 and v₁ − v₀ = Δt (a₀ + a₁)/2 ...
    np.testing.assert_allclose(new.u - state.u, 0.5 * DT * (state.v + new.v), rtol=1e-9, atol=1e-20)
    np.testing.assert_allclose(new.v - state.v, 0.5 * DT * (state.a + new.a), rtol=1e-9, atol=1e-14)
    # ... and M a₁ + K δ₁ = F at t + Δt
    balance = model.mass * new.a + model.stiffness(new.u, new.bonds) - model.load
    assert float(jnp.max(jnp.abs(balance))) < 1e-6 * float(jnp.max(jnp.abs(model.mass * new.a)))


@pytest.mark.slow
def test_implicit_matches_explicit_on_undamaged_strip(x64):
    lattice, model, history = _strip(200, 8, periodic_y=True)
    x, _ = lattice.coordinates()
    u0 = np.zeros((2,) + lattice.shape)
    u0[0] = 1e-6 * np.exp(-(((x - 60e-3) / (10 * DX)) ** 2))
    state = jaxpd.initial_state(model, history, u0)
    explicit = advance(model, state, DT, 400)
    implicit, iterations, residuals = advance_implicit(model, state, DT, 400, ImplicitNewmark())
    iterations = np.asarray(iterations)
    print(f"strip: BiCGSTAB iterations per step mean {iterations.mean():.3f}, max {iterations.max()}")
    assert int(implicit.failed_step) == -1 and bool(implicit.result == jaxpd.RESULTS.successful)
    assert np.all(iterations < 100) and iterations.max() <= 5
    assert float(jnp.max(residuals)) <= 1e-8
    assert _rel(implicit.u, explicit.u) < 1e-3  # 4.8e-4: the two schemes' O((ωΔt)²) period errors


@pytest.mark.slow
def test_prescribed_velocity_dofs_move_rigidly(x64):
    lattice, _, _ = _strip(30, 10)
    mask = np.zeros((2,) + lattice.shape, bool)
    mask[0, :, 0] = True  # left column pulled in −x
    _, model, history = _strip(30, 10, velocity_bc=(mask, np.where(mask, -0.5, 0.0)))
    state = jaxpd.initial_state(model, history)
    explicit = advance(model, state, DT, 200)
    implicit, iterations, _ = advance_implicit(model, state, DT, 200)
    np.testing.assert_allclose(implicit.u[0, :, 0], -0.5 * 200 * DT, rtol=1e-12)
    assert float(jnp.max(jnp.abs(implicit.a[0, :, 0]))) == 0.0
    np.testing.assert_allclose(implicit.v[0, :, 0], -0.5, rtol=1e-12)
    assert np.all(np.asarray(iterations) < 100)
    assert _rel(implicit.u, explicit.u) < 1e-2


@pytest.mark.slow
def test_xfem_pytree_dofs_and_padded_rows(x64):
    lattice = jaxpd.Lattice.rectangle(10e-3, 6e-3, 0.5e-3, 1e-3)
    crack = jaxpd.Segment((0.0, 3e-3), (5e-3, 3e-3))  # between node rows and columns
    load = jaxpd.traction_load(lattice, "top", 12e6) + jaxpd.traction_load(lattice, "bottom", 12e6)
    model, history = jaxpd.build_xfem_model(lattice, jaxpd.duran50(), cracks=(crack,), load=load,
                                            tip_enrichment=True, dtype=jnp.float64, power_iterations=50)
    padded = np.zeros(model.mass[1].shape[0], bool)
    padded[::7] = True  # massless rows, as unused table rows are: both schemes hold them at 0
    model = eqx.tree_at(lambda m: m.mass, model, (model.mass[0], jnp.where(padded[:, None], 0.0, model.mass[1])))
    state = jaxpd.initial_state(model, history)
    dt = DT / 4  # the step load excites the mesh's top frequencies: keep the O((ωΔt)²) scheme gap small
    explicit = advance(model, state, dt, 800)
    implicit, iterations, _ = advance_implicit(model, state, dt, 800)
    assert np.all(np.asarray(implicit.u[1])[padded] == 0)
    assert np.all(np.asarray(iterations) < 100)
    assert _rel(implicit.u[0], explicit.u[0]) < 1e-2  # 4.0e-3 (1.6e-2 at Δt/2, 4.0e-2 at Δt)
    assert _rel(implicit.u[1], explicit.u[1]) < 1e-2  # 6.0e-3


@pytest.mark.slow
def test_energy_is_conserved_without_breaking(x64):
    lattice, model, history = _strip(30, 20, s_c=1e6)  # no breaking
    state = _bump_state(lattice, model, history)

    drift, moved, state = energy_drift(model, state, lambda s: advance_implicit(model, s, DT, 100)[0], 10)  # 1000 steps
    print(f"energy drift over 1000 implicit steps: {drift:.2e}")
    assert int(model.n_broken(state.bonds)) == 0
    assert moved > 0.3
    assert drift < 1e-6  # 0.1 % asked; ~1e-10 measured (exact up to the solver tolerance)


@pytest.mark.slow
def test_branching_case1_implicit_matches_explicit_branch_point():
    sim = jaxpd.branching(1)
    assert sim.n_steps == 1840 and sim.dump_every == 80
    start = time.perf_counter()
    explicit_x = jaxpd.run(sim, progress=False).summary["branch_x_m"]
    explicit_wall = time.perf_counter() - start
    start = time.perf_counter()
    implicit = jaxpd.run(jaxpd.branching(1, scheme="implicit"), progress=False).summary
    implicit_wall = time.perf_counter() - start
    implicit_x = implicit["branch_x_m"]
    print(f"case 1: explicit {explicit_wall:.1f} s, branch x {explicit_x * 1e3:.2f} mm; implicit "
          f"{implicit_wall:.1f} s, branch x {implicit_x * 1e3:.2f} mm; BiCGSTAB iterations per step mean "
          f"{implicit['krylov_iterations_mean']:.2f}, max {implicit['krylov_iterations_max']}")
    assert implicit["status"] == "ok" and implicit["krylov_iterations_max"] < 100
    assert explicit_x is not None and abs(implicit_x - explicit_x) <= 2 * sim.lattice.dx
