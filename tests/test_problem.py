"""The problem layer: checked descriptions, problem files, one builder for every model, timed loads,
PD regions of any shape, and a built-in case written as a file that runs bit for bit the same."""

import datetime
import json
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from runs import cli as run_cli

import jaxpd
from jaxpd.model import REGIONS
from jaxpd.problem import Problem, discretise, layout, read_problem, to_toml, write_problem

DX = 1e-3
PLATE = {"add": {"rectangle": [0.0, 0.0, 30e-3, 12e-3]}}
RASTER = {"origin": [0.0, 0.0], "spacing": 1e-3, "cells": [[1, 0], [0, 1]]}


def cli(capsys, *args):
    done = run_cli(capsys, *args)
    return done.returncode, done.stdout, done.stderr


def _spec(**changes):
    """A small plate: 30 × 12 mm, a 10 mm edge crack, tension on top and bottom (Δx = 1 mm, δ = 3 mm)."""
    spec = dict(
        name="small",
        body=[{"add": {"rectangle": [0.0, 0.0, 30e-3, 12e-3]}}],
        discretisation=dict(dx=DX, horizon=3 * DX),
        time=dict(dt=25e-9, t_end=1e-6, dump_interval=0.5e-6),
        cracks=[{"points": [[0.0, 6e-3], [10e-3, 6e-3]]}],
        sets={"top": {"edge": "top"}, "bottom": {"edge": "bottom"},
              "grips": {"near_edges": {"sides": ["bottom", "top"], "distance": 3 * DX}}},
        loads=[{"kind": "traction", "set": s, "value": 5e6} for s in ("top", "bottom")],
        no_fail=["grips"],
    )
    spec.update(changes)
    return spec


@pytest.mark.parametrize("change, words", [
    (dict(colour="red"), "colour is not a known problem key; allowed: name, body"),
    (dict(time=dict(dt=25e-9, t_end=1e-6)), "time.dump_interval is missing"),
    (dict(time=dict(dt=-1.0, t_end=1e-6, dump_interval=1e-6)), "time.dt must be a number > 0, got -1.0"),
    (dict(discretisation=dict(dx=DX, horizon=0.5 * DX)), "discretisation.horizon must be >= dx"),
    (dict(loads=[{"kind": "traction", "set": "nowhere", "value": 1e6}]), "loads[0].set must name a point set"),
    (dict(loads=[{"kind": "push", "set": "top", "value": 1e6}]), "loads[0].kind must be one of"),
    (dict(loads=[{"kind": "traction", "set": "top", "value": 1e6, "amplitude": {"kind": "table", "times": [0, 0],
                                                                               "values": [0, 1]}}]),
     "loads[0].amplitude.times must increase"),
    (dict(sets={"a": {"ellipse": [0, 0, 1]}}), "sets.a must have exactly one of the keys box, circle"),
    (dict(body=[{"subtract": {"circle": [0, 0, 1e-3]}}]), "body[0] must be {add = SHAPE}"),
    (dict(material={"preset": "steel"}), "material.preset must be one of"),
    (dict(model={"kind": "coupled"}), "model.pd_region is needed for model.kind = 'coupled'"),
    (dict(no_fail=["edges"]), "no_fail must be a list of point-set names"),
])
def test_malformed_problems_are_refused_naming_the_key(change, words):
    with pytest.raises(ValueError) as err:
        Problem.from_dict(_spec(**change))
    assert words in str(err.value)


@pytest.mark.parametrize("change, words", [
    (dict(cracks=[{"points": [[40e-3, 6e-3], [50e-3, 6e-3]]}]), "cracks[0]: crack start point (0.04, 0.006) m must lie"),
    (dict(sets={"a": {"box": [50e-3, 0, 60e-3, 1e-3]}}, loads=[], no_fail=[]), "sets.a selects no node of the body"),
    (dict(body=[{"add": {"rectangle": [0.0, 0.0, 30e-3, 12e-3]}}, {"subtract": {"rectangle": [14e-3, -1, 16e-3, 1]}}],
          cracks=[]), "body falls apart into 2 pieces"),
    (dict(model={"kind": "coupled", "pd_region": {"rectangle": [12e-3, 0, 30e-3, 12e-3]}}),
     "model.pd_region misses the tip (0.01, 0.006) m of cracks[0]"),
    (dict(cracks=[{"points": [[0.0, 6e-3], [4e-3, 6e-3], [10e-3, 7.3e-3]]}],
          model={"kind": "coupled", "pd_region": {"rectangle": [6e-3, 0, 30e-3, 12e-3]}}),
     "model.pd_region misses the kink (point 1) (0.004, 0.006) m of cracks[0]"),
])
def test_inconsistent_problems_are_refused_before_building(change, words):
    problem = Problem.from_dict(_spec(**change))
    with pytest.raises(ValueError) as err:
        discretise(problem)
    assert words in str(err.value)


@pytest.mark.parametrize("change, words", [
    (dict(loads=[{"kind": "traction", "set": ["top"], "value": 1e6}]),
     "loads[0].set must name a point set of [sets] (top, bottom, grips), got ['top']"),
    (dict(no_fail=[["grips"]]), "no_fail must be a list of point-set names of [sets] (top, bottom, grips), got [['grips']]"),
    (dict(body=[PLATE, {"subtract": {"raster": dict(RASTER, spacing=[1e-3])}}]),
     "body[1].subtract.raster.spacing must be a number > 0 (m), got [0.001]"),
    (dict(references={"when": datetime.date(1979, 5, 27)}),
     "references.when must be a string, number, boolean, table or list, got datetime.date(1979, 5, 27) (date)"),
    (dict(cracks=[{"points": [[0.0, 6e-3], [10e-3, 6e-3]]}, {"points": [[20e-3, 6e-3], [25e-3, 6e-3]]}],
          loads=[{"kind": "pressure", "crack": True, "value": 1e6}]), "loads[0].crack must be a crack index in [0, 1], got True"),
    (dict(model={"kind": "adaptive", "adaptive": {"margin": [1e-3]}}), "model.adaptive.margin must be a number > 0, got [0.001]"),
    (dict(model={"kind": "adaptive", "adaptive": {"pd_capacity": "abc"}}),
     "model.adaptive.pd_capacity must be an integer >= 1, got 'abc'"),
    (dict(discretisation=dict(dx=10**400, horizon=3e-3)), "discretisation.dx must be a number > 0, got 1000"),
    (dict(cracks=[{"points": [[0.0, 6e-3], [1e-300, 6e-3]]}]), "cracks[0].points must not repeat a point"),
    (dict(sets={"a": {"box": ["x", 0, 1, 1]}}, loads=[], no_fail=[]),
     "sets.a.box must be 4 numbers [xmin, ymin, xmax, ymax] (m), got ['x', 0, 1, 1]"),
])
def test_values_of_the_wrong_type_are_refused_naming_the_key(change, words):
    """Each value is checked for its type where the problem is read, so none reaches code that
    assumes a string or a number (a TypeError, or an OverflowError, at the CLI: a traceback)."""
    with pytest.raises(ValueError) as err:
        Problem.from_dict(_spec(**change))
    assert words in str(err.value)


@pytest.mark.parametrize("shape, words", [
    ({"rectangle": ["a", 0, 30e-3, 12e-3]}, "body[0].add.rectangle must be 4 numbers [xmin, ymin, xmax, ymax] (m), got ['a',"),
    ({"rectangle": [[0, 0], 0, 30e-3, 12e-3]}, "body[0].add.rectangle must be 4 numbers [xmin, ymin, xmax, ymax] (m)"),
    ({"rectangle": [0, 0, True, 12e-3]}, "body[0].add.rectangle must be 4 numbers [xmin, ymin, xmax, ymax] (m)"),
    ({"circle": [0, 0, "r"]}, "body[0].add.circle must be 3 numbers [x, y, radius] (m), got [0, 0, 'r']"),
    ({"polygon": [[0, 0], [30e-3], [30e-3, 12e-3]]}, "body[0].add.polygon[1] must be 2 numbers [x, y] (m), got [0.03]"),
    ({"polygon": [[0, 0], ["x", 0], [30e-3, 12e-3]]}, "body[0].add.polygon[1] must be 2 numbers [x, y] (m), got ['x', 0]"),
    ({"raster": dict(RASTER, cells=[[1, 0], [1]])}, "body[0].add.raster.cells must be a non-empty 2D list of 0/1, its rows"),
    ({"raster": dict(RASTER, spacing="abc")}, "body[0].add.raster.spacing must be a number > 0 (m), got 'abc'"),
    ({"raster": dict(RASTER, spacing=1e400)}, "body[0].add.raster.spacing must be a number > 0 (m), got inf"),
])
def test_malformed_shapes_are_refused_naming_the_key(shape, words):
    with pytest.raises(ValueError) as err:
        Problem.from_dict(_spec(body=[{"add": shape}]))
    assert words in str(err.value)


def test_problem_files_that_do_not_read_are_refused_naming_the_file_and_key(tmp_path, capsys):
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(ValueError, match=f"problem file {re.escape(str(binary))} is not valid TOML: 'utf-8' codec"):
        read_problem(binary)
    dated = tmp_path / "dated.toml"
    dated.write_text(to_toml(Problem.from_dict(_spec(references={"when": "then"}))).replace('"then"', "1979-05-27"))
    with pytest.raises(ValueError, match=f"problem file {re.escape(str(dated))}: references.when must be a string"):
        read_problem(dated)
    listed = tmp_path / "listed.json"
    listed.write_text(json.dumps(_spec(loads=[{"kind": "traction", "set": ["top"], "value": 1e6}])))
    rc, _, err = cli(capsys, "check", listed)
    assert rc == 2 and err.strip() == (f"jaxpd: error: problem file {listed}: loads[0].set must name a point set of "
                                       "[sets] (top, bottom, grips), got ['top']")


def test_an_edge_set_off_a_lattice_that_dx_does_not_fit_names_dx():
    """At dx = 0.7 mm the lattice over a 12 mm high plate holds 18 rows, the top one at y = 12.25 mm,
    outside the body: the top edge set is empty because dx does not divide the plate's height."""
    problem = Problem.from_dict(_spec(discretisation=dict(dx=0.7e-3, horizon=3e-3)))
    with pytest.raises(ValueError, match=re.escape("sets.top selects no node of the body: discretisation.dx = 0.0007 m "
                                                   "must divide the body's size 0.03 x 0.012 m")):
        layout(problem)
    assert layout(Problem.from_dict(_spec(discretisation=dict(dx=0.95e-3, horizon=3e-3)))).sets["top"].any()


@pytest.mark.parametrize("change, words", [
    (dict(loads=[{"kind": "traction", "set": "top", "value": 1e300}]),
     "loads[0].value must lie in the range of float32 (magnitude at most 3.4e+38 Pa), got 1e+300"),
    (dict(loads=[{"kind": "velocity", "set": "top", "value": ["free", -1e39]}]),
     "loads[0].value must lie in the range of float32 (magnitude at most 3.4e+38 m/s), got -1e+39"),
    (dict(discretisation=dict(dx=1e-300, horizon=3e-3)),
     "discretisation.dx must lie in the range of float32 (magnitude 1.2e-38 to 3.4e+38 m), got 1e-300"),
])
def test_values_beyond_the_range_of_the_run_dtype_are_refused(change, words):
    """Finite in float64, inf or 0 in float32: refused before the build, accepted for a float64 run."""
    with pytest.raises(ValueError) as err:
        Problem.from_dict(_spec(**change))
    assert words in str(err.value)
    Problem.from_dict(_spec(**change, model={"dtype": "float64"}))


def test_a_case_load_beyond_float32_is_refused_before_the_build():
    with pytest.raises(ValueError, match=re.escape("load must lie in the range of float32 (magnitude at most 3.4e+38 "
                                                   "Pa), got 1e+300")):
        jaxpd.branching(load=1e300)
    for specimen in (jaxpd.hole_plate, jaxpd.crack_face_pressure, jaxpd.inclined_crack):  # named as the case's option
        with pytest.raises(ValueError, match=re.escape("load must lie in the range of float32")):
            specimen(load=1e300)


def test_cli_refuses_a_bad_problem_file_in_one_line(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text('name = "x"\nbody = [{add = {rectangle = [0, 0, 0.01, 0.01]}}]\n[time]\ndt = 1e-8\n')
    rc, _, err = cli(capsys, "check", path)
    assert rc == 2 and err.strip() == f"jaxpd: error: problem file {path}: problem key 'discretisation' is missing"
    path.write_text("name = \n")
    rc, _, err = cli(capsys, "run", path, "--out", tmp_path / "o.h5")
    assert rc == 2 and "is not valid TOML" in err and len(err.strip().splitlines()) == 1
    rc, _, err = cli(capsys, "run", tmp_path / "bad.toml", "--dx", "1e-3", "--out", tmp_path / "o.h5")
    assert rc == 2 and "a problem file holds the run's settings: drop --dx" in err


def test_cli_refuses_options_a_case_does_not_take(tmp_path, capsys):
    for args, words in ((["run", "hole_plate", "--case", "2"], "case hole_plate has no option --case"),
                        (["sweep", "delta", "hole_plate", "--cpu-devices", "1"], "case hole_plate has no option 'case'"),
                        (["calibrate", "hole_plate", "--mean-speed", "1000"], "case hole_plate tracks no pre-crack")):
        rc, _, err = cli(capsys, *args, "--out", tmp_path / "x.h5") if args[0] != "calibrate" else cli(capsys, *args)
        assert rc == 2 and words in err and len(err.strip().splitlines()) == 1, err


def test_toml_round_trip_is_exact(tmp_path):
    problem = Problem.from_dict(_spec(references={"branch_x_m": [{"label": "mine", "value": 0.1 + 0.2}]}))
    path = write_problem(problem, tmp_path / "p.toml")
    assert read_problem(path).spec == problem.spec
    assert read_problem(write_problem(problem, tmp_path / "p.json")).spec == problem.spec
    with pytest.raises(ValueError, match="exists"):
        write_problem(problem, path)
    assert "[[loads]]" in to_toml(problem)


@pytest.mark.parametrize("model", ["pd", pytest.param("coupled", marks=pytest.mark.slow)])
def test_built_in_case_as_a_file_runs_bitwise_the_same(model, tmp_path, capsys, x64):
    """``jaxpd run CASE --write-problem F.toml`` then ``jaxpd run F.toml``: the same bits (float64)."""
    args = ("--t-end", "4e-6", "--model", model, "--dtype", "float64")
    rc, out, _ = cli(capsys, "run", "branching", *args, "--write-problem", tmp_path / "b.toml")
    assert rc == 0 and out.strip() == str(tmp_path / "b.toml")
    assert cli(capsys, "run", "branching", *args, "--out", tmp_path / "case.h5", "--quiet")[0] == 0
    assert cli(capsys, "run", tmp_path / "b.toml", "--out", tmp_path / "file.h5", "--quiet")[0] == 0
    case, file = jaxpd.read(tmp_path / "case.h5"), jaxpd.read(tmp_path / "file.h5")
    np.testing.assert_array_equal(case.damage, file.damage)
    np.testing.assert_array_equal(case.n_broken, file.n_broken)
    assert file.config["problem"] == case.config["problem"] and case.config["paper_case"] == 1
    again = jaxpd.resume(tmp_path / "file.h5")  # rebuilt from the stored problem
    np.testing.assert_array_equal(again.damage, case.damage)


def test_check_prints_counts_and_draws(tmp_path, capsys):
    path = write_problem(Problem.from_dict(_spec(model={"kind": "coupled", "pd_region": {"rectangle": [
        6e-3, 0.0, 30e-3, 12e-3]}})), tmp_path / "c.toml")
    rc, out, _ = cli(capsys, "check", path, "--plot", tmp_path / "c.png", "--json")
    assert rc == 0
    counts = json.loads(out)
    assert counts["model"] == "coupled" and counts["n_xfe_nodes"] == 6 * 12 and counts["n_pd_nodes"] == 24 * 12
    assert counts["stable_dt_s"] > 25e-9 and counts["n_bonds"] > 0
    assert counts["nodes_coupling_xfe"] == 12 and counts["nodes_coupling_pd"] == 3 * 12  # one XFE column; δ = 3Δx
    assert (tmp_path / "c.png").read_bytes()[:4] == b"\x89PNG"


def test_one_builder_for_all_three_models():
    problem = Problem.from_dict(_spec())
    box = {"rectangle": [6e-3, 0.0, 30e-3, 12e-3]}
    sims = {kind: discretise(problem, kind, pd_region=box if kind == "coupled" else None)
            for kind in ("pd", "xfem", "coupled")}
    for kind, sim in sims.items():
        assert sim.config["model"] == kind and sim.lattice.shape == (12, 30)
        total = sum(float(jnp.sum(leaf)) for leaf in jax.tree.leaves(sim.model.load))
        assert total == pytest.approx(0.0, abs=1e-6)  # top pulls up, bottom down: balanced
        grid = jnp.asarray(np.random.default_rng(0).normal(size=(2, 12, 30)), sim.model.dtype)
        np.testing.assert_array_equal(sim.model.grid_displacement(sim.model.grid_dofs(grid)), grid)
    assert sims["xfem"].model.counts()["n_cut_elements"] > 0 and sims["pd"].model.counts()["n_xfe_nodes"] == 0


def test_pd_region_a_box_around_a_hole(x64):
    """A PD box inside an XFE frame: coupling on all four sides, the PD force on the box's window only,
    and a uniform stretch of the whole plate gives no force inside the PD box (no ghost forces)."""
    spec = _spec(body=[{"add": {"rectangle": [0.0, 0.0, 40e-3, 30e-3]}}, {"subtract": {"circle": [20e-3, 15e-3, 3e-3]}}],
                 cracks=[], loads=[], no_fail=[], sets={},
                 model={"kind": "coupled", "pd_region": {"rectangle": [10e-3, 7e-3, 30e-3, 23e-3]}, "dtype": "float64"})
    sim = discretise(Problem.from_dict(spec))
    model, region = sim.model, sim.model.region()
    assert model.pd_box == (4, 26, 7, 33)  # the PD nodes' box grown by m = 3 nodes
    for side in (region[:, :8], region[:, 32:], region[:5, :], region[25:, :]):
        assert (side == REGIONS["xfe"]).any()
    assert (region == REGIONS["coupling_xfe"]).sum() > 0 and (region == REGIONS["coupling_pd"]).sum() > 0
    x, y = sim.lattice.coordinates()
    u = jnp.asarray(np.stack([1e-4 * x, 2e-4 * y]))
    force, _ = model.internal_force(model.grid_dofs(u), sim.state.bonds)
    body = layout(Problem.from_dict(spec)).body
    inner = (region == REGIONS["pd"]) & body & (np.hypot(x - 20e-3, y - 15e-3) > 3e-3 + 3 * DX)
    assert inner.sum() > 20
    force = np.asarray(model.grid_displacement(force))
    peak = np.abs(force).max()
    assert np.abs(force[:, inner]).max() < 1e-9 * peak


def test_timed_load_ramps_and_a_step_is_bitwise_unchanged(x64):
    """A ramp amplitude (0 → 1 over 1 µs): at t << 1 µs the plate hardly moves; a constant amplitude
    written out gives exactly the step-load run."""
    step = discretise(Problem.from_dict(_spec(model={"dtype": "float64"})))
    ramp_loads = [dict(l, amplitude={"kind": "ramp", "time": 1e-6}) for l in _spec()["loads"]]
    ramp = discretise(Problem.from_dict(_spec(loads=ramp_loads, model={"dtype": "float64"})))
    assert ramp.model.schedule is not None and step.model.schedule is None
    early = jaxpd.simulate(ramp.model, ramp.state, ramp.scheme, ramp.dt, n_steps=8).state
    early_step = jaxpd.simulate(step.model, step.state, step.scheme, step.dt, n_steps=8).state
    ratio = float(jnp.abs(early.u).max() / jnp.abs(early_step.u).max())
    assert 0.0 < ratio < 0.2  # 8 steps = 0.2 µs of a 1 µs ramp: the force is at most 0.2 of the step's
    table = [dict(l, amplitude={"kind": "table", "times": [0.0, 1.0], "values": [1.0, 1.0]}) for l in _spec()["loads"]]
    flat = discretise(Problem.from_dict(_spec(loads=table, model={"dtype": "float64"})))
    a = jaxpd.simulate(flat.model, flat.state, flat.scheme, flat.dt, n_steps=40).state
    b = jaxpd.simulate(step.model, step.state, step.scheme, step.dt, n_steps=40).state
    np.testing.assert_allclose(np.asarray(a.u), np.asarray(b.u), rtol=1e-12, atol=1e-20)


def test_prescribed_velocity_ramp_moves_the_set():
    spec = _spec(loads=[{"kind": "velocity", "set": "top", "value": ["free", 2.0], "amplitude": {"kind": "ramp",
                                                                                                "time": 0.5e-6}}],
                 cracks=[])
    sim = discretise(Problem.from_dict(spec))
    state = jaxpd.simulate(sim.model, sim.state, sim.scheme, sim.dt, n_steps=40).state  # 1 µs
    top = np.asarray(state.u)[1, -1]
    # v rises linearly to 2 m/s over 0.5 µs, then holds: u = 2 × (0.25 + 0.5) µs = 1.5 µm
    np.testing.assert_allclose(top, 1.5e-6, rtol=1e-3)
    np.testing.assert_allclose(np.asarray(state.v)[1, -1], 2.0, rtol=1e-6)


def test_crack_face_pressure_pushes_the_faces_apart():
    problem = Problem.from_dict(_spec(loads=[{"kind": "pressure", "crack": 0, "value": 4e6}], no_fail=[]))
    lay = layout(problem)
    fy = lay.load[1]
    above, below = fy[6], fy[5]  # the node rows at y = 6.5 and 5.5 mm beside the crack line y = 6 mm
    np.testing.assert_allclose(above.sum(), 4e6 * 10e-3 * 1e-3, rtol=1e-12)  # p L h on each face
    np.testing.assert_allclose(below.sum(), -4e6 * 10e-3 * 1e-3, rtol=1e-12)
    assert np.all(above[:10] > 0) and np.all(above[10:] == 0) and np.abs(fy).sum() == pytest.approx(2 * above.sum())


@pytest.mark.slow
def test_write_problem_of_a_float64_case_in_a_fresh_process(tmp_path):
    """``--write-problem`` builds the case first: ``--dtype float64`` must switch 64-bit JAX on itself."""
    import subprocess
    import sys

    path = tmp_path / "b64.toml"
    done = subprocess.run([sys.executable, "-m", "jaxpd.cli", "run", "branching", "--dtype", "float64", "--t-end",
                           "1e-7", "--write-problem", str(path)], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert read_problem(path).spec["model"]["dtype"] == "float64"
