"""Built-in studies: lists of built-in case runs that differ in one parameter, run as one sweep.

- :func:`delta_study`: the paper's δ-convergence study (§6.1.1, §6.1.2): cases 1–3, δ = 4, 2,
  1 mm at m = δ/Δx = 4.
- :func:`m_study`: m-convergence at fixed Δx: δ = m Δx for m = 2, 3, 4, 5 (Δx = 0.5 mm).
- :func:`parameter_study`: any case option (``load``, ``G_c``, ``s_c``, ``dt``, …) over values.
"""

from __future__ import annotations

import dataclasses
import inspect
from typing import Sequence

from jaxpd.cases.plates import HORIZONS
from jaxpd.cases.registry import CASES, get_case
from jaxpd.checks import require, require_choice
from jaxpd.materials import Material
from jaxpd.run import Simulation
from jaxpd.sweeps import sweep


@dataclasses.dataclass
class Study:
    """Members of one sweep: ``simulations`` with their ``labels``, made from the built-in case
    ``case_name`` by varying ``parameter`` over ``values`` with the other ``options`` fixed."""

    name: str
    case_name: str
    parameter: str
    values: list
    labels: list[str]
    simulations: list[Simulation]
    options: dict

    def describe(self) -> dict:
        """The study as JSON-ready data (written to the sweep file)."""
        values = [v if isinstance(v, (int, float)) else _text(v) for v in self.values]
        return dict(study=self.name, case=self.case_name, parameter=self.parameter, values=values,
                    options={k: v for k, v in self.options.items() if isinstance(v, (str, int, float, bool))})

    def run(self, out=None, **sweep_options):
        """Run the study with :func:`jaxpd.sweeps.sweep`; ``out``: one HDF5 file for all members."""
        return sweep(self.simulations, out, labels=self.labels, study=self.describe(), **sweep_options)


def _text(value) -> str:
    """A parameter value for a label: numbers in ``g`` format, preset materials by name, a
    :class:`~jaxpd.materials.Material` by its E and G_c."""
    if isinstance(value, (int, float)):
        return f"{value:g}"
    if isinstance(value, Material):
        return f"E={float(value.E):g},G_c={float(value.G_c):g}"
    return str(value)


def _values(values: Sequence, parameter: str) -> list:
    values = list(values)
    require(len(values) > 0, f"{parameter} values must not be empty")
    return values


def delta_study(name: str = "branching", *, cases: Sequence[int] = (1, 2, 3), **options) -> Study:
    """The δ-study: the paper cases ``cases`` of the built-in case ``name`` (δ = 4/2/1 mm, Δx = δ/4); ``options``
    are passed to the case function (e.g. ``model``, ``dtype``, ``t_end``)."""
    cases = _values(cases, "cases")
    sims = [get_case(name, case=c, **options) for c in cases]
    labels = [f"case {c}: delta={1e3 * HORIZONS[c]:g} mm" for c in cases]
    return Study("delta", name, "case", cases, labels, sims, options)


def m_study(name: str = "branching", *, ms: Sequence[int] = (2, 3, 4, 5), dx: float = 0.5e-3, **options) -> Study:
    """The m-study: δ = m·``dx`` for each m of ``ms`` at fixed lattice spacing ``dx`` (m)."""
    ms = _values(ms, "m")
    for m in ms:
        require(isinstance(m, int) and m >= 1, f"m must be an integer >= 1, got {m!r}")
    sims = [get_case(name, dx=dx, horizon=m * dx, **options) for m in ms]
    labels = [f"m={m}: delta={1e3 * m * dx:g} mm" for m in ms]
    return Study("m", name, "m", ms, labels, sims, dict(options, dx=dx))


def parameter_study(name: str, parameter: str, values: Sequence, **options) -> Study:
    """The built-in case ``name`` run once per value of its option ``parameter`` (e.g. ``"load"`` in Pa, ``"G_c"``
    in J/m², ``"s_c"``)."""
    require_choice("case name", name, tuple(CASES))
    accepted = tuple(inspect.signature(CASES[name]).parameters)
    require_choice("parameter", parameter, accepted)
    values = _values(values, parameter)
    require(parameter not in options, f"{parameter} is the swept parameter; do not also fix it")
    sims = [get_case(name, **{parameter: v}, **options) for v in values]
    labels = [f"{parameter}={_text(v)}" for v in values]
    return Study(parameter, name, parameter, values, labels, sims, options)
