"""The fields a run keeps and saves: nodal displacement and velocity per dump, and the bond table
with its intact flags, checked against the model's own damage and broken-bond count."""

import numpy as np
import pytest

import jaxpd
from jaxpd.geometry import Lattice
from jaxpd.materials import duran50
from jaxpd.pd import build_model
from jaxpd.pd.table import bond_table, intact_flags


@pytest.fixture(scope="module")
def pd_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("fields") / "pd.h5"
    return jaxpd.run(jaxpd.branching(1, t_end=12e-6, load=20e6), out, save_fields=True, progress=False), out


def _damage_from_table(table, intact, n_nodes):
    """φ per node from the listed bonds: 1 − intact / family over both ends of every bond."""
    family = np.bincount(table.pairs.ravel(), minlength=n_nodes)
    kept = np.bincount(table.pairs[intact].ravel(), minlength=n_nodes)
    return np.where(family > 0, 1 - kept / np.maximum(family, 1), 0.0)


def test_result_keeps_fields_of_every_dump(pd_run):
    result, _ = pd_run
    n, (ny, nx) = len(result.times), result.simulation.lattice.shape
    assert result.displacement.shape == result.velocity.shape == (n, 2, ny, nx)
    assert result.displacement.dtype == result.velocity.dtype == np.float32  # the run's dtype
    np.testing.assert_array_equal(result.displacement[-1], np.asarray(result.state.u))
    np.testing.assert_array_equal(result.velocity[-1], np.asarray(result.state.v))
    assert np.all(result.displacement[0] == 0) and np.abs(result.velocity[-1]).max() > 0


def test_bond_flags_reproduce_damage_and_broken_count(pd_run):
    result, _ = pd_run
    table, lattice = result.bonds, result.simulation.lattice
    assert table.n_bonds == result.simulation.model.counts()["n_bonds"]
    np.testing.assert_array_equal(result.bond_intact[0], ~table.precracked)
    assert table.precracked.sum() > 0 and (~result.bond_intact[-1]).sum() > table.precracked.sum()  # it grew
    for k in range(len(result.times)):
        assert (~result.bond_intact[k]).sum() == result.n_broken[k]
        np.testing.assert_allclose(_damage_from_table(table, result.bond_intact[k], lattice.n_nodes),
                                   result.damage[k].ravel(), atol=1e-6)
    assert not np.any(~result.bond_intact[-1] & ~table.breakable & ~table.precracked)  # no-fail bonds hold


def test_bond_table_is_every_pair_within_the_horizon_once():
    lattice = Lattice(nx=9, ny=7, dx=1e-3, thickness=1e-3)
    crack = jaxpd.Segment((0.0, 3.5e-3), (4e-3, 3.5e-3))
    model, history = build_model(lattice, duran50(), horizon=3e-3, cracks=(crack,), dtype=np.float32)
    table = bond_table(model, lattice, history)
    p = lattice.points()
    dist = np.linalg.norm(p[:, None] - p[None], axis=-1)
    i, j = np.nonzero(np.triu(dist <= 3e-3 * (1 + 1e-9), k=1))
    assert {tuple(sorted(e)) for e in table.pairs.tolist()} == set(zip(i.tolist(), j.tolist()))
    assert table.n_bonds == len(i)
    np.testing.assert_array_equal(table.points, p[table.pairs])
    crosses = crack.crosses(table.points[:, 0], table.points[:, 1])
    np.testing.assert_array_equal(table.precracked, crosses)
    np.testing.assert_array_equal(intact_flags(model, history), ~crosses)


def test_coupled_bonds_have_a_pd_end():
    sim = jaxpd.branching(1, t_end=2e-6, model="coupled")
    table = bond_table(sim.model, sim.lattice, sim.state.bonds)
    region = sim.model.region().ravel()
    assert table.n_bonds == sim.model.counts()["n_bonds"]
    assert np.all((region[table.pairs] != jaxpd.REGIONS["xfe"]).any(axis=1))
    damage = _damage_from_table(table, ~table.precracked, sim.lattice.n_nodes)
    pd_nodes = np.isin(region, (jaxpd.REGIONS["pd"], jaxpd.REGIONS["coupling_pd"]))  # φ is 0 on XFE nodes
    assert damage[pd_nodes].max() > 0
    np.testing.assert_allclose(damage[pd_nodes], np.asarray(sim.model.damage(sim.state.bonds)).ravel()[pd_nodes],
                               atol=1e-6)


def test_file_saves_the_same_fields_and_resume_keeps_them(pd_run):
    result, out = pd_run
    data = jaxpd.read(out)
    np.testing.assert_array_equal(data.displacement, result.displacement)
    np.testing.assert_array_equal(data.velocity, result.velocity)
    np.testing.assert_array_equal(data.bond_intact, result.bond_intact)
    np.testing.assert_array_equal(data.bonds.pairs, result.bonds.pairs)
    np.testing.assert_array_equal(data.bonds.precracked, result.bonds.precracked)
    assert data.damage.dtype == np.float32
    again = jaxpd.resume(out)  # a finished file: from its last checkpoint, fields read back
    np.testing.assert_array_equal(again.bond_intact, result.bond_intact)
    np.testing.assert_array_equal(again.velocity, result.velocity)


def test_fields_can_be_left_out(tmp_path):
    result = jaxpd.run(jaxpd.branching(1, t_end=2e-6), tmp_path / "a.h5", keep_fields=False, progress=False)
    assert result.displacement is result.velocity is result.bonds is result.bond_intact is None
    data = jaxpd.read(tmp_path / "a.h5")
    assert data.displacement is data.velocity is data.bonds is data.bond_intact is None
