"""Rebuilding a built-in case's simulation from the recipe its run file stores, and resuming it."""

from __future__ import annotations

from jaxpd.cases.plates import CASES
from jaxpd.checks import require, require_choice
from jaxpd.io.hdf5 import read_config
from jaxpd.run import Result, Simulation
from jaxpd.run import resume as resume_simulation


def from_recipe(recipe: dict) -> Simulation:
    """The simulation a recipe (``{"case": name, "options": {...}}``, see :mod:`jaxpd.cases.plates`) describes."""
    require(isinstance(recipe, dict) and "case" in recipe and "options" in recipe,
            f"a recipe is a dict with 'case' and 'options', got {recipe!r}")
    require_choice("case name", recipe["case"], tuple(CASES))
    return CASES[recipe["case"]](**recipe["options"])


def simulation_of(path) -> Simulation:
    """The simulation that wrote the run file ``path``, rebuilt from its stored recipe.

    Raises ValueError if the file records no recipe (a run not made from a built-in case: pass
    its simulation to :func:`resume`).
    """
    recipe = read_config(path)[1].get("recipe")
    require(recipe is not None, f"file {path!s} records no built-in case recipe; pass the simulation to resume()")
    return from_recipe(recipe)


def resume(path, sim: Simulation | None = None, *, progress: bool | None = None) -> Result:
    """Finish the interrupted run in ``path`` (:func:`jaxpd.run.resume`); ``sim`` defaults to the
    built-in case rebuilt from the file's recipe (:func:`simulation_of`)."""
    return resume_simulation(path, simulation_of(path) if sim is None else sim, progress=progress)
