"""Helpers shared by the test modules: built-in case runs (each run once per session), energy drift."""

import functools
import subprocess

import jax

import jaxpd


@functools.cache
def case_run(name: str, case: int, model: str = "pd", dtype: str = "float32") -> jaxpd.Result:
    """``jaxpd.run`` of a built-in case; float64 runs enable 64-bit JAX for their duration."""
    if dtype == "float64":
        with jax.enable_x64(True):
            return jaxpd.run(jaxpd.get_case(name, case=case, model=model, dtype=dtype), progress=False)
    return jaxpd.run(jaxpd.get_case(name, case=case, model=model, dtype=dtype), progress=False)


def cli(capsys, *args) -> subprocess.CompletedProcess:
    """``jaxpd ARGS`` run in this process (no interpreter start-up per call), as a completed process."""
    from jaxpd.cli import main

    try:
        code = main([str(a) for a in args])
    except SystemExit as exit:  # argparse errors
        code = exit.code
    out, err = capsys.readouterr()
    return subprocess.CompletedProcess(args, code, out, err)


def advance(model, state, dt, n_steps: int, scheme=jaxpd.CentralDifference()):
    """The state after ``n_steps`` steps of ``scheme`` (:func:`jaxpd.simulate`)."""
    return jaxpd.simulate(model, state, scheme, dt, n_steps=n_steps).state


def energy_drift(model, state, advance_chunk, n_chunks: int):
    """``(drift, moved, state)`` over ``n_chunks`` calls of ``advance_chunk(state) -> state``.

    ``drift``: max |E − E0| / E0 of kinetic + elastic energy (no breaking, no load);
    ``moved``: max kinetic / E0, to show the energy really moves between strain and motion.
    """
    def energy(s):
        kinetic = float(model.kinetic_energy(s.v))
        return kinetic + float(model.elastic_energy(s.u, s.bonds)), kinetic

    e0, _ = energy(state)
    drift, moved = 0.0, 0.0
    for _ in range(n_chunks):
        state = advance_chunk(state)
        e, kinetic = energy(state)
        drift = max(drift, abs(e - e0) / e0)
        moved = max(moved, kinetic / e0)
    return drift, moved, state
