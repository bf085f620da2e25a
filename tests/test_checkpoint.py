"""Checkpoint and restart: a killed or interrupted run, resumed, equals the uninterrupted run bit for bit."""

import os
import signal
import subprocess
import sys
import time

import h5py
import jax
import numpy as np
import pytest
from runs import cli

import jaxpd
from jaxpd.run import runner
from jaxpd.io.hdf5 import read_checkpoint
from jaxpd.problem import resume

# Branching case 1, float64: 800 steps, 21 dumps, a few seconds of stepping after the 5th dump.
RUN = ["branching", "--case", "1", "--dtype", "float64", "--t-end", "20e-6", "--dump-interval", "1e-6"]


def _cli(*args, **kwargs):
    return subprocess.run([sys.executable, "-m", "jaxpd.cli", *args], capture_output=True, text=True, **kwargs)


def _assert_same_run(path, reference):
    """The dumps, summary (but wall time) and final checkpoint of two files are identical."""
    a, b = jaxpd.read(path), jaxpd.read(reference)
    for name in ("times", "steps", "n_broken", "damage"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert {k: v for k, v in a.summary.items() if k != "wall_s"} == \
        {k: v for k, v in b.summary.items() if k != "wall_s"}
    ca, cb = read_checkpoint(path), read_checkpoint(reference)
    assert ca.paths == cb.paths and ca.n_dumps == cb.n_dumps == len(b.times)
    for x, y in zip(ca.leaves, cb.leaves):
        assert x.dtype == y.dtype
        np.testing.assert_array_equal(x, y)


@pytest.mark.slow
def test_killed_run_resumes_bitwise(tmp_path, x64):
    out = tmp_path / "killed.h5"
    proc = subprocess.Popen([sys.executable, "-m", "jaxpd.cli", "run", *RUN, "--checkpoint-every", "1",
                             "--out", str(out), "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    n_seen, deadline = 0, time.monotonic() + 300
    try:
        while n_seen < 5 and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.02)
            try:  # the reader opens without locking; a read caught mid-flush fails: retry
                n_seen = len(jaxpd.read(out).times)
            except (ValueError, OSError, KeyError):
                pass
        still_running = proc.poll() is None
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait()
    assert still_running and proc.returncode == -signal.SIGKILL, proc.stderr.read().decode()
    killed = jaxpd.read(out)
    assert 5 <= len(killed.times) < 21 and killed.summary == {}  # stopped before its end
    assert np.all(np.isfinite(killed.damage)) and np.all(np.isfinite(killed.times))
    assert read_checkpoint(out).n_dumps <= len(killed.times)

    done = _cli("run", "--resume", str(out), "--quiet")
    assert done.returncode == 0, done.stderr
    reference = tmp_path / "reference.h5"
    jaxpd.run(jaxpd.branching(1, dtype="float64", t_end=20e-6, dump_interval=1e-6), reference, progress=False)
    _assert_same_run(out, reference)
    assert jaxpd.read(out).summary["status"] == "ok" and len(jaxpd.read(out).times) == 21


class _Interrupt(Exception):
    pass


@pytest.mark.slow
def test_interrupted_coupled_run_round_trips_the_state(tmp_path, x64, monkeypatch):
    sim = jaxpd.branching(1, model="coupled", dtype="float64", t_end=4e-6, dump_interval=1e-6)
    assert isinstance(sim.state.u, tuple)  # dof blocks
    reference = tmp_path / "reference.h5"
    whole = jaxpd.run(sim, reference, progress=False, checkpoint_every=2)

    out = tmp_path / "interrupted.h5"
    calls = []
    simulate = runner.simulate

    def stop_at_fourth_chunk(*args, **kwargs):
        calls.append(1)
        if len(calls) == 4:
            raise _Interrupt
        return simulate(*args, **kwargs)

    monkeypatch.setattr(runner, "simulate", stop_at_fourth_chunk)
    with pytest.raises(_Interrupt):
        jaxpd.run(sim, out, progress=False, checkpoint_every=2)
    monkeypatch.setattr(runner, "simulate", simulate)
    assert len(jaxpd.read(out).times) == 4 and read_checkpoint(out).n_dumps == 3  # dump 3 is dropped

    result = resume(out, progress=False)
    assert jax.tree.structure(result.state) == jax.tree.structure(whole.state)
    for x, y, saved in zip(jax.tree.leaves(result.state), jax.tree.leaves(whole.state), read_checkpoint(out).leaves):
        assert x.dtype == y.dtype == saved.dtype
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
        np.testing.assert_array_equal(saved, np.asarray(y))
    np.testing.assert_array_equal(result.damage, whole.damage)
    _assert_same_run(out, reference)

    with pytest.raises(ValueError, match="does not fit the rebuilt simulation"):
        resume(out, jaxpd.branching(1, dtype="float64", t_end=4e-6, dump_interval=1e-6), progress=False)


def test_resume_refuses_files_without_a_checkpoint(tmp_path, capsys):
    plain = tmp_path / "plain.h5"
    jaxpd.run(jaxpd.branching(1, t_end=1e-6, dump_interval=1e-6), plain, progress=False, checkpoint_every=0)
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f["x"] = np.zeros(3)
    junk = tmp_path / "junk.h5"
    junk.write_text("not hdf5")
    cases = [(["--resume", str(plain)], "has no checkpoint"),
             (["--resume", str(foreign)], "not a jaxpd output file"),
             (["--resume", str(junk)], "not a readable HDF5 file"),
             (["--resume", str(tmp_path / "missing.h5")], "not a readable HDF5 file"),
             (["branching", "--resume", str(plain), "--dt", "1e-8"], "drop CASE, --dt"),
             ([], "give a CASE")]
    for args, words in cases:
        proc = cli(capsys, "run", *args)
        code, stderr = proc.returncode, proc.stderr
        lines = stderr.strip().splitlines()
        assert code == 2 and len(lines) == 1 and "Traceback" not in stderr, (args, stderr)
        assert words in lines[0], (args, lines[0])
    with pytest.raises(ValueError, match="has no checkpoint"):
        resume(plain)
