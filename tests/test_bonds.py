import numpy as np
import pytest

import jaxpd
from jaxpd.pd.bonds import half_offsets


def _family(dx=1e-3, m=4, **kw):
    lattice = jaxpd.Lattice(nx=30, ny=30, dx=dx, thickness=1e-3)
    return lattice, jaxpd.build_family(lattice, m * dx, 1.0, **kw)


def test_interior_node_has_48_bonds_at_m4():
    assert 2 * len(half_offsets(4e-3, 1e-3)) == 48
    _, (fam, _) = _family()
    n = np.asarray(fam.n_family())
    assert n[15, 15] == 48
    assert n[0, 0] < n[0, 15] < 48  # corner and edge nodes have fewer bonds


@pytest.mark.parametrize("periodic_y", [False, True])
def test_bonded_nodes_on_the_host_are_those_with_a_family_bond(periodic_y):
    """BondFamily.bonded (host numpy) is n_family() > 0: a plate with a hole and a body edge, where
    some nodes have no bond at all, and a strip periodic in y."""
    lattice = jaxpd.Lattice(nx=30, ny=30, dx=1e-3, thickness=1e-3)
    x, y = lattice.coordinates()
    exists = np.hypot(x - 15e-3, y - 15e-3) > 5e-3
    exists[:, :3] = False
    fam, _ = jaxpd.build_family(lattice, 3e-3, 1.0, exists=exists, periodic_y=periodic_y)
    bonded = fam.bonded()
    assert bonded.dtype == bool and bonded.shape == lattice.shape
    np.testing.assert_array_equal(bonded, np.asarray(fam.n_family()) > 0)
    assert not bonded.all() and bonded.any()


def test_linear_partial_volume_reaches_68_neighbours():
    assert 2 * len(half_offsets(4e-3, 1e-3, "linear")) == 68


def test_each_bond_is_stored_once():
    lattice, (fam, _) = _family()
    # every interior node owns half its bonds: total stored = sum over nodes of n_family / 2
    assert int(np.asarray(fam.family).sum()) * 2 == int(np.asarray(fam.n_family()).sum())


def test_precrack_removes_crossing_bonds_and_gives_reference_damage():
    sim = jaxpd.branching(1)
    damage = np.asarray(sim.model.damage(sim.state.bonds))
    # nodes next to the notch (far from its tip): 20 of 48 bonds cut; next row 13/48
    assert damage[19, 20] == pytest.approx(20 / 48, abs=1e-6)
    assert damage[20, 20] == pytest.approx(20 / 48, abs=1e-6)
    assert damage[18, 20] == pytest.approx(13 / 48, abs=1e-6)
    assert damage[19, 60] == 0.0  # ahead of the notch tip


@pytest.mark.parametrize("case, expected_ns", [(1, 271.1), (2, 135.6), (3, 67.8)])
def test_stable_step_matches_silling_askari(case, expected_ns):
    sim = jaxpd.branching(case, t_end=1e-7)
    assert sim.model.stable_dt() * 1e9 == pytest.approx(expected_ns, abs=0.1)


def test_crack_outside_plate_is_refused():
    lattice = jaxpd.Lattice(nx=10, ny=10, dx=1e-3, thickness=1e-3)
    with pytest.raises(ValueError, match="crack end point .* must lie inside the plate"):
        jaxpd.build_family(lattice, 3e-3, 1.0, cracks=(jaxpd.Segment((0, 5e-3), (20e-3, 5e-3)),))


def test_horizon_below_dx_is_refused():
    lattice = jaxpd.Lattice(nx=10, ny=10, dx=1e-3, thickness=1e-3)
    with pytest.raises(ValueError, match="horizon must be >= dx"):
        jaxpd.build_family(lattice, 0.5e-3, 1.0)


def test_segment_crossing():
    seg = jaxpd.Segment((0.0, 0.0), (1.0, 0.0))
    p = np.array([[0.5, -0.5], [0.5, 0.5], [1.5, -0.5]])
    q = np.array([[0.5, 0.5], [0.6, 0.9], [1.5, 0.5]])
    assert seg.crosses(p, q).tolist() == [True, False, False]


def test_offset_passes_cover_the_offsets_in_balanced_order():
    from jaxpd.pd.bonds import offset_passes

    for n in (1, 6, 24, 25, 40, 56, 98):
        passes = offset_passes(n, 24)
        assert [k for p in passes for k in p] == list(range(n))
        assert max(len(p) for p in passes) <= 24 and max(len(p) for p in passes) - min(len(p) for p in passes) <= 1
    assert len(offset_passes(24, 24)) == 1 and len(offset_passes(40, 24)) == 2


def test_force_in_passes_is_bitwise_the_one_loop_sum(x64, monkeypatch):
    """At δ/Δx = 5 (40 offsets: two passes, each a ``lax.cond`` branch) the force, the new bond
    history, the energy and the damage are bit for bit those of one pass over all offsets."""
    import jax
    import jax.numpy as jnp

    import jaxpd.pd.bonds as bonds

    sim = jaxpd.branching(1, dtype="float64", dx=1e-3, horizon=5e-3)
    pd, history = sim.model.pd, sim.state.bonds
    assert pd.bonds.n_offsets == 40
    u = jax.random.normal(jax.random.PRNGKey(1), (2,) + sim.lattice.shape, jnp.float64) * 3e-3 * sim.lattice.dx

    def program():  # a new function object per trace: JAX caches traces by function
        def everything(pd, u, history):
            force, new = pd(u, history)
            return force, new, pd.energy(u, history), pd.damage(new)
        return everything

    assert "cond" in str(jax.make_jaxpr(program())(pd, u, history))
    results = jax.jit(program())(pd, u, history)
    assert int(np.sum(np.asarray(history) & ~np.asarray(results[1]))) > 0  # the load breaks bonds
    monkeypatch.setattr(bonds, "MAX_OFFSETS_PER_PASS", 1000)
    assert "cond" not in str(jax.make_jaxpr(program())(pd, u, history))
    for a, b in zip(results, jax.jit(program())(pd, u, history)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
