"""Built-in cases beyond the paper, written as problems: a plate with a hole, crack-face pressure,
an inclined edge crack. They exercise what the problem layer adds (holes, loads on crack faces,
mixed mode, PD regions of any shape); their tests assert physics (tests/test_specimens.py)."""

from __future__ import annotations

import math

from jaxpd.cases.plates import _lattice, _material, _material_spec, _time, require_load
from jaxpd.cases.references import references
from jaxpd.checks import require, require_case, require_choice, require_range
from jaxpd.geometry import Segment
from jaxpd.problem import Problem, discretise
from jaxpd.run import Simulation
from jaxpd.run.simulation import check_times

MODELS = ("pd", "coupled", "adaptive")


def _start(dt, t_end, dump_interval, load, dtype, model, scheme):
    check_times(dt, t_end, dump_interval)
    require_load(load, dtype)
    require_choice("model", model, MODELS)
    require_choice("scheme", scheme, ("explicit", "implicit"))


def _edges(horizon: float) -> dict:
    """The loaded top and bottom edges and their no-fail zone (bonds within δ of them never break)."""
    return {"top": {"edge": "top"}, "bottom": {"edge": "bottom"},
            "grips": {"near_edges": {"sides": ["bottom", "top"], "distance": horizon}}}


def _tension(load: float) -> list:
    return [{"kind": "traction", "set": side, "value": float(load)} for side in ("top", "bottom")]


def hole_plate(*, dx=1e-3, horizon=4e-3, load=12e6, size=80e-3, hole_radius=10e-3, t_end=30e-6, dt=25e-9,
               dump_interval=0.5e-6, dtype="float32", model="pd", pd_box=(50e-3, 40e-3), scheme="explicit",
               allow_unstable=False, material=None, G_c=None) -> Simulation:
    """A ``size`` × ``size`` Duran 50 plate (m) with a central hole of radius ``hole_radius`` (m), no
    pre-crack, under a sudden tension ``load`` (Pa) on its top and bottom edges (no-fail zone δ deep).

    The hoop stress peaks (3σ, Kirsch) at the two points of the hole on the horizontal axis, where
    the cracks start and run towards the sides. ``model="coupled"``: PD in a ``pd_box`` (width,
    height, m) centred on the hole, XFE around it.
    """
    _start(dt, t_end, dump_interval, load, dtype, model, scheme)
    require_range("hole_radius", hole_radius, 0.0, size / 2 - 2 * horizon)
    mat, name = _material("duran50", material, G_c)
    lattice = _lattice(size, size, dx, horizon, mat.thickness)
    c = size / 2
    sets = dict(_edges(horizon), pd_box={"box": [c - pd_box[0] / 2, c - pd_box[1] / 2, c + pd_box[0] / 2,
                                                c + pd_box[1] / 2]})
    problem = Problem.from_dict(dict(
        name="hole_plate",
        body=[{"add": {"rectangle": [0.0, 0.0, size, size]}}, {"subtract": {"circle": [c, c, hole_radius]}}],
        material=_material_spec(mat, name, None),
        discretisation=dict(dx=lattice.dx, horizon=float(horizon)),
        time=_time(dt, t_end, dump_interval, scheme, allow_unstable),
        sets=sets, loads=_tension(load), no_fail=["grips"],
        model=dict(kind=model, pd_region="pd_box" if model == "coupled" else None, dtype=str(dtype)),
        references=references("hole_plate", mat, paper_configuration=False),
    ))
    return discretise(problem, config=dict(load_pa=load, hole_radius_m=hole_radius, material=name))


def crack_face_pressure(case: int = 1, *, load=12e6, t_end=46e-6, dt=25e-9, dump_interval=2e-6, dtype="float32",
                        dx=None, horizon=None, model="pd", scheme="explicit", allow_unstable=False,
                        material=None, G_c=None) -> Simulation:
    """The Duran 50 branching plate (paper §6.1.1 geometry) with the pressure ``load`` (Pa) on the
    faces of its pre-crack instead of tension on its edges (the edges are free).

    A no-fail band holds the first node rows beside the faces, up to 2δ short of the tip (the
    pressure acts on those rows, which would tear off first otherwise, as a loaded edge does).
    ``case`` 1/2/3: δ = 4/2/1 mm, Δx = δ/4, as :func:`~jaxpd.cases.branching`.
    """
    from jaxpd.cases.plates import HORIZONS, PLATE_INTERFACE_X, _model

    require_case(case, tuple(HORIZONS))
    _start(dt, t_end, dump_interval, load, dtype, model, scheme)
    horizon = HORIZONS[case] if horizon is None else horizon
    dx = horizon / 4 if dx is None else dx
    mat, name = _material("duran50", material, G_c)
    lattice = _lattice(100e-3, 40e-3, dx, horizon, mat.thickness)
    notch = [[0.0, 20e-3], [50e-3, 20e-3]]
    problem = Problem.from_dict(dict(
        name="crack_face_pressure",
        body=[{"add": {"rectangle": [0.0, 0.0, lattice.length, lattice.height]}}],
        material=_material_spec(mat, name, None),
        discretisation=dict(dx=lattice.dx, horizon=float(horizon)),
        time=_time(dt, t_end, dump_interval, scheme, allow_unstable),
        cracks=[{"points": notch}],
        sets={"faces": {"box": [0.0, 20e-3 - lattice.dx, 50e-3 - 2 * horizon, 20e-3 + lattice.dx]}},
        loads=[{"kind": "pressure", "crack": 0, "value": float(load)}], no_fail=["faces"],
        model=dict(_model(model, lattice, PLATE_INTERFACE_X, (Segment(*map(tuple, notch)),)), dtype=str(dtype)),
        references=references("crack_face_pressure", mat, paper_configuration=False),
    ))
    return discretise(problem, config=dict(paper_case=case, load_pa=load, material=name))


def inclined_crack(*, angle_deg=45.0, crack_length=20e-3, size=60e-3, dx=0.5e-3, horizon=2e-3, load=10e6,
                   t_end=40e-6, dt=25e-9, dump_interval=1e-6, dtype="float32", model="pd", scheme="explicit",
                   allow_unstable=False, material=None, G_c=None) -> Simulation:
    """An edge crack at ``angle_deg`` (30–60°) to the x axis (the left edge's normal; 45° is also the
    angle to the edge), of length ``crack_length``
    (m), in a ``size`` × ``size`` Duran 50 plate (m) under sudden tension ``load`` (Pa) on its top
    and bottom edges: mixed mode I + II. The crack starts at mid-height minus half its rise, so its
    tip sits near the plate's centre; the maximum-hoop-stress kink angle from K_I, K_II of the same
    geometry is :func:`~jaxpd.xfem.plate_stress_intensity` + :func:`~jaxpd.xfem.mts_kink_angle`.
    ``model="coupled"``: PD in a box of 4δ around the crack's tip and the growth ahead of it.
    """
    _start(dt, t_end, dump_interval, load, dtype, model, scheme)
    require(30.0 <= angle_deg <= 60.0, f"angle_deg must be in [30, 60] degrees, got {angle_deg!r}")
    require_range("crack_length", crack_length, 4 * horizon, 0.6 * size)
    mat, name = _material("duran50", material, G_c)
    lattice = _lattice(size, size, dx, horizon, mat.thickness)
    a = math.radians(angle_deg)
    rise = crack_length * math.sin(a)
    # on a lattice line between node rows, plus Δx/4: a 45° crack then passes no node (XFE refuses one that does)
    y0 = round((size / 2 - rise / 2) / lattice.dx) * lattice.dx + lattice.dx / 4
    tip = [crack_length * math.cos(a), y0 + rise]
    problem = Problem.from_dict(dict(
        name="inclined_crack",
        body=[{"add": {"rectangle": [0.0, 0.0, size, size]}}],
        material=_material_spec(mat, name, None),
        discretisation=dict(dx=lattice.dx, horizon=float(horizon)),
        time=_time(dt, t_end, dump_interval, scheme, allow_unstable),
        cracks=[{"points": [[0.0, y0], tip]}],
        sets=dict(_edges(horizon), tip_box={"box": [tip[0] - 4 * horizon, tip[1] - 4 * horizon, size,
                                                   tip[1] + 4 * horizon]}),
        loads=_tension(load), no_fail=["grips"],
        model=dict(kind=model, pd_region="tip_box" if model == "coupled" else None, dtype=str(dtype)),
        references=references("inclined_crack", mat, paper_configuration=False),
    ))
    return discretise(problem, config=dict(angle_deg=angle_deg, crack_length_m=crack_length, load_pa=load,
                                           material=name))
