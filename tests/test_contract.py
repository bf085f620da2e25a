"""The model contract (jaxpd.model) on tiny plates of all three models: restoring-force sign,
Newton's third law, parameter changes, and the results a run reports (jaxpd.solve.RESULTS)."""

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxpd

DX = 1e-3


@functools.cache
def _plate(kind, nx=24, ny=12, dtype=jnp.float64):
    """A small notched plate as a ``(lattice, model, history)`` of model ``kind`` (built once per session)."""
    lattice = jaxpd.Lattice(nx=nx, ny=ny, dx=DX, thickness=1e-3)
    notch = jaxpd.Segment((0.0, ny * DX / 2), (nx * DX / 3, ny * DX / 2))
    load = jaxpd.traction_load(lattice, "top", 5e6) + jaxpd.traction_load(lattice, "bottom", 5e6)
    mat = jaxpd.duran50()
    if kind == "pd":
        return lattice, *jaxpd.build_model(lattice, mat, 3 * DX, cracks=(notch,), load=load, dtype=dtype)
    if kind == "xfem":
        return lattice, *jaxpd.build_xfem_model(lattice, mat, cracks=(notch,), load=load, dtype=dtype, tip_enrichment=True,
                                                power_iterations=30)
    return lattice, *jaxpd.build_coupled_model(lattice, mat, 3 * DX, 6.5 * DX, cracks=(notch,), load=load,
                                               dtype=dtype, power_iterations=30)


def _random_dofs(model, seed=0, scale=1e-6):
    leaves, treedef = jax.tree.flatten(model.mass)
    keys = jax.random.split(jax.random.PRNGKey(seed), len(leaves))
    return jax.tree.unflatten(treedef, [scale * jax.random.normal(k, x.shape, x.dtype) for k, x in zip(keys, leaves)])


@pytest.mark.parametrize("kind", ["pd", "xfem", "coupled"])
def test_internal_force_is_the_restoring_force(x64, kind):
    """internal_force = −K d with K the stiffness action, for every model (no bond breaks at 1e-9 m)."""
    _, model, history = _plate(kind)
    d = _random_dofs(model, scale=1e-9)
    force, _ = model.internal_force(d, history)
    k_d = model.stiffness(d, history)
    for f, k in zip(jax.tree.leaves(force), jax.tree.leaves(k_d)):
        np.testing.assert_allclose(np.asarray(f), -np.asarray(k), rtol=1e-12, atol=1e-12 * float(jnp.abs(k).max()))
    energy = sum(float(jnp.vdot(x, y)) for x, y in zip(jax.tree.leaves(d), jax.tree.leaves(k_d)))
    assert energy > 0  # K is positive definite on a free, loaded plate: the force restores


def _quadratic(model, d, history) -> float:
    """½ dᵀK d (J) with K the stiffness action."""
    k_d = model.stiffness(d, history)
    return 0.5 * sum(float(jnp.vdot(x, y)) for x, y in zip(jax.tree.leaves(d), jax.tree.leaves(k_d)))


@pytest.mark.parametrize("kind", ["pd", "xfem", "coupled"])
def test_elastic_energy_depends_on_the_strains_alone(x64, kind):
    """elastic_energy is positive and unchanged by a rigid translation of the plate, and it is
    ½ dᵀK d where K is symmetric (pure PD, pure XFEM). The coupled K is not symmetric, so its
    ½ dᵀK d moves under the same translation (by the translation times the net internal force):
    the coupled energy splits each bond and element between its ends instead."""
    _, model, history = _plate(kind)
    d = _random_dofs(model, scale=1e-9)
    shift = model.grid_dofs(jnp.full((2,) + model.region().shape, 1e-6))
    moved = jax.tree.map(jnp.add, d, shift)
    energy = float(model.elastic_energy(d, history))
    assert energy > 0
    np.testing.assert_allclose(float(model.elastic_energy(moved, history)), energy, rtol=1e-9)
    if kind == "coupled":
        assert abs(_quadratic(model, moved, history) - _quadratic(model, d, history)) > 1e-3 * energy
    else:
        np.testing.assert_allclose(_quadratic(model, d, history), energy, rtol=1e-12)


def _bond_shares(force, u, history, nodes) -> float:
    """The ``nodes`` share of the bond energies, summed bond by bond in numpy: every bond from a
    node k to its partner k + ξ inside the lattice, ½ c |ξ| s² times the mean of its ends' ``nodes``."""
    b, u, nodes = force.bonds, np.asarray(u), np.asarray(nodes, float)
    p, (ny, nx) = b.halo, nodes.shape
    intact = np.asarray(force.weights(history)) > 0.5
    total = 0.0
    for n, (di, dj) in enumerate(b.offsets):
        for j in range(ny):
            for i in range(nx):
                jj, ii = j + dj, i + di
                if 0 <= jj < ny and 0 <= ii < nx and intact[n, j + p, i + p]:
                    s = np.dot(np.asarray(b.unit[n]), u[:, jj, ii] - u[:, j, i]) / float(b.length[n])
                    total += 0.5 * float(b.stiffness[n] * b.length[n]) * s * s * 0.5 * (nodes[j, i] + nodes[jj, ii])
    return total


def test_pd_energy_shares_add_up(x64):
    """PDForce.energy's ``nodes``: a node set's share is what a bond-by-bond sum gives (each
    bond's energy split evenly between its ends), all nodes give the whole energy bit for bit, and
    the shares of a set and of the rest add up to it."""
    _, model, history = _plate("pd")
    u = _random_dofs(model, scale=1e-7)
    whole = model.pd.energy(u, history)
    mask = jnp.asarray(np.random.default_rng(3).random(u.shape[1:]) < 0.4, u.dtype)
    assert float(model.pd.energy(u, history, nodes=jnp.ones_like(mask))) == float(whole)
    part, rest = (float(model.pd.energy(u, history, nodes=m)) for m in (mask, 1 - mask))
    np.testing.assert_allclose(part, _bond_shares(model.pd, u, history, mask), rtol=1e-12)
    np.testing.assert_allclose(part + rest, float(whole), rtol=1e-13)
    assert float(model.pd.energy(u, history, nodes=mask > 0.5)) == part  # a bool mask counts as 0/1
    with pytest.raises(ValueError, match=r"nodes must have shape \(12, 24\)"):
        model.pd.energy(u, history, nodes=mask[:, :-1])


def test_xfe_energy_shares_add_up(x64):
    """xfe_energy's weights: the XFE nodes' share and the other nodes' share of every element,
    standard and enriched (Heaviside and crack-tip blocks), add up to ½ dᵀK d; a node set's share
    of the standard elements is what a per-element sum of ½ u_eᵀ k_e u_e × (its corners in the
    set)/4 gives."""
    from jaxpd.xfem.element import CORNER_OFFSETS
    from jaxpd.xfem.enrichment import xfe_energy

    _, model, history = _plate("xfem")
    d = _random_dofs(model, scale=1e-9)
    args = (d[0], d[1], model.element_stiffness, model.enrichment)
    rows = jnp.asarray(np.random.default_rng(4).random(d[0].shape[1:]) < 0.5, d[0].dtype)
    whole = float(xfe_energy(*args))
    assert all(int(b.rows.shape[0]) > 0 for b in model.enrichment.blocks)  # both blocks are exercised
    np.testing.assert_allclose(float(xfe_energy(*args, rows)) + float(xfe_energy(*args, 1 - rows)), whole, rtol=1e-13)
    u, k_e, rows_h = np.asarray(d[0]), np.asarray(model.element_stiffness), np.asarray(rows)
    standard = np.asarray(model.enrichment.standard_mask)
    expected = 0.0
    for j, i in zip(*np.nonzero(standard)):
        corners = [(j + dj, i + di) for dj, di in CORNER_OFFSETS]
        u_e = np.concatenate([u[:, cj, ci] for cj, ci in corners])
        expected += 0.5 * u_e @ k_e @ u_e * sum(rows_h[c] for c in corners) / 4
    empty = eqx.tree_at(lambda e: (e.heaviside.nodes, e.tip.nodes), model.enrichment,
                        tuple(jnp.full_like(b.nodes, rows.size) for b in model.enrichment.blocks))
    np.testing.assert_allclose(float(xfe_energy(d[0], d[1], model.element_stiffness, empty, rows)), expected,
                               rtol=1e-12)


def test_a_model_without_an_energy_says_so():
    """The contract's default for a model that defines no energy is a one-line error naming it."""
    with pytest.raises(ValueError, match="^object does not define elastic_energy$"):
        jaxpd.AbstractModel.elastic_energy(object(), None, None)


@pytest.mark.parametrize("kind, rule", [("pd", None), ("pd", jaxpd.SigmoidBreaking()), ("xfem", None),
                                        ("coupled", None), ("coupled", jaxpd.SigmoidBreaking())])
def test_a_plate_at_rest_has_no_force_and_starts_like_the_force_path(x64, kind, rule):
    """At d = 0 the internal force is zero and no bond breaks (the contract initial_state relies on):
    the state it builds without the force equals, bit for bit, the one built through the force."""
    _, model, history = _plate(kind)
    if rule is not None:
        model, history = model.with_breaking_rule(rule, history)
    rest = jaxpd.initial_state(model, history)
    through_force = jaxpd.initial_state(model, history, jax.tree.map(jnp.zeros_like, model.mass))
    force, after = model.internal_force(jax.tree.map(jnp.zeros_like, model.mass), history)
    assert all(not np.asarray(f).any() for f in jax.tree.leaves(force))
    np.testing.assert_array_equal(np.asarray(after), np.asarray(history))
    for a, b in zip(jax.tree.leaves(rest), jax.tree.leaves(through_force)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert any(np.asarray(a).any() for a in jax.tree.leaves(rest.a))  # the load accelerates the plate


@pytest.mark.parametrize("periodic", [False, True])
def test_pd_forces_obey_newtons_third_law(x64, periodic):
    """Bond forces come in equal and opposite pairs: they sum to zero for any u, broken bonds or not."""
    lattice = jaxpd.Lattice(nx=20, ny=10, dx=DX, thickness=1e-3)
    model, history = jaxpd.build_model(lattice, jaxpd.duran50(), 3 * DX, periodic_y=periodic, dtype=jnp.float64)
    for seed, scale in ((0, 1e-7), (1, 1e-4)):  # 1e-4 m breaks many bonds
        u = _random_dofs(model, seed, scale)
        force, new = model.internal_force(u, history)
        scale_f = float(jnp.abs(force).max())
        assert scale_f > 0
        np.testing.assert_allclose(np.asarray(jnp.sum(force, axis=(1, 2))), 0.0, atol=1e-11 * scale_f * force[0].size)
    assert float(model.n_broken(new)) > 0  # the large displacement broke bonds


@pytest.mark.parametrize("kind", ["pd", "xfem", "coupled"])
def test_with_parameters_scales_every_stiffness_with_E(x64, kind):
    _, model, history = _plate(kind)
    d = _random_dofs(model, scale=1e-9)
    stiffer = model.with_parameters(E=2 * float(model.material.E))
    for a, b in zip(jax.tree.leaves(model.stiffness(d, history)), jax.tree.leaves(stiffer.stiffness(d, history))):
        np.testing.assert_allclose(np.asarray(b), 2 * np.asarray(a), rtol=1e-12, atol=1e-30)
    assert stiffer.stable_dt() == pytest.approx(model.stable_dt() / np.sqrt(2), rel=1e-6)
    assert float(stiffer.parameters()["E"]) == pytest.approx(2 * 65e9)
    louder = model.with_parameters(load_scale=3.0)
    for a, b in zip(jax.tree.leaves(model.load), jax.tree.leaves(louder.load)):
        np.testing.assert_allclose(np.asarray(b), 3 * np.asarray(a))


@pytest.mark.parametrize("kind", ["pd", "coupled"])
def test_s_c_and_G_c_stay_consistent(x64, kind):
    _, model, _ = _plate(kind)
    p = model.parameters()
    assert float(p["s_c"]) == pytest.approx(float(jaxpd.critical_stretch(model.material, 3 * DX)), rel=1e-12)
    tougher = model.with_parameters(G_c=4 * float(p["G_c"]))
    assert float(tougher.parameters()["s_c"]) == pytest.approx(2 * float(p["s_c"]), rel=1e-12)  # s_c ∝ sqrt(G_c)
    given = model.with_parameters(s_c=2e-3)
    q = given.parameters()
    assert float(q["s_c"]) == 2e-3
    assert float(q["G_c"]) == pytest.approx(float(jaxpd.fracture_energy(model.material, 2e-3, 3 * DX)), rel=1e-12)
    assert float(jaxpd.critical_stretch(given.material, 3 * DX)) == pytest.approx(2e-3, rel=1e-12)
    with pytest.raises(ValueError, match="s_c or G_c, not both"):
        model.with_parameters(s_c=1e-3, G_c=100.0)


def test_with_parameters_is_differentiable_and_vmappable(x64):
    _, model, history = _plate("pd")
    u = _random_dofs(model, scale=1e-9)

    def energy(E):
        m = model.with_parameters(E=E)
        return jnp.vdot(u, m.stiffness(u, history))

    E = float(model.material.E)
    assert float(jax.grad(energy)(E)) == pytest.approx(float(energy(E)) / E, rel=1e-10)  # K ∝ E
    np.testing.assert_allclose(jax.vmap(energy)(jnp.asarray([E, 2 * E])), [energy(E), 2 * energy(E)], rtol=1e-12)


def test_xfem_has_no_critical_stretch():
    _, model, _ = _plate("xfem", dtype=jnp.float32)
    assert model.parameters()["s_c"] is None
    with pytest.raises(ValueError, match="no bonds"):
        model.with_parameters(s_c=1e-3)


def test_nan_is_caught_in_arrays_past_the_xla_max_bug():
    """XLA's CPU max ignores NaN in arrays of 4096+ elements; the health check must not rely on it."""
    lattice = jaxpd.Lattice(nx=100, ny=50, dx=DX, thickness=1e-3)  # 2 × 5000 dofs ≥ 8192
    model, history = jaxpd.build_model(lattice, jaxpd.duran50(), 3 * DX)
    model = eqx.tree_at(lambda m: m.load, model, model.load.at[1, 25, 60].set(jnp.nan))
    state = jaxpd.initial_state(model, history)
    solution = jaxpd.simulate(model, state, jaxpd.CentralDifference(), 25e-9, n_steps=3)
    assert bool(solution.result == jaxpd.RESULTS.non_finite) and int(solution.state.failed_step) == 1
    assert jaxpd.RESULTS[solution.result] == jaxpd.RESULTS[jaxpd.RESULTS.non_finite]


def test_an_unstable_step_is_reported_and_the_first_failure_sticks():
    lattice, model, history = _plate("pd", dtype=jnp.float32)
    model = model.with_parameters(s_c=1.0)  # no breaking: a shattered plate is not unstable
    state = jaxpd.initial_state(model, history)
    solution = jaxpd.simulate(model, state, jaxpd.CentralDifference(), 4 * model.stable_dt(), n_steps=300)
    assert bool(solution.result == jaxpd.RESULTS.unstable)
    first = int(solution.state.failed_step)
    assert 0 < first < 300
    again = jaxpd.simulate(model, solution.state, jaxpd.CentralDifference(), 4 * model.stable_dt(), n_steps=50)
    assert int(again.state.failed_step) == first and bool(again.result == jaxpd.RESULTS.unstable)


def test_run_raises_with_what_was_observed():
    sim = jaxpd.branching(1, load=1e12, t_end=2e-6)
    with pytest.raises(jaxpd.InstabilityError, match="below the stable step"):
        jaxpd.run(sim, progress=False)


def test_simulate_saves_and_masks(x64):
    _, model, history = _plate("pd")
    state = jaxpd.initial_state(model, history)
    scheme, dt = jaxpd.CentralDifference(), 0.5 * model.stable_dt()
    whole = jaxpd.simulate(model, state, scheme, dt, n_steps=12, save=lambda m, s: s.t, save_every=4)
    np.testing.assert_allclose(np.asarray(whole.saved), [4 * dt, 8 * dt, 12 * dt], rtol=1e-12)
    part = jaxpd.simulate(model, state, scheme, dt, n_steps=12, quota=jnp.asarray(5))
    five = jaxpd.simulate(model, state, scheme, dt, n_steps=5)
    assert int(part.state.step) == 5
    for a, b in zip(jax.tree.leaves(part.state), jax.tree.leaves(five.state)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    with pytest.raises(ValueError, match="must divide"):
        jaxpd.simulate(model, state, scheme, dt, n_steps=10, save=lambda m, s: s.t, save_every=4)


@pytest.mark.parametrize("kind", ["pd", "coupled"])
def test_a_restart_recomputes_the_acceleration_of_a_changed_model(x64, kind):
    """simulate(restart=True) starts with an uncounted step of size zero: on a state its model
    stepped it changes no bit; after the model changed (here a stiffer material, breaking a
    bond at the current displacement) it gives the state the new model's acceleration and bond
    history at the same u, v and t, bit for bit those of ``acceleration``, before its steps."""
    _, model, history = _plate(kind)
    scheme, dt = jaxpd.CentralDifference(), 0.5 * model.stable_dt()
    state = jaxpd.simulate(model, jaxpd.initial_state(model, history), scheme, dt, n_steps=30).state
    for n in (1, 4):
        plain = jaxpd.simulate(model, state, scheme, dt, n_steps=n).state
        again = jaxpd.simulate(model, state, scheme, dt, n_steps=n, restart=True).state
        for a, b in zip(jax.tree.leaves(plain), jax.tree.leaves(again)):
            assert np.asarray(a).tobytes() == np.asarray(b).tobytes()
    changed = model.with_parameters(E=1.3 * float(model.material.E), s_c=0.05 * float(model.parameters()["s_c"]))
    a, bonds = jax.jit(jaxpd.solve.state.acceleration)(changed, state.u, state.bonds, state.t)
    restarted = jaxpd.simulate(changed, state, scheme, dt, n_steps=0, restart=True).state
    assert int(restarted.step) == int(state.step) and float(restarted.t) == float(state.t)
    expected = eqx.tree_at(lambda s: (s.a, s.bonds), state, (a, bonds))
    for x, y in zip(jax.tree.leaves(restarted), jax.tree.leaves(expected)):
        assert np.asarray(x).tobytes() == np.asarray(y).tobytes()
    assert int(changed.n_broken(bonds)) > int(model.n_broken(state.bonds))  # the zero step did break bonds
    with pytest.raises(ValueError, match="explicit scheme"):
        jaxpd.simulate(model, state, jaxpd.ImplicitNewmark(), dt, n_steps=2, restart=True)
