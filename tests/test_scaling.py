"""One plate over several devices and processes: bitwise the results of one device (docs/scaling.md)."""

import json
import os
import socket
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from runs import cli

import jaxpd
from jaxpd.pd.slabs import from_slabs, join_columns, to_columns, to_slabs

# A child process with two CPU devices: each check runs on one device and on both, in float64.
TWO_DEVICES = textwrap.dedent("""
    import json, sys
    import equinox as eqx
    import jax
    jax.config.update("jax_enable_x64", True)
    import numpy as np
    import jaxpd
    from jaxpd.io.hdf5 import read_checkpoint
    from jaxpd.problem.rebuild import simulation_of
    from jaxpd.run.devices import shard
    assert len(jax.devices()) == 2
    out = {}
    energy = eqx.filter_jit(lambda m, u, h: m.elastic_energy(u, h))

    def same(a, b):
        return bool(np.array_equal(np.asarray(a), np.asarray(b)))

    for model in sys.argv[2].split(","):
        sim = jaxpd.branching(1, model=model, dtype="float64", t_end=12e-6)
        left = (sim.lattice.coordinates()[0] < 0.5 * sim.lattice.length).astype(float)  # a node set across the cut
        one = jaxpd.run(sim, progress=False)
        split = shard(sim, 2)
        two = jaxpd.run(split, sys.argv[1] + f"/{model}.h5", progress=False, save_fields=True)
        back = jaxpd.read(sys.argv[1] + f"/{model}.h5")
        out[model] = dict(
            grown=int(one.n_broken[-1] - one.n_broken[0]),
            damage=same(one.damage, two.damage) and same(one.damage, back.damage),
            n_broken=same(one.n_broken, two.n_broken),
            displacement=same(one.displacement, two.displacement) and same(one.displacement, back.displacement),
            bond_intact=same(one.bond_intact, two.bond_intact),
            split=str(split.state.bonds.sharding.spec),
            energy=abs(1 - float(energy(split.model, two.state.u, two.state.bonds))
                       / float(energy(sim.model, one.state.u, one.state.bonds))),
            share=abs(1 - float(split.model.pd_window()[0].energy(two.displacement[-1], two.state.bonds, nodes=left))
                      / float(sim.model.pd_window()[0].energy(one.displacement[-1], one.state.bonds, nodes=left)))
            if model == "pd" else 0.0)
        # the checkpoint is stored as one device holds it, and resumes on two devices
        saved = read_checkpoint(sys.argv[1] + f"/{model}.h5").leaves
        out[model]["checkpoint"] = all(same(a, b) for a, b in zip(saved, jax.tree.leaves(one.state)))
        again = jaxpd.resume(sys.argv[1] + f"/{model}.h5", shard(simulation_of(sys.argv[1] + f"/{model}.h5"), 2),
                             progress=False)
        out[model]["resumed"] = same(again.damage, one.damage) and same(split.model.pd.whole_history(
            again.state.bonds), one.state.bonds)

    # a strip periodic in y, with the hard rule and with a sigmoid one: the force and the new history
    lat = jaxpd.Lattice.rectangle(0.03, 0.01, 1e-3, 1e-3)
    force = eqx.filter_jit(lambda m, u, h: m.internal_force(u, h))  # both compiled, as in a run
    damage = eqx.filter_jit(lambda m, h: m.damage(h))
    u = np.random.default_rng(0).normal(0.0, 1e-5, (2,) + lat.shape)
    for rule in ("hard", "sigmoid"):
        model, history = jaxpd.build_model(lat, jaxpd.duran50(), 3e-3, periodic_y=True, dtype="float64")
        sim = jaxpd.make_simulation("strip", model, history, lattice=lat, dt=1e-8, t_end=1e-8, dump_interval=1e-8)
        if rule == "sigmoid":
            sim.model, history = sim.model.with_breaking_rule(jaxpd.SigmoidBreaking(tau=0.05), sim.state.bonds)
            sim.state = jaxpd.initial_state(sim.model, history)
        split = shard(sim, 2)
        f1, h1 = force(sim.model, u, sim.state.bonds)
        f2, h2 = force(split.model, u, split.state.bonds)
        out[rule] = dict(force=same(f1, f2), history=same(h1, split.model.pd.whole_history(h2)),
                         damage=same(damage(sim.model, h1), damage(split.model, h2)),
                         force_error=float(np.abs(np.asarray(f1) - np.asarray(f2)).max() / np.abs(np.asarray(f1)).max()))
    print(json.dumps(out))
""")


def test_slab_layout_round_trips():
    rng = np.random.default_rng(1)
    halo, nx = 3, 23  # 23 columns over 4 devices: slabs of 6, the last padded by one
    extended = rng.integers(1, 100, size=(5, 9, nx + 2 * halo)).astype(np.int32)
    extended[..., :halo] = extended[..., -halo:] = 0.0  # a halo column holds no bond
    slabs = to_slabs(extended, halo, 6, 4)
    assert slabs.shape == (4, 5, 9, 6 + 2 * halo)
    np.testing.assert_array_equal(np.asarray(from_slabs(slabs, halo, nx)), extended)
    # neighbouring slabs share 2P extended columns
    np.testing.assert_array_equal(slabs[1][..., :2 * halo], slabs[0][..., -2 * halo:])
    nodes = rng.integers(1, 100, size=(2, 9, nx)).astype(np.int32)
    cols = to_columns(nodes, 6, 4)
    assert cols.shape == (4, 2, 9, 6) and not cols[-1][..., -1].any()
    np.testing.assert_array_equal(np.asarray(join_columns(cols, nx)), nodes)


def _two_devices(tmp_path, models: str) -> dict:
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=2")
    proc = subprocess.run([sys.executable, "-c", TWO_DEVICES, str(tmp_path), models], capture_output=True, text=True,
                          env=env, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


def _assert_bitwise(r: dict) -> None:
    assert r["grown"] > 100, r  # the crack has grown by then (pure PD: 2,000 more broken bonds, coupled: 190)
    assert r["damage"] and r["n_broken"] and r["displacement"] and r["bond_intact"], r
    assert r["checkpoint"] and r["resumed"], r
    assert r["split"] == "P('x',)"
    assert r["energy"] < 1e-12 and r["share"] < 1e-12, r  # energies: sums in another order, round-off only


def test_two_devices_give_one_device_results_bitwise(tmp_path):
    out = _two_devices(tmp_path, "pd")
    _assert_bitwise(out["pd"])
    assert out["hard"] == dict(force=True, history=True, damage=True, force_error=0.0), out["hard"]
    # XLA's vectorised logistic rounds an element by where it falls in the vector loop: a sigmoid
    # rule agrees to round-off, not to the bit (docs/scaling.md)
    assert out["sigmoid"]["history"] and out["sigmoid"]["damage"], out["sigmoid"]
    assert out["sigmoid"]["force_error"] < 1e-14, out["sigmoid"]


@pytest.mark.slow
def test_two_devices_give_one_device_results_bitwise_coupled(tmp_path):
    _assert_bitwise(_two_devices(tmp_path, "coupled")["coupled"])


# A child process with three CPU devices: a coupled plate whose pre-crack crosses the slab cuts
# of the XFE window, its force and stiffness action on one device and on three.
XFE_SLABS = textwrap.dedent("""
    import json
    import equinox as eqx
    import jax
    jax.config.update("jax_enable_x64", True)
    import numpy as np
    import jaxpd
    from jaxpd.run.devices import shard
    lattice = jaxpd.Lattice(nx=60, ny=20, dx=1e-3, thickness=1e-3)
    crack = jaxpd.Segment((0.0, 10e-3), (45e-3, 10e-3))
    load = jaxpd.traction_load(lattice, "top", 5e6) + jaxpd.traction_load(lattice, "bottom", 5e6)
    model, history = jaxpd.build_coupled_model(lattice, jaxpd.duran50(), 3e-3, 40e-3, cracks=(crack,), load=load,
                                               dtype="float64", power_iterations=30)
    sim = jaxpd.make_simulation("plate", model, history, lattice=lattice, dt=1e-8, t_end=1e-8, dump_interval=1e-8)
    split = shard(sim, 3)
    slabs = split.model.xfe_slabs
    nodes = np.asarray(slabs.local.heaviside.nodes)
    ny, width = slabs.local.shape
    rng = np.random.default_rng(0)
    dofs = tuple(rng.normal(0.0, 1e-6, m.shape) for m in sim.model.mass)
    force = eqx.filter_jit(lambda m, d, h: m.internal_force(d, h)[0])
    stiffness = eqx.filter_jit(lambda m, d, h: m.stiffness(d, h))
    same = lambda a, b: all(bool(np.array_equal(x, y)) for x, y in zip(a, b))
    print(json.dumps(dict(
        window=int(sim.model.enrichment.shape[1]), width=width - 2, devices=int(nodes.shape[0]),
        cut=int((np.asarray(sim.model.enrichment.heaviside.nodes)[:, 0] < sim.model.enrichment.shape[0]
                 * sim.model.enrichment.shape[1]).sum()),
        held=int((nodes[:, :, 0] < ny * width).sum()),
        split=str(slabs.local.heaviside.stiffness.sharding.spec),
        force=same(force(sim.model, dofs, sim.state.bonds), force(split.model, dofs, split.state.bonds)),
        stiffness=same(stiffness(sim.model, dofs, sim.state.bonds), stiffness(split.model, dofs, split.state.bonds)),
        scaled=same(stiffness(sim.model.with_parameters(E=70e9), dofs, sim.state.bonds),
                    stiffness(split.model.with_parameters(E=70e9), dofs, split.state.bonds)))))
""")


def test_the_xfe_elements_are_split_with_their_columns():
    """The coupled model's XFE part on three devices: each holds the elements of its columns (those
    cut by a slab boundary on both), and the force and stiffness action are bitwise one device's."""
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=3")
    proc = subprocess.run([sys.executable, "-c", XFE_SLABS], capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    r = json.loads(proc.stdout.strip().splitlines()[-1])
    assert r["devices"] == 3 and r["width"] == -(-r["window"] // 3), r
    assert r["split"] == "P('x',)", r
    # the cut elements along y = 10 mm; the two slab cuts each give one element to both neighbours
    assert r["cut"] == 40 and r["held"] == r["cut"] + 2, r
    assert r["force"] and r["stiffness"] and r["scaled"], r


def test_shard_refuses_too_many_devices_for_the_plate():
    sim = jaxpd.branching(1, t_end=1e-6)
    with pytest.raises(ValueError, match=r"devices must be in \[1, 1\]"):
        jaxpd.shard(sim, 2)
    assert jaxpd.shard(sim, 1) is sim


@pytest.mark.parametrize("args, words", [
    (["--devices", "3", "--num-processes", "2", "--process-id", "0"], "--devices must be a multiple of the 2"),
    (["--num-processes", "2", "--process-id", "2"], "process_id must be in [0, num_processes - 1], got 2"),
    (["--devices", "0"], "--devices must be"),
])
def test_bad_device_options_are_one_line_exit_2(args, words, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("XLA_FLAGS", os.environ.get("XLA_FLAGS", ""))  # the command may add to it
    proc = cli(capsys, "run", "branching", "--t-end", "1e-6", "--out", str(tmp_path / "x.h5"), *args)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr and words in lines[0], lines
    assert not (tmp_path / "x.h5").exists()


def test_too_many_devices_for_a_narrow_plate_is_refused(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "jaxpd.cli", "--no-compile-cache", "run", "branching",
                           "--t-end", "2e-6", "--devices", "16", "--out", str(tmp_path / "x.h5")],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2
    assert proc.stderr.strip() == ("jaxpd: error: devices must be at most 12 for a PD window of 100 columns and "
                                   "halo 4 (a slab needs at least 8 columns), got 16"), proc.stderr


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _processes(tmp_path, name: str, args: list[str], n: int = 2) -> list[subprocess.CompletedProcess]:
    """``jaxpd run ARGS --out NAME`` as ``n`` cooperating processes on loopback."""
    port = _free_port()
    command = [sys.executable, "-m", "jaxpd.cli", "--no-compile-cache", "run", *args, "--quiet",
               "--out", str(tmp_path / name), "--coordinator", f"127.0.0.1:{port}", "--num-processes", str(n)]
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    procs = [subprocess.Popen(command + ["--process-id", str(k)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True, env=env) for k in range(n)]
    done = []
    for p in procs:
        out, err = p.communicate(timeout=900)
        done.append(subprocess.CompletedProcess(command, p.returncode, out, err))
    return done


@pytest.mark.slow
@pytest.mark.parametrize("model", ["pd", "coupled"])
def test_two_processes_write_the_one_process_file(model, tmp_path, capsys):
    args = ["branching", "--case", "2", "--model", model, "--dtype", "float64", "--t-end", "14e-6", "--save-fields"]
    single = cli(capsys, "run", *args, "--quiet", "--out", str(tmp_path / "one.h5"))
    assert single.returncode == 0, single.stderr
    procs = _processes(tmp_path, "two.h5", args)
    for p in procs:
        assert p.returncode == 0, p.stderr[-3000:]
    assert "n_bonds" in procs[0].stdout and "n_bonds" not in procs[1].stdout  # one summary, from process 0
    one, two = jaxpd.read(tmp_path / "one.h5"), jaxpd.read(tmp_path / "two.h5")
    assert one.n_broken[-1] > 500
    for name in ("damage", "n_broken", "displacement", "velocity", "bond_intact", "times"):
        np.testing.assert_array_equal(getattr(two, name), getattr(one, name), err_msg=name)
    assert two.config["problem"] == one.config["problem"]


@pytest.mark.slow
def test_a_sweep_spreads_over_two_processes(tmp_path, capsys):
    args = ["load", "branching", "--values", "11e6,12e6,13e6", "--t-end", "8e-6", "--dtype", "float64"]
    single = cli(capsys, "sweep", *args, "--quiet", "--out", str(tmp_path / "one.h5"))
    assert single.returncode == 0, single.stderr
    port = _free_port()
    command = [sys.executable, "-m", "jaxpd.cli", "--no-compile-cache", "sweep", *args, "--quiet", "--json",
               "--out", str(tmp_path / "two.h5"), "--coordinator", f"127.0.0.1:{port}", "--num-processes", "2"]
    procs = [subprocess.Popen(command + ["--process-id", str(k)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                              text=True) for k in range(2)]
    outputs = [p.communicate(timeout=900) for p in procs]
    for p, (out, err) in zip(procs, outputs):
        assert p.returncode == 0, err[-3000:]
    table = json.loads(outputs[0][0].strip().splitlines()[-1])
    assert [m["status"] for m in table["members"]] == ["ok"] * 3
    one, two = jaxpd.read_sweep(tmp_path / "one.h5"), jaxpd.read_sweep(tmp_path / "two.h5")
    assert two.labels == one.labels
    for a, b in zip(one.runs, two.runs):
        assert a.n_broken[-1] > b.n_broken[0]  # the cracks grow
        np.testing.assert_array_equal(b.damage, a.damage)
        np.testing.assert_array_equal(b.n_broken, a.n_broken)
