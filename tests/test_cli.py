"""The `jaxpd` command, the HDF5 output and the error paths."""

import json

import h5py
import numpy as np
import pytest

from runs import cli

import jaxpd


def test_run_and_info_json(tmp_path, capsys):
    out = tmp_path / "b.h5"
    proc = cli(capsys, "run", "branching", "--case", "1", "--t-end", "4e-6", "--out", str(out), "--json", "--quiet")
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout.strip().splitlines()[-1])
    for key in ("n_nodes", "n_bonds", "n_steps", "wall_s", "branch_x_m", "tip_x_m", "max_speed_m_s", "dtype"):
        assert key in summary
    assert summary["n_nodes"] == 4000 and summary["n_steps"] == 160 and summary["dtype"] == "float32"
    info = cli(capsys, "info", str(out), "--json")
    assert info.returncode == 0, info.stderr
    back = json.loads(info.stdout)
    assert back["n_steps"] == 160 and back["tip_x_m"] == summary["tip_x_m"]
    data = jaxpd.read(out)
    assert data.damage.shape == (3, 40, 100)  # dumps at 0, 2, 4 µs
    np.testing.assert_allclose(data.times, [0.0, 2e-6, 4e-6], rtol=1e-12)
    assert data.config["paper_case"] == 1 and data.version == jaxpd.__version__


@pytest.mark.parametrize(
    "args, words",
    [
        (["run", "nocase"], "CASE must be one of 'branching'"),
        (["run", "branching", "--case", "7"], "invalid choice"),
        (["run", "branching", "--bogus"], "unrecognized arguments"),
        (["run", "branching", "--dx", "0"], "dx must be > 0"),
        (["run", "branching", "--dx", "1e-3", "--horizon", "0.5e-3"], "horizon must be >= dx"),
        (["run", "branching", "--t-end", "0"], "t_end must be > 0"),
        (["run", "branching", "--t-end", "-1"], "t_end must be > 0"),
        (["run", "branching", "--dt", "1e-6"], "dt must be <= the stable step"),
        (["run", "branching", "--dtype", "float16"], "invalid choice"),
    ],
)
def test_bad_cli_input_is_one_line_exit_2(args, words, tmp_path, capsys):
    proc = cli(capsys, *args, "--out", str(tmp_path / "x.h5")) if args[0] == "run" else cli(capsys, *args)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr
    assert words in lines[0]


def test_info_refuses_unreadable_and_foreign_files(tmp_path, capsys):
    junk = tmp_path / "junk.h5"
    junk.write_text("not hdf5")
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f["x"] = np.zeros(3)
    for path, words in ((junk, "not a readable HDF5 file"), (foreign, "not a jaxpd output file"),
                        (tmp_path / "missing.h5", "not a readable HDF5 file")):
        proc = cli(capsys, "info", str(path))
        assert proc.returncode == 2
        assert len(proc.stderr.strip().splitlines()) == 1 and words in proc.stderr


def test_python_api_errors_name_the_parameter():
    with pytest.raises(ValueError, match="dt must be <= the stable step"):
        jaxpd.branching(1, dt=1e-6)
    with pytest.raises(ValueError, match="t_end must be > 0"):
        jaxpd.branching(1, t_end=0.0)
    with pytest.raises(ValueError, match="case must be one of 1, 2, 3"):
        jaxpd.branching(4)
    with pytest.raises(ValueError, match="case name must be one of"):
        jaxpd.get_case("nope")
    with pytest.raises(ValueError, match="dx must be > 0"):
        jaxpd.Lattice.rectangle(0.1, 0.04, -1e-3, 1e-3)


@pytest.mark.slow
def test_instability_stops_the_run_and_keeps_earlier_dumps(tmp_path, capsys):
    out = tmp_path / "unstable.h5"
    sim = jaxpd.branching(1, dt=1.2e-6, t_end=400e-6, dump_interval=12e-6, allow_unstable=True)
    with pytest.raises(jaxpd.InstabilityError, match=r"at step \d+") as err:
        jaxpd.run(sim, out, progress=False)
    data = jaxpd.read(out)
    assert data.damage.shape[0] >= 1
    assert np.all(data.steps < err.value.step)  # every dump kept is from before the bad step
    assert np.all(np.isfinite(data.damage))
    proc = cli(capsys, "run", "branching", "--dt", "1.2e-6", "--t-end", "400e-6", "--dump-interval", "12e-6",
                "--allow-unstable", "--quiet", "--out", str(tmp_path / "u2.h5"))
    assert proc.returncode == 3 and "unstable" in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.slow
def test_calibrate_command(tmp_path, capsys):
    proc = cli(capsys, "calibrate", "crack_speed", "--mean-speed", "1580", "--window", "6e-6", "16e-6", "--t-end", "16e-6",
                "--steps", "2", "--json")
    assert proc.returncode == 0, proc.stderr
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    assert result["parameter"] == "G_c" and result["n_steps"] == 2 and result["value"] > 0
    bad = cli(capsys, "calibrate", "crack_speed", "--history", str(tmp_path / "missing.csv"))
    assert bad.returncode == 2 and "--history file" in bad.stderr and len(bad.stderr.strip().splitlines()) == 1


@pytest.mark.slow
def test_compile_cache_is_on_for_the_command_and_can_be_turned_off(tmp_path, capsys, monkeypatch):
    """A ``jaxpd`` process stores its compiled programs in $JAXPD_COMPILE_CACHE; a second process
    loads them (its output is the same) and ``--no-compile-cache`` stores none."""
    import os
    import subprocess
    import sys

    cache = tmp_path / "cache"
    env = dict(os.environ, JAXPD_COMPILE_CACHE=str(cache))
    run = ["run", "branching", "--case", "1", "--t-end", "2e-6", "--quiet", "--json"]
    first = subprocess.run([sys.executable, "-m", "jaxpd.cli", *run, "--out", str(tmp_path / "a.h5")], env=env,
                           capture_output=True, text=True)
    assert first.returncode == 0, first.stderr
    entries = sorted(p.name for p in cache.iterdir())
    assert len(entries) >= 3  # the stepping loop and the dump's small programs
    second = subprocess.run([sys.executable, "-m", "jaxpd.cli", *run, "--out", str(tmp_path / "b.h5")], env=env,
                            capture_output=True, text=True)
    assert second.returncode == 0, second.stderr
    assert sorted(p.name for p in cache.iterdir()) == entries  # nothing new: all loaded
    np.testing.assert_array_equal(jaxpd.read(tmp_path / "a.h5").damage, jaxpd.read(tmp_path / "b.h5").damage)
    other = tmp_path / "other"
    monkeypatch.setenv("JAXPD_COMPILE_CACHE", str(other))
    off = cli(capsys, "--no-compile-cache", *run, "--out", str(tmp_path / "c.h5"))
    assert off.returncode == 0, off.stderr
    assert not other.exists()
