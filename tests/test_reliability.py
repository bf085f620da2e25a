"""Issue 13: no result is lost, no broken run is called healthy, every error is one line.

Each case runs the command in-process (``jaxpd.cli.main``) at branching case 1 with four steps
(one compiled program shared by all runs here), except the two-writers test, which needs a
second process. Every refusal must leave the files it was given unchanged.
"""

import dataclasses
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import equinox as eqx
import h5py
import jax.numpy as jnp
import numpy as np
import pytest
from runs import cli

import jaxpd
from jaxpd.cli import main
from jaxpd.io.hdf5 import DumpWriter, read_checkpoint
from jaxpd.io.output import being_written
from jaxpd.run import runner

RUN = ["run", "branching", "--case", "1", "--t-end", "1e-7", "--quiet"]


def _cli(capsys, *args):
    """``(exit code, stdout, stderr)`` of ``jaxpd ARGS`` run in this process."""
    proc = cli(capsys, *args)
    return proc.returncode, proc.stdout, proc.stderr


def _refused(capsys, args, words, code=2):
    """The command exits with ``code`` and one error line containing ``words`` (warnings aside)."""
    rc, _, err = _cli(capsys, *args)
    errors = [line for line in err.strip().splitlines() if not line.startswith("jaxpd: warning:")]
    assert rc == code and "Traceback" not in err, (args, rc, err)
    assert len(errors) == 1 and errors[0].startswith("jaxpd: ") and words in errors[0], (args, err)
    return errors[0]


def _contents(*paths):
    return {p: p.read_bytes() for p in paths}


def _n_dumps(path) -> int:
    """Dumps of a file a writer is appending to (0 while it cannot be read)."""
    try:
        return len(jaxpd.read(path).times)
    except ValueError:
        return 0


@pytest.fixture(scope="module")
def done(tmp_path_factory):
    """A finished four-step run file."""
    path = tmp_path_factory.mktemp("done") / "run.h5"
    assert main([*RUN, "--out", str(path)]) == 0
    return path


def test_a_second_writer_never_empties_the_first_ones_file(tmp_path, capsys):
    same = tmp_path / "same.h5"
    first = subprocess.Popen([sys.executable, "-m", "jaxpd.cli", "run", "branching", "--case", "1", "--t-end", "6e-6",
                              "--dump-interval", "25e-9", "--quiet", "--out", str(same)],
                             stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not (being_written(same) and _n_dumps(same) > 1):
            assert first.poll() is None and time.monotonic() < deadline, first.communicate()
            time.sleep(0.05)
        _refused(capsys, [*RUN, "--out", same], "exists: pass --overwrite")
        _refused(capsys, [*RUN, "--out", same, "--overwrite"], "is being written by another process")
        _refused(capsys, ["run", "--resume", same], "is being written by another process")
        rc, out, err = _cli(capsys, "info", same, "--json")  # reading a running file works
        assert rc == 0 and json.loads(out)["status"] == "running", err
        rc, out, err = _cli(capsys, "xdmf", same, "--out", tmp_path / "live.xdmf")
        assert rc == 0 and (tmp_path / "live.xdmf.h5").exists(), err
        assert first.poll() is None, "the first run ended before the checks: lengthen it"
    finally:
        stdout, stderr = first.communicate(timeout=300)
    assert first.returncode == 0 and "status: ok" in stdout, stderr
    data = jaxpd.read(same)
    assert len(data.times) == 241 and data.summary["status"] == "ok"
    assert read_checkpoint(same).n_dumps == 241


def test_existing_outputs_are_refused_unless_overwrite(done, tmp_path, capsys, monkeypatch):
    text = tmp_path / "notes.h5"
    text.write_text("a week of results")
    xdmf, image = tmp_path / "run.xdmf", tmp_path / "run.png"
    xdmf.write_text("<Xdmf/>")
    image.write_bytes(b"png")
    monkeypatch.chdir(tmp_path)
    default = tmp_path / "jaxpd_branching.h5"
    default.write_text("old")
    before = _contents(done, text, xdmf, image, default)
    _refused(capsys, [*RUN, "--out", text], "notes.h5 exists: pass --overwrite")
    _refused(capsys, RUN, "jaxpd_branching.h5 exists")
    _refused(capsys, [*RUN, "--out", text, "--overwrite", "--dt", "1e-6"], "dt must be <= the stable step")
    _refused(capsys, ["sweep", "load", "branching", "--values", "12e6", "--t-end", "1e-7", "--cpu-devices", "1",
                      "--out", text], "exists")
    _refused(capsys, ["xdmf", done, "--out", xdmf], "run.xdmf exists")
    _refused(capsys, ["plot", done, "--out", image], "run.png exists")
    assert _contents(done, text, xdmf, image, default) == before
    rc, _, err = _cli(capsys, *RUN, "--out", text, "--overwrite")
    assert rc == 0 and jaxpd.read(text).summary["status"] == "ok", err
    for args in (["xdmf", done, "--out", xdmf], ["plot", done, "--out", image]):
        assert _cli(capsys, *args, "--overwrite")[0] == 0
    assert xdmf.read_text().startswith("<?xml") and image.read_bytes()[1:4] == b"PNG"


def test_no_output_replaces_its_input(done, tmp_path, capsys):
    named_png = tmp_path / "x.png"
    named_png.write_bytes(done.read_bytes())
    views = tmp_path / "y.xdmf.h5"
    views.write_bytes(done.read_bytes())
    before = _contents(done, named_png, views)
    _refused(capsys, ["xdmf", done, "--out", done, "--overwrite"], "is the input file")
    _refused(capsys, ["xdmf", views, "--out", tmp_path / "y.xdmf", "--overwrite"], "is the input file")
    _refused(capsys, ["plot", named_png], "is the input file")
    _refused(capsys, ["plot", done, "--out", done, "--overwrite"], "is the input file")
    with pytest.raises(ValueError, match="is the input file"):
        jaxpd.plot.damage_map(done, out=done)
    assert _contents(done, named_png, views) == before


def test_xdmf_of_a_read_only_results_file(done, tmp_path, capsys):
    frozen = tmp_path / "frozen.h5"
    frozen.write_bytes(done.read_bytes())
    frozen.chmod(0o444)
    before = _contents(frozen)
    (tmp_path / "views").mkdir()
    rc, out, err = _cli(capsys, "xdmf", frozen, "--out", tmp_path / "views" / "frozen.xdmf")
    assert rc == 0 and out.strip().endswith("frozen.xdmf"), err
    assert _contents(frozen) == before
    with h5py.File(tmp_path / "views" / "frozen.xdmf.h5", "r") as f:
        np.testing.assert_array_equal(f["damage/1"][()], jaxpd.read(frozen).damage[1].ravel())


def test_non_finite_inputs_are_refused_up_front(tmp_path, capsys):
    for option, value in (("--load", "nan"), ("--load", "-inf"), ("--dt", "nan"), ("--t-end", "inf")):
        _refused(capsys, [*RUN, option, value, "--out", tmp_path / "x.h5"], "must be")
    _refused(capsys, ["sweep", "load", "branching", "--values", "12e6,nan", "--t-end", "1e-7", "--cpu-devices", "1",
                      "--out", tmp_path / "s.h5"], "load must be a finite number (Pa), got nan")
    assert not any(tmp_path.iterdir())
    with pytest.raises(ValueError, match="E must be > 0"):
        jaxpd.Material(E=float("nan"), nu=0.3, rho=1.0, G_c=1.0, thickness=1e-3)
    with pytest.raises(ValueError, match="load must be a finite number"):
        jaxpd.kalthoff_winkler(load=float("inf"))


def test_a_sweep_member_that_goes_nan_fails(tmp_path, capsys):
    """Its u and v have 8000 entries: past the 4096 where XLA's CPU max stops seeing NaN."""
    sim = jaxpd.branching(1, t_end=1e-7, dump_interval=1e-7)
    bad = dataclasses.replace(sim, model=eqx.tree_at(lambda m: m.load, sim.model,
                                                     sim.model.load.at[1, 25, 60].set(jnp.nan)))
    out = tmp_path / "sweep.h5"
    out.write_text("old")
    with pytest.raises(ValueError, match="exists"):
        jaxpd.sweep([sim, bad], out, progress=False)
    assert out.read_text() == "old"
    result = jaxpd.sweep([sim, bad], out, labels=["finite", "nan"], progress=False, overwrite=True)
    assert [m.status for m in result.members] == ["ok", "failed"] and result.members[1].failed_step == 1
    assert jaxpd.read_sweep(out).status == ["ok", "failed"]
    out = tmp_path / "loads.h5"
    rc, stdout, err = _cli(capsys, "sweep", "load", "branching", "--values", "12e6,1e12", "--t-end", "1e-7",
                           "--cpu-devices", "1", "--quiet", "--out", out)
    assert rc == 3 and "failed" in stdout and "Traceback" not in err
    assert "jaxpd: load=1e+12: run stopped at step 1" in err and "below the stable step" in err
    assert jaxpd.read_sweep(out).status == ["ok", "failed"]
    for args in (["sweep", "load", "branching", "--values", "12e6,1e12", "--t-end", "1e-7", "--cpu-devices", "1",
                  "--quiet", "--json", "--out", tmp_path / "loads2.h5"], ["info", out, "--json"]):
        stdout = _cli(capsys, *args)[1]  # strict JSON: a failed member's NaN speeds are null
        json.loads(stdout, parse_constant=lambda name: pytest.fail(f"{name} in the JSON of {args[0]}"))


def test_damage_no_crack_tip_accounts_for_is_reported(tmp_path, capsys):
    rc, out, err = _cli(capsys, *RUN, "--load", "1e9", "--t-end", "1e-6", "--dump-interval", "1e-7", "--json",
                        "--out", tmp_path / "shattered.h5")
    summary = json.loads(out)
    assert rc == 0 and summary["untracked_damage_m2"] > 0.01 * 0.1 * 0.04, err
    assert summary["damaged_area_m2"] >= summary["untracked_damage_m2"] and summary["tip_x_m"] == [0.05]
    assert "cracked away from the tracked crack" in err and "Traceback" not in err
    _, _, info_err = _cli(capsys, "info", tmp_path / "shattered.h5")
    assert "jaxpd: warning:" in info_err and "% of the plate" in info_err


def test_bad_output_paths_are_one_line(done, tmp_path, capsys):
    unwritable = tmp_path / "locked"
    unwritable.mkdir(mode=0o555)
    if os.geteuid() == 0:  # root writes everywhere but in the kernel's own file systems
        unwritable = Path("/sys")
    for stem, words in ((tmp_path / "missing" / "x", "does not exist"), (unwritable / "x", "is not writable")):
        _refused(capsys, [*RUN, "--out", f"{stem}.h5"], words)
        _refused(capsys, ["plot", done, "--out", f"{stem}.png"], words)
        _refused(capsys, ["xdmf", done, "--out", f"{stem}.xdmf"], words)
    for args in ([*RUN, "--out", tmp_path], ["plot", done, "--out", tmp_path], ["xdmf", done, "--out", tmp_path]):
        _refused(capsys, args, "is a directory")


@pytest.mark.parametrize("args, words", [
    (["--dt", "1e-20"], "t_end / dt must be at most 2147483647 steps"),
    (["--t-end", "1e300"], "t_end / dt must be at most"),
    (["--dx", "1e-6"], "GB of memory, more than the"),
    (["--checkpoint-every", "99999999999999999999"], "--checkpoint-every must be an integer in [0, 2147483647]"),
    (["--horizon", "-1"], "horizon must be > 0 m, got -1"),
    (["--dx", "1e-160", "--horizon", "4e-160"], "(1e317 nodes, about 1e319 bond slots) need about"),
])
def test_refused_before_any_file_is_written(args, words, tmp_path, capsys):
    _refused(capsys, [*RUN, *args, "--out", tmp_path / "x.h5"], words)
    assert not any(tmp_path.iterdir())


def test_unreadable_files_are_one_line(done, tmp_path, capsys):
    empty = tmp_path / "killed.h5"
    DumpWriter(empty, jaxpd.Lattice(nx=4, ny=3, dx=1e-3, thickness=1e-3), case="branching", config={}).close()
    _refused(capsys, ["info", empty], "has no dumps yet (its run stopped before its first dump)")
    hollow = tmp_path / "hollow.h5"
    with h5py.File(hollow, "w") as f:
        f.attrs["format"] = "jaxpd"
        f.create_group("dumps")
        f.create_group("lattice")
    for args in (["info", hollow], ["plot", hollow], ["run", "--resume", hollow], ["xdmf", hollow]):
        _refused(capsys, args, "is not a complete jaxpd run file")
    _refused(capsys, ["plot", done, "--kind", "damage", "--dump", "99", "--out", tmp_path / "d.png"],
             "dump must be an integer in [-2, 1]")


@pytest.mark.parametrize("build", [jaxpd.build_model, lambda *a, **k: jaxpd.build_coupled_model(*a, 20e-3, **k)])
def test_model_arrays_of_the_wrong_shape_are_refused(build):
    lattice, material = jaxpd.Lattice.rectangle(60e-3, 40e-3, 4e-3, 1e-3), jaxpd.duran50()
    with pytest.raises(ValueError, match=r"load must have shape \(2, 10, 15\), got \(10, 15\)"):
        build(lattice, material, 8e-3, load=np.ones((10, 15)))
    with pytest.raises(ValueError, match="load must be a finite number"):
        build(lattice, material, 8e-3, load=np.full((2, 10, 15), np.nan))
    with pytest.raises(ValueError, match="no_fail must have shape"):
        build(lattice, material, 8e-3, no_fail=np.zeros((15, 10), bool))
    with pytest.raises(ValueError, match="velocity_bc velocity must have shape"):
        build(lattice, material, 8e-3, velocity_bc=(np.zeros((2, 10, 15), bool), np.zeros(3)))


def test_python_arguments_of_the_wrong_type_are_value_errors():
    with pytest.raises(ValueError, match="t_end must be a number > 0 s, got None"):
        jaxpd.branching(t_end=None)
    sim = jaxpd.branching(1, t_end=1e-7, dump_interval=1e-7)
    with pytest.raises(ValueError, match="dt must be a number > 0 s, got '1e-8'"):
        jaxpd.make_simulation("x", sim.model, sim.state.bonds, lattice=sim.lattice, dt="1e-8", t_end=1e-7,
                              dump_interval=1e-7)
    with pytest.raises(ValueError, match="checkpoint_every must be an integer in"):
        jaxpd.run(sim, checkpoint_every=2**40)


def test_messages_say_what_was_given_and_what_was_used(tmp_path, capsys):
    _refused(capsys, [*RUN, "--load", "1e12", "--out", tmp_path / "a.h5"], "below the stable step", code=3)
    rc, _, err = _cli(capsys, *RUN, "--load", "-12e6", "--out", tmp_path / "b.h5")
    assert rc == 0, err
    rc, _, err = _cli(capsys, *RUN, "--t-end", "1.1e-7", "--dump-interval", "1e300", "--out", tmp_path / "c.h5")
    assert rc == 0 and "running 4 steps, to t_end = 1e-07 s" in err and "at t = 0 and at the end only" in err
    _refused(capsys, ["run", "kalthoff_winkler", "--load", "12e6", "--out", tmp_path / "k.h5"],
             "below the bar wave speed sqrt(E/rho) = 4873 m/s")
    words = _refused(capsys, [*RUN, "--model", "coupled", "--dx", "10e-3", "--horizon", "20e-3",
                              "--out", tmp_path / "d.h5"], "use a smaller dx, or model='pd' (--model pd)")
    assert "tip_enrichment" not in words
    _refused(capsys, ["calibrate", "crack_speed", "--history", tmp_path / "missing.csv"], "missing.csv does not exist")
    _refused(capsys, ["calibrate", "crack_speed", "--mean-speed", "1580", "--start", "0"], "start must be > 0")


def test_ctrl_c_keeps_the_file_and_says_how_to_finish(tmp_path, capsys, monkeypatch):
    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(runner, "simulate", interrupt)
    out = tmp_path / "stopped.h5"
    _refused(capsys, [*RUN, "--out", out], f"finish it with jaxpd run --resume {out}", code=130)
    assert len(jaxpd.read(out).times) == 1 and read_checkpoint(out).n_dumps == 1


def test_a_sweep_stopped_by_ctrl_c_marks_its_unfinished_members(tmp_path, capsys, monkeypatch):
    import importlib

    sweep_module = importlib.import_module("jaxpd.sweeps.sweep")

    def interrupt(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(sweep_module, "_run_bucket", interrupt)
    out = tmp_path / "stopped.h5"
    _refused(capsys, ["sweep", "load", "branching", "--values", "12e6,13e6", "--t-end", "1e-7", "--cpu-devices", "1",
                      "--quiet", "--out", out], "interrupted", code=130)
    assert jaxpd.read_sweep(out).status == ["interrupted", "interrupted"]


def test_a_problem_file_is_never_replaced_by_its_run(tmp_path, capsys):
    problem = tmp_path / "plate.toml"
    rc, _, err = _cli(capsys, "run", "branching", "--t-end", "1e-7", "--write-problem", problem)
    assert rc == 0, err
    before = _contents(problem)
    _refused(capsys, ["run", problem, "--out", problem, "--overwrite", "--quiet"], "is the input file")
    _refused(capsys, ["run", "branching", "--write-problem", tmp_path / "b.toml", "--out", tmp_path / "b.h5"],
             "--write-problem writes the case and stops: drop --out")
    assert _contents(problem) == before and sorted(tmp_path.iterdir()) == [problem]
    out = tmp_path / "plate.h5"  # the command's own option goes with a problem file and with --resume
    assert _cli(capsys, "--no-compile-cache", "run", problem, "--quiet", "--out", out)[0] == 0
    _refused(capsys, ["--no-compile-cache", "run", "--resume", out], "holds a finished run")


def test_flags_must_be_booleans_and_images_are_not_replaced_silently(done, tmp_path):
    sim = jaxpd.branching(1, t_end=1e-7, dump_interval=1e-7)
    kept = tmp_path / "keep.h5"
    kept.write_text("a week of results")
    for call in (lambda: jaxpd.run(sim, kept, overwrite="no"), lambda: jaxpd.sweep([sim], kept, overwrite="no"),
                 lambda: jaxpd.run(sim, save_fields="yes")):
        with pytest.raises(ValueError, match="must be True or False, got '(no|yes)' \\(str\\)"):
            call()
    image = tmp_path / "fig.png"
    image.write_bytes(b"not a figure")
    with pytest.raises(ValueError, match="fig.png exists: pass --overwrite"):
        jaxpd.plot.damage_map(done, out=image)
    assert kept.read_text() == "a week of results" and image.read_bytes() == b"not a figure"
    jaxpd.plot.damage_map(done, out=image, overwrite=True)
    assert image.read_bytes()[1:4] == b"PNG"


def test_python_entry_points_name_what_they_were_given():
    sim = jaxpd.branching(1, t_end=1e-7, dump_interval=1e-7)
    for call, words in ((lambda: jaxpd.run("x"), "sim must be a jaxpd Simulation"),
                        (lambda: jaxpd.sweep([sim, 1]), r"sims\[1\] must be a jaxpd Simulation"),
                        (lambda: jaxpd.shard(sim, 2.5), "devices must be None"),
                        (lambda: jaxpd.build_model(sim.lattice, "duran50", 4e-3), "material must be a jaxpd Material"),
                        (lambda: jaxpd.discretise("plate.toml"), "problem must be a jaxpd Problem"),
                        (lambda: jaxpd.branching(case=True), "case must be one of 1, 2, 3 .an integer., got True"),
                        (lambda: jaxpd.branching(case=2.0), "got 2.0"),
                        (lambda: jaxpd.branching(load=[1, 2]), r"load must be one number \(Pa\), got \[1, 2\]")):
        with pytest.raises(ValueError, match=words):
            call()
    load = np.zeros((2,) + sim.lattice.shape)
    load[1, 3, 4] = np.nan
    with pytest.raises(ValueError, match=r"load must be a finite number \(N\), got an array of shape \(2, 40, 100\) "
                       "with 1 entry that is not$"):
        jaxpd.build_model(sim.lattice, jaxpd.duran50(), 4e-3, load=load)


@pytest.mark.parametrize("args, words", [
    (["run", "branching", "--coordinator", "notahostport", "--num-processes", "2", "--process-id", "0"],
     "coordinator must be HOST:PORT"),
    (["run", "branching", "--process-id", "0"], "process_id needs num_processes"),
    (["calibrate", "crack_speed", "--mean-speed", "1500", "--learning-rate", "nan"], "learning_rate must be > 0"),
    (["calibrate", "crack_speed", "--mean-speed", "1500", "--window", "6e-6", "1e-6"], "0 <= t_start < t_end"),
    (["sweep", "load", "branching", "--values", "12e6", "--dx", "1e-3"], "--dx sets the lattice of the m study"),
    (["run", "branching", "--out", ""], "--out must be a file name"),
])
def test_options_that_cannot_apply_are_refused(args, words, capsys):
    _refused(capsys, args, words)


def test_environment_process_options_are_named(capsys, monkeypatch):
    monkeypatch.setenv("JAXPD_NUM_PROCESSES", "abc")
    _refused(capsys, RUN, "$JAXPD_NUM_PROCESSES must be an integer, got 'abc'")


def test_plot_dump_is_for_the_damage_map_and_finished_runs_do_not_resume(done, tmp_path, capsys):
    _refused(capsys, ["plot", done, "--kind", "summary", "--dump", "1", "--out", tmp_path / "s.png"],
             "--dump is for --kind damage")
    before = _contents(done)
    _refused(capsys, ["run", "--resume", done], "holds a finished run (status ok): there is nothing to resume")
    assert _contents(done) == before
