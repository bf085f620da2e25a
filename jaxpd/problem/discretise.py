"""One builder for every model: a :class:`~jaxpd.problem.Problem` as a pure-PD, XFEM or coupled
model, inside a ready-to-run :class:`~jaxpd.run.Simulation`."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np

from jaxpd.adaptive import AdaptiveDivision, AdaptiveOptions
from jaxpd.checks import require
from jaxpd.coupling import build_coupled_model
from jaxpd.coupling.model import xfe_elements
from jaxpd.pd import build_model
from jaxpd.problem.layout import Layout, layout
from jaxpd.problem.spec import Problem
from jaxpd.run import Simulation, make_simulation
from jaxpd.schedule import Schedule, TimeTable
from jaxpd.xfem.model import build_xfem_model


def _table(amplitudes: list[dict], dtype) -> TimeTable:
    """The :class:`~jaxpd.schedule.TimeTable` of amplitude specs (ramp or table), rows padded to one
    length by repeating their last point."""
    rows = []
    for amp in amplitudes:
        if amp["kind"] == "ramp":
            rows.append(([0.0, float(amp["time"])], [0.0, 1.0]))
        else:
            rows.append(([float(t) for t in amp["times"]], [float(v) for v in amp["values"]]))
    n = max(len(t) for t, _ in rows)
    times = [t + [t[-1]] * (n - len(t)) for t, _ in rows]
    values = [v + [v[-1]] * (n - len(v)) for _, v in rows]
    return TimeTable(times=jnp.asarray(times, dtype), values=jnp.asarray(values, dtype))


def _schedule(lay: Layout, as_dofs, dtype) -> Schedule | None:
    """The model's :class:`~jaxpd.schedule.Schedule` of the timed loads and velocities, or None;
    ``as_dofs``: the model's :meth:`~jaxpd.model.AbstractModel.grid_dofs` (of a ``(k, 2, ny, nx)`` stack)."""
    if not lay.timed_loads and not lay.timed_velocities:
        return None
    out = {}
    for key, timed in (("forces", lay.timed_loads), ("velocities", lay.timed_velocities)):
        if timed:
            out[key] = as_dofs(jnp.asarray(np.stack([p for p, _ in timed]), dtype))
            out[("force" if key == "forces" else "velocity") + "_amplitude"] = _table([a for _, a in timed], dtype)
    return Schedule(**out)


def _common(lay: Layout, problem: Problem, dtype) -> dict:
    d = problem.spec["discretisation"]
    return dict(cracks=tuple(s for segments in lay.cracks for s in segments), load=lay.load,
                velocity_bc=(lay.velocity_mask, np.where(lay.velocity_mask, lay.velocity, 0.0)),
                dtype=jnp.dtype(dtype), horizon=float(d["horizon"]), partial_volume=d["partial_volume"])


def _require_tips_in_pd(lay: Layout, pd_nodes: np.ndarray) -> None:
    """No crack tip or polyline kink may lie in an XFE element (corners all in the body, one of them
    not PD): the coupled model has no crack-tip enrichment (paper §4), and a kink inside an element
    is the tip of a segment. ValueError naming the crack otherwise; ends on the body's boundary
    (outside every element) are not tips."""
    la = lay.lattice
    x, y = la.coordinates()
    elements = xfe_elements(lay.body, pd_nodes)
    tol = 1e-9 * la.dx
    for k, segments in enumerate(lay.cracks):
        points = [segments[0].start] + [s.end for s in segments]
        for j, (px, py) in enumerate(points):
            inside = ((x[:-1, :-1] - tol <= px) & (px <= x[:-1, 1:] + tol) & (y[:-1, :-1] - tol <= py)
                      & (py <= y[1:, :-1] + tol))
            what = "tip" if j in (0, len(points) - 1) else f"kink (point {j})"
            require(not (elements & inside).any(), f"model.pd_region misses the {what} ({px:g}, {py:g}) m of "
                    f"cracks[{k}]: it lies in an XFE element, and the coupled model has no crack-tip enrichment; "
                    "grow the PD region to hold it")


def discretise(problem: Problem, model: str | None = None, pd_region=None, *, dtype: str | None = None,
               name: str | None = None, config: dict | None = None) -> Simulation:
    """The :class:`~jaxpd.run.Simulation` of ``problem``, refused (ValueError naming the key) before
    anything is built when the problem does not fit together.

    - ``model``: ``"pd"``, ``"xfem"`` or ``"coupled"`` (default: the problem's ``model.kind``);
      ``pd_region``: a point-set name or shape for the coupled model (default the problem's).
    - ``dtype``: ``"float32"``/``"float64"`` (default the problem's); ``name``: the run's name
      (default the problem's); ``config``: extra JSON-ready facts for the output.

    The output configuration holds the whole problem (``config["problem"]``), so the run can be
    rebuilt from its file (:func:`jaxpd.problem.simulation_of`).
    """
    require(isinstance(problem, Problem), f"problem must be a jaxpd Problem (jaxpd.read_problem(path) reads a "
            f"file, Problem.from_dict a table), got {problem!r} ({type(problem).__name__})")
    overrides = {k: v for k, v in (("kind", model), ("pd_region", pd_region), ("dtype", dtype)) if v is not None}
    if overrides:
        problem = problem.replace(model=overrides)
    kind = problem.spec["model"]["kind"]  # checked by Problem.from_dict
    dtype = problem.spec["model"]["dtype"]
    lay = layout(problem)
    common = _common(lay, problem, dtype)
    material = lay.material
    s_c = problem.spec["material"].get("s_c")
    exists = None if lay.body.all() else lay.body
    horizon = common.pop("horizon")
    adapt = None
    if kind == "pd":
        built, history = build_model(lay.lattice, material, horizon, no_fail=lay.no_fail, s_c=s_c, exists=exists,
                                     **common)
    elif kind == "xfem":
        require(exists is None, "model.kind = 'xfem' needs a rectangular body (no holes or added shapes)")
        common.pop("partial_volume")  # crack tips inside the body get branch-function enrichment
        built, history = build_xfem_model(lay.lattice, material, tip_enrichment=True, **common)
    elif kind == "adaptive":
        adapt = _adaptive(lay, problem, common, horizon, s_c)
        built, history = adapt.model, adapt.history0
    else:
        _require_tips_in_pd(lay, lay.pd_nodes)
        built, history = build_coupled_model(lay.lattice, material, horizon, lay.pd_nodes, no_fail=lay.no_fail,
                                             s_c=s_c, exists=exists, **common)
    schedule = _schedule(lay, built.grid_dofs, dtype)
    if schedule is not None:
        built = dataclasses.replace(built, schedule=schedule)
    t = problem.spec["time"]
    cfg = dict(case=name or problem.name, model=kind, dx_m=lay.lattice.dx, horizon_m=horizon,
               notches=[[list(s.start), list(s.end)] for s in lay.tracked],
               plate_m=[lay.lattice.length, lay.lattice.height], thickness_m=lay.lattice.thickness,
               n_body_nodes=int(lay.body.sum()),
               references=problem.spec["references"])
    cfg.update(config or {})
    cfg["problem"] = problem.to_dict()
    sim = make_simulation(name or problem.name, built, history, lattice=lay.lattice, dt=float(t["dt"]),
                          t_end=float(t["t_end"]), dump_interval=float(t["dump_interval"]), cracks=lay.tracked,
                          config=cfg, allow_unstable=t["allow_unstable"], scheme=t["scheme"])
    if adapt is not None:
        require(t["scheme"] == "explicit", "model.kind = 'adaptive' runs the explicit scheme only")
        adapt.start(sim.dump_every, sim.model)
        sim = dataclasses.replace(sim, adapt=adapt)
    return sim


def _adaptive(lay: Layout, problem: Problem, common: dict, horizon: float, s_c) -> AdaptiveDivision:
    """The :class:`~jaxpd.adaptive.AdaptiveDivision` of an adaptive run of ``lay``."""
    tracked = [segments[-1] in lay.tracked for segments in lay.cracks]
    options = AdaptiveOptions(**problem.spec["model"].get("adaptive", {}))
    return AdaptiveDivision(lay.lattice, lay.material, horizon, cracks=lay.cracks, tracked=tracked, body=lay.body,
                            no_fail=lay.no_fail, load=common["load"], velocity_bc=common["velocity_bc"],
                            partial_volume=common["partial_volume"], s_c=s_c, dtype=common["dtype"], options=options)
