"""Rebuilding a run's simulation from the problem its file stores, and resuming it."""

from __future__ import annotations

from jaxpd.checks import require
from jaxpd.io.hdf5 import read_config
from jaxpd.problem.discretise import discretise
from jaxpd.problem.spec import Problem
from jaxpd.run import Result, Simulation
from jaxpd.run import resume as resume_simulation

#: Configuration entries that :func:`~jaxpd.problem.discretise` derives itself (not carried over).
_DERIVED = ("problem", "case", "model", "dx_m", "horizon_m", "notches", "plate_m", "thickness_m", "references",
            "n_body_nodes",
            "dt_s", "t_end_s", "dump_every", "n_steps", "stable_dt_s", "dtype", "scheme")


def simulation_of(path) -> Simulation:
    """The simulation that wrote the run file ``path``, rebuilt from the problem it stores (a
    built-in case or a problem file alike). ValueError if it stores none (a simulation assembled
    by hand: pass it to :func:`resume`)."""
    case, config = read_config(path)
    require("problem" in config, f"file {path!s} stores no problem (its simulation was assembled by hand): pass "
            "that simulation to resume()")
    extra = {k: v for k, v in config.items() if k not in _DERIVED}
    return discretise(Problem.from_dict(config["problem"]), name=case, config=extra)


def resume(path, sim: Simulation | None = None, *, progress: bool | None = None) -> Result:
    """Finish the interrupted run in ``path`` (:func:`jaxpd.run.resume`); ``sim`` defaults to the
    simulation rebuilt from the file's problem (:func:`simulation_of`)."""
    return resume_simulation(path, simulation_of(path) if sim is None else sim, progress=progress)
