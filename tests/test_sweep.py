"""Sweeps: vmapped members equal lone runs, padding is exact, buckets, per-member failure,
sharding over two fake CPU devices, the sweep file and the command line."""

import json
import os
import subprocess
import sys

import jax.numpy as jnp
import numpy as np
import pytest

from runs import advance

import jaxpd
from jaxpd.cases import delta_study, m_study, parameter_study
from jaxpd.io.sweep_file import read_sweep
from jaxpd.sweeps import padding, plan_buckets, sweep

T_END = 24e-6  # the case-1 crack has grown ~15 mm by then


def _alone(sim):
    return jaxpd.run(sim, progress=False)


def _same_run(member, alone):
    assert member.status == "ok"
    np.testing.assert_array_equal(member.times, alone.times)
    np.testing.assert_array_equal(member.damage, alone.damage)
    np.testing.assert_array_equal(np.asarray(member.state.u), np.asarray(alone.state.u))
    np.testing.assert_array_equal(np.asarray(member.state.bonds), np.asarray(alone.state.bonds))
    assert member.summary["tip_x_m"] == alone.summary["tip_x_m"]


@pytest.mark.slow
def test_vmapped_member_equals_lone_run_float64(x64):
    sims = [jaxpd.branching(1, load=load, t_end=T_END, dtype="float64") for load in (11e6, 12e6, 13e6)]
    result = sweep(sims, batch_size=3, progress=False)
    assert [b["members"] for b in result.buckets] == [[0, 1, 2]] and result.buckets[0]["group_size"] == 3
    alone = _alone(sims[1])
    assert alone.summary["tip_x_m"][0] > 60e-3  # the crack has grown: the comparison means something
    _same_run(result.members[1], alone)
    tips = [m.summary["tip_x_m"][0] for m in result.members]
    assert tips[0] <= tips[1] <= tips[2] and tips[0] < tips[2]  # a larger load drives the crack further


@pytest.mark.slow
def test_padding_to_a_larger_capacity_is_exact(x64):
    sim = jaxpd.branching(1, t_end=T_END, dtype="float64")
    wide = jaxpd.branching(1, horizon=6e-3, dx=1e-3, dtype="float64")
    cap = padding.union([padding.capacity_of(sim.model), padding.capacity_of(wide.model)])
    cap = padding.Capacity(shape=(cap.shape[0] + 5, cap.shape[1] + 3), offsets=cap.offsets)
    assert len(cap.offsets) > sim.model.pd.bonds.n_offsets
    model, state = padding.pad_model(sim.model, cap, sim.lattice.dx), padding.pad_state(sim.state, sim.model, cap)
    plain = advance(sim.model, sim.state, sim.dt, sim.n_steps)
    padded = padding.unpad_state(advance(model, state, sim.dt, sim.n_steps), sim.model, cap)
    assert float(jnp.max(sim.model.damage(plain.bonds))) > 0.5
    for name in ("u", "v", "a", "bonds"):
        np.testing.assert_array_equal(np.asarray(getattr(padded, name)), np.asarray(getattr(plain, name)))
    full = advance(model, state, sim.dt, sim.n_steps)
    ny, nx = sim.lattice.shape
    assert float(jnp.max(jnp.abs(full.u[:, ny:, :]))) == 0.0 and float(jnp.max(jnp.abs(full.u[:, :, nx:]))) == 0.0


@pytest.mark.slow
def test_mixed_horizons_in_one_bucket_equal_lone_runs(x64):
    sims = [jaxpd.branching(1, dx=1e-3, horizon=h, t_end=T_END, dtype="float64") for h in (3e-3, 4e-3)]
    result = sweep(sims, max_waste=10.0, batch_size=2, progress=False)
    assert result.buckets[0]["members"] == [0, 1]
    assert result.buckets[0]["capacity"]["n_offsets"] == sims[1].model.pd.bonds.n_offsets
    _same_run(result.members[0], _alone(sims[0]))


@pytest.mark.slow
def test_coupled_members_equal_lone_runs(x64):
    sims = [jaxpd.crack_speed(1, model="coupled", load=load, t_end=T_END, dtype="float64") for load in (13e6, 14e6)]
    result = sweep(sims, batch_size=2, progress=False)
    assert len(result.buckets) == 1 and result.buckets[0]["capacity"] is None  # same shapes, no padding
    alone = _alone(sims[1])
    member = result.members[1]
    assert alone.summary["tip_x_m"][0] > 55e-3
    np.testing.assert_array_equal(member.damage, alone.damage)
    for a, b in zip(member.state.u, alone.state.u):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.slow
def test_implicit_members_equal_lone_runs(x64):
    """Sweeps take any scheme: implicit members of one program equal their lone implicit runs."""
    sims = [jaxpd.branching(1, load=load, t_end=4e-6, dump_interval=2e-6, dtype="float64", scheme="implicit")
            for load in (12e6, 13e6)]
    result = sweep(sims, batch_size=2, progress=False)
    assert len(result.buckets) == 1
    for member, sim in zip(result.members, sims):
        _same_run(member, _alone(sim))


@pytest.mark.slow
def test_float32_members_match_lone_runs():
    sims = [jaxpd.branching(1, load=load) for load in (12e6, 13e6)]
    result = sweep(sims, batch_size=2, progress=False)
    for member, sim in zip(result.members, sims):
        alone = _alone(sim)
        assert alone.summary["branch_x_m"] is not None
        assert abs(member.summary["branch_x_m"] - alone.summary["branch_x_m"]) <= sim.lattice.dx


def test_unstable_member_fails_alone(x64):
    good = [jaxpd.branching(1, load=load, t_end=T_END, dtype="float64") for load in (12e6, 13e6)]
    dt = 4 * good[0].model.stable_dt()
    bad = jaxpd.branching(1, t_end=good[0].n_steps * dt, dt=dt, dump_interval=good[0].dump_every * dt,
                          allow_unstable=True, dtype="float64")
    assert bad.n_steps == good[0].n_steps
    result = sweep([good[0], bad, good[1]], max_waste=10.0, batch_size=3, progress=False)
    assert len(result.buckets) == 1  # the failure is isolated inside one vmapped program
    failed = result.members[1]
    assert failed.status == "failed" and 0 < failed.failed_step < good[0].dump_every
    assert failed.summary["status"] == "failed" and len(failed.times) == 1
    assert [row["status"] for row in result.table()] == ["ok", "failed", "ok"]
    _same_run(result.members[2], _alone(good[1]))


_SHARDED = """
import json, sys
import jax
jax.config.update("jax_enable_x64", True)
import numpy as np
import jaxpd
from jaxpd.sweeps import sweep
assert len(jax.devices()) == 2, jax.devices()
sims = [jaxpd.branching(1, load=l, t_end=16e-6, dtype="float64") for l in (11e6, 12e6, 13e6)]
both = sweep(sims, batch_size=4, progress=False)
one = sweep(sims, devices=jax.devices()[:1], batch_size=3, progress=False)
default = sweep(sims, progress=False)
same = all(np.array_equal(a.damage, b.damage) and np.array_equal(np.asarray(a.state.u), np.asarray(b.state.u))
           for a, b in zip(both.members, one.members))
print(json.dumps(dict(same=bool(same), groups=[b["group_size"] for b in both.buckets + default.buckets],
                      grown=max(float(m.damage[-1].max()) for m in both.members))))
"""


@pytest.mark.slow
def test_sharded_over_two_fake_devices_equals_unsharded():
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2", JAX_PLATFORMS="cpu")
    out = subprocess.run([sys.executable, "-c", _SHARDED], env=env, capture_output=True, text=True, check=True)
    report = json.loads(out.stdout.strip().splitlines()[-1])
    assert report["groups"] == [4, 2]  # a multiple of the two devices; by default one member per CPU device
    assert report["grown"] > 0.5
    assert report["same"]


@pytest.mark.slow
def test_buckets_bound_the_padding_waste():
    study = m_study("branching", ms=(2, 3, 4, 5), dx=1e-3)
    sims = study.simulations
    assert [len(b) for b in plan_buckets(sims, max_waste=100.0)] == [4]
    assert plan_buckets(sims, max_waste=0.0) == [[0], [1], [2], [3]]
    own = [padding.capacity_of(s.model).work * s.n_steps for s in sims]
    for waste in (0.25, 0.5):
        buckets = plan_buckets(sims, max_waste=waste)
        assert sorted(k for b in buckets for k in b) == [0, 1, 2, 3]
        for b in buckets:
            cap = padding.union(padding.capacity_of(sims[k].model) for k in b)
            assert cap.work * sims[0].n_steps * len(b) <= (1 + waste) * sum(own[k] for k in b)
    same_shape = parameter_study("branching", "load", [10e6, 11e6, 12e6]).simulations
    assert plan_buckets(same_shape, max_waste=0.0) == [[0, 1, 2]]


def test_sweep_file_and_table(tmp_path):
    study = delta_study("crack_speed", cases=(1,), t_end=6e-6)
    extra = parameter_study("crack_speed", "load", [12e6], t_end=6e-6)
    out = tmp_path / "sweep.h5"
    result = sweep(study.simulations + extra.simulations, out, labels=study.labels + extra.labels,
                   study=study.describe(), progress=False)
    data = read_sweep(out)
    assert data.labels == ["case 1: delta=4 mm", "load=1.2e+07"]
    assert data.status == ["ok", "ok"] and data.study["study"] == "delta"
    for run, member in zip(data.runs, result.members):
        np.testing.assert_array_equal(run.damage, member.damage)
        np.testing.assert_array_equal(run.times, member.times)
        assert run.summary["status"] == "ok" and run.lattice == member.simulation.lattice
    assert data.table == json.loads(json.dumps(result.table()))
    with pytest.raises(ValueError, match="sweep file"):
        jaxpd.read(out)


@pytest.mark.slow
def test_materials_share_a_bucket(x64):
    study = parameter_study("branching", "material", ["duran50", "soda_lime"], t_end=T_END, dtype="float64")
    assert study.labels == ["material=duran50", "material=soda_lime"]
    result = study.run(batch_size=2, progress=False)
    assert len(result.buckets) == 1
    assert [m.simulation.config["material"] for m in result.members] == ["duran50", "soda_lime"]
    _same_run(result.members[1], _alone(study.simulations[1]))
    assert result.members[0].summary["tip_x_m"] != result.members[1].summary["tip_x_m"]


def test_bad_sweep_input():
    sim = jaxpd.branching(1, t_end=1e-6)
    with pytest.raises(ValueError, match="batch_size must be an integer >= 1"):
        sweep([sim], batch_size=0)
    with pytest.raises(ValueError, match="max_waste must be >= 0"):
        sweep([sim], max_waste=-1)
    with pytest.raises(ValueError, match="parameter must be one of"):
        parameter_study("branching", "colour", [1])
    with pytest.raises(ValueError, match="at least one member"):
        sweep([])
    with pytest.raises(ValueError, match="material must be one of"):
        parameter_study("branching", "material", ["glass"])


@pytest.mark.slow
def test_batch_size_bounds_groups_and_keeps_results(x64):
    sims = [jaxpd.branching(1, load=load, t_end=8e-6, dtype="float64") for load in (11e6, 12e6, 13e6)]
    whole = sweep(sims, batch_size=3, progress=False)
    grouped = sweep(sims, batch_size=2, progress=False)
    single = sweep(sims, progress=False)
    assert [r.buckets[0]["group_size"] for r in (whole, grouped, single)] == [3, 2, 1]
    for a, b, c in zip(whole.members, grouped.members, single.members):
        np.testing.assert_array_equal(np.asarray(a.state.u), np.asarray(b.state.u))
        np.testing.assert_array_equal(np.asarray(a.state.u), np.asarray(c.state.u))


@pytest.mark.slow
def test_sweep_command(tmp_path):
    out = tmp_path / "loads.h5"
    run = subprocess.run([sys.executable, "-m", "jaxpd.cli", "sweep", "load", "branching", "--values", "11e6,13e6",
                          "--t-end", "4e-6", "--out", str(out), "--quiet", "--json"], capture_output=True, text=True)
    assert run.returncode == 0, run.stderr
    report = json.loads(run.stdout.strip().splitlines()[-1])
    assert [m["label"] for m in report["members"]] == ["load=1.1e+07", "load=1.3e+07"]
    assert read_sweep(out).status == ["ok", "ok"]
    info = subprocess.run([sys.executable, "-m", "jaxpd.cli", "info", str(out), "--json"], capture_output=True,
                          text=True)
    assert info.returncode == 0, info.stderr
    assert [r["label"] for r in json.loads(info.stdout)["table"]] == ["load=1.1e+07", "load=1.3e+07"]
    bad = subprocess.run([sys.executable, "-m", "jaxpd.cli", "sweep", "load", "branching", "--values", "x"],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "--values" in bad.stderr


@pytest.mark.slow
def test_delta_study_converges():
    result = delta_study("branching").run(progress=False)
    rows = result.table()
    print(json.dumps(rows))
    assert [r["status"] for r in rows] == ["ok"] * 3
    branch = [r["branch_x_m"] for r in rows]
    assert all(b is not None and 64e-3 <= b <= 76e-3 for b in branch)
    assert abs(branch[1] - branch[2]) <= 3e-3


@pytest.mark.slow
def test_adaptive_member_runs_alone_and_equals_a_lone_run(tmp_path):
    """An adaptive member (its region switches on the host) runs in a bucket of one after the
    vmapped buckets: its dumps, final state, summary and switch log are those of jaxpd.run, and
    the sweep file holds its dumps and their regions. One whose division gives up (its blocks
    full) is reported failed with the dumps before, and the sweep goes on."""
    sims = [jaxpd.crack_speed(1, model="adaptive", t_end=12e-6), jaxpd.crack_speed(1, t_end=12e-6),
            jaxpd.crack_speed(1, model="adaptive", t_end=12e-6)]
    move, calls = sims[2].adapt.move, []

    def full(model, state, *args, **kwargs):
        calls.append(int(state.step))
        if len(calls) == 3:
            raise ValueError("the adaptive model's enriched blocks are full: raise element_capacity")
        return move(model, state, *args, **kwargs)

    sims[2].adapt.move = full
    out = tmp_path / "sweep.h5"
    result = sweep(sims, out, progress=False)
    assert [b["members"] for b in result.buckets] == [[1], [0], [2]] and result.buckets[1]["adaptive"]
    failed = result.members[2]
    assert failed.status == "failed" and "element_capacity" in failed.result and failed.failed_step == calls[-1]
    assert 0 < len(failed.times) < len(result.members[0].times)
    assert [row["status"] for row in result.table()] == ["ok", "ok", "failed"]
    member, alone = result.members[0], _alone(sims[0])
    assert member.status == "ok" and alone.summary["adaptive"]["switches"]
    np.testing.assert_array_equal(member.damage, alone.damage)
    for a, b in zip(member.state.u, alone.state.u):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert member.summary["adaptive"]["switches"] == alone.summary["adaptive"]["switches"]
    assert member.summary["tip_x_m"] == alone.summary["tip_x_m"]
    data = read_sweep(out).runs[0]
    np.testing.assert_array_equal(data.damage, member.damage)
    assert data.regions.shape == member.damage.shape and not np.array_equal(data.regions[0], data.regions[-1])
