"""The paper's examples as built-in cases, shared by the CLI, tests, scripts and notebooks.

Each case function checks its own options, writes the case as a :class:`~jaxpd.problem.Problem`
and discretises it; the run file stores the problem, from which the run can be rebuilt and resumed
(:func:`jaxpd.resume`), and ``jaxpd run CASE --write-problem FILE.toml`` writes it as an
editable file.
"""

from __future__ import annotations

import numpy as np

from jaxpd.cases.references import references
from jaxpd.checks import require, require_case, require_choice, require_finite, require_positive
from jaxpd.geometry import Lattice, Segment
from jaxpd.materials import PRESETS, Material
from jaxpd.problem import Problem, discretise
from jaxpd.problem.memory import require_fits
from jaxpd.problem.spec import MATERIAL_FIELDS, require_in_dtype
from jaxpd.run import Simulation
from jaxpd.run.simulation import check_times

#: Paper cases of the branching plate: case -> horizon δ (m); Δx = δ / 4.
HORIZONS = {1: 4e-3, 2: 2e-3, 3: 1e-3}
MODELS = ("pd", "coupled", "adaptive")
#: XFE/PD interface of the glass plates (m): XFE nodes at x < 46 mm (REFERENCE.md §0, Table 3).
PLATE_INTERFACE_X = 46e-3
#: XFE/PD interface of the Kalthoff–Winkler specimen (m): XFE nodes at x < 43 mm.
KW_INTERFACE_X = 43e-3
#: The paper's loads: edge tractions of the glass plates (Pa), impact speed of Kalthoff–Winkler (m/s).
PAPER_LOADS = {"branching": 12e6, "crack_speed": 14e6, "kalthoff_winkler": 16.5}


def _lattice(length: float, height: float, dx, horizon, thickness) -> Lattice:
    """The lattice of a ``length`` × ``height`` plate (m) at spacing ``dx`` for ``horizon`` δ (m),
    refused when it cannot fit in memory."""
    require_positive("horizon", horizon, "m")
    require_positive("dx", dx, "m")
    require(horizon >= dx, f"horizon must be >= dx = {dx} m, got {horizon}")
    lattice = Lattice.rectangle(length, height, float(dx), float(thickness))
    require_fits(lattice, float(horizon))
    return lattice


def _require_tips_in_pd(lattice: Lattice, interface_x: float, cracks) -> None:
    """The pre-crack tips must lie past the XFE elements of a coupled model (it has no crack-tip
    enrichment): ValueError naming dx otherwise."""
    x, _ = lattice.coordinates()
    n_xfe = int(np.sum(x[0] < interface_x))
    xfe_end = float(x[0][min(n_xfe, lattice.nx - 1)])
    for crack in cracks:
        require(crack.end[0] >= xfe_end - 1e-9 * lattice.dx,
                f"with dx = {lattice.dx:g} m the XFE elements of the coupled model reach x = {xfe_end * 1e3:g} mm, "
                f"past the pre-crack tip at x = {crack.end[0] * 1e3:g} mm: use a smaller dx, or model='pd' "
                "(--model pd)")


def _model(model: str, lattice: Lattice, interface_x: float, cracks) -> dict:
    """The problem's ``model`` table: pure PD, adaptive (PD that follows the tips, default
    options), or coupled with PD at x >= ``interface_x`` (m)."""
    require_choice("model", model, MODELS)
    if model in ("pd", "adaptive"):
        return {"kind": model}
    _require_tips_in_pd(lattice, interface_x, cracks)
    return {"kind": "coupled", "pd_region": {"rectangle": [interface_x, 0.0, lattice.length, lattice.height]}}


def _material_spec(material: Material, name: str, s_c) -> dict:
    """The problem's ``material`` table: the preset ``name`` with the fields that differ from it, or all fields."""
    fields = {k: float(getattr(material, k)) for k in MATERIAL_FIELDS}
    if name in PRESETS:
        base = PRESETS[name]()
        spec = {"preset": name, **{k: v for k, v in fields.items() if v != float(getattr(base, k))}}
    else:
        spec = fields
    return spec if s_c is None else {**spec, "s_c": float(s_c)}


def _time(dt, t_end, dump_interval, scheme, allow_unstable) -> dict:
    return dict(dt=float(dt), t_end=float(t_end), dump_interval=float(dump_interval), scheme=scheme,
                allow_unstable=bool(allow_unstable))


def _material(default: str, material, G_c) -> tuple[Material, str]:
    """A case's material and its name: ``material`` (a name of :data:`~jaxpd.materials.PRESETS`,
    a :class:`~jaxpd.materials.Material` or a dict of its fields; None: the preset ``default``),
    with ``G_c`` (J/m²) if given."""
    if material is None:
        material = default
    if isinstance(material, str):
        require_choice("material", material, tuple(PRESETS))
        name, material = material, PRESETS[material]()
    else:
        name = "custom"
        material = material if isinstance(material, Material) else Material(**material)
    return (material if G_c is None else material.replace(G_c=float(G_c))), name


def _references(case: str, material: Material, options: dict) -> dict:
    """:func:`~jaxpd.cases.references.references` of ``case``: published numbers only at the paper's
    material, load and fracture parameters (the case's defaults)."""
    paper = (options["material"] is None and options["G_c"] is None and options["s_c"] is None
             and options["load"] == PAPER_LOADS[case])
    return references(case, material, paper_configuration=paper)


def require_load(load, dtype, unit: str = "Pa") -> None:
    """A case's ``load`` is one finite number (``unit``) that the run's ``dtype`` holds."""
    require(np.ndim(load) == 0, f"load must be one number ({unit}), got {load!r}")
    require_finite("load", load, unit)
    require_choice("dtype", dtype, ("float32", "float64"))
    require_in_dtype("load", float(load), dtype, unit)


def _plate(default_material, name, options, *, case, dx, horizon, load, t_end, dt, dump_interval, dtype, model,
           partial_volume, allow_unstable, scheme, G_c, s_c, material, notch_length=50e-3):
    """The Ha–Bobaru plate: 100 × 40 × 1 mm, notch (0, 20)–(50, 20) mm, traction on top and bottom,
    and no bond with an end within δ of those edges breaks (the no-fail zone of REFERENCE §2: the
    traction acts on the outermost node row, which would tear off first without it).

    ``options``: the public case function's own keyword arguments (for its references)."""
    require_case(case, tuple(HORIZONS))
    check_times(dt, t_end, dump_interval)
    require_load(load, dtype)
    material, material_name = _material(default_material, material, G_c)
    horizon = HORIZONS[case] if horizon is None else horizon
    require_positive("horizon", horizon, "m")
    dx = horizon / 4 if dx is None else dx
    lattice = _lattice(100e-3, 40e-3, dx, horizon, material.thickness)
    dx, horizon = lattice.dx, float(horizon)
    notch = Segment((0.0, 20e-3), (notch_length, 20e-3))
    require_choice("scheme", scheme, ("explicit", "implicit"))
    problem = Problem.from_dict(dict(
        name=name,
        body=[{"add": {"rectangle": [0.0, 0.0, lattice.length, lattice.height]}}],
        material=_material_spec(material, material_name, s_c),
        discretisation=dict(dx=dx, horizon=horizon, partial_volume=partial_volume),
        time=_time(dt, t_end, dump_interval, scheme, allow_unstable),
        cracks=[{"points": [list(notch.start), list(notch.end)]}],
        sets={"top": {"edge": "top"}, "bottom": {"edge": "bottom"},
              "grips": {"near_edges": {"sides": ["bottom", "top"], "distance": horizon}}},
        loads=[{"kind": "traction", "set": side, "value": float(load)} for side in ("top", "bottom")],
        no_fail=["grips"],
        model=dict(_model(model, lattice, PLATE_INTERFACE_X, (notch,)), dtype=str(dtype)),
        references=_references(name, material, options),
    ))
    config = dict(paper_case=case, material=material_name, load_pa=load, partial_volume=partial_volume,
                  G_c_j_m2=float(material.G_c), s_c=s_c, notch=[list(notch.start), list(notch.end)])
    return discretise(problem, config=config)


def branching(case: int = 1, *, dx=None, horizon=None, load=12e6, t_end=46e-6, dt=25e-9, dump_interval=2e-6,
              dtype="float32", model="pd", partial_volume="full", allow_unstable=False,
              scheme="explicit", G_c=None, s_c=None, material=None) -> Simulation:
    """Duran 50 branching plate (paper §6.1.1): 12 MPa step traction, 46 µs, Δt = 25 ns; bonds
    within δ of the loaded top and bottom edges never break (no-fail zone).

    ``case`` 1/2/3 gives δ = 4/2/1 mm with Δx = δ/4; ``dx`` and ``horizon`` (m) override them.
    ``load`` (Pa), ``t_end``, ``dt``, ``dump_interval`` (s); ``material``: a preset name
    (``"duran50"``, ``"soda_lime"``, ``"maraging_steel"``) or a Material instead of Duran 50;
    ``G_c`` (J/m²) overrides the material's, ``s_c`` the critical stretch derived from it.
    """
    return _plate("duran50", "branching", dict(locals()), case=case, dx=dx, horizon=horizon, load=load, t_end=t_end, dt=dt,
                  dump_interval=dump_interval, dtype=dtype, model=model, partial_volume=partial_volume,
                  allow_unstable=allow_unstable, scheme=scheme, G_c=G_c, s_c=s_c, material=material)


def crack_speed(case: int = 1, *, dx=None, horizon=None, load=14e6, t_end=40e-6, dt=25e-9, dump_interval=2e-6,
                dtype="float32", model="pd", partial_volume="full", allow_unstable=False,
                scheme="explicit", G_c=None, s_c=None, material=None) -> Simulation:
    """Soda-lime crack-speed plate (paper §6.1.2): 14 MPa step traction, 40 µs, dumps every 2 µs.

    Options as :func:`branching`.
    """
    return _plate("soda_lime", "crack_speed", dict(locals()), case=case, dx=dx, horizon=horizon, load=load, t_end=t_end, dt=dt,
                  dump_interval=dump_interval, dtype=dtype, model=model, partial_volume=partial_volume,
                  allow_unstable=allow_unstable, scheme=scheme, G_c=G_c, s_c=s_c, material=material)


def _require_impact_speed(load, material: Material) -> None:
    """The impact velocity ``load`` (m/s) must be finite and below the bar wave speed sqrt(E/ρ):
    a dof that moves faster is the runs' instability test, failed from the first step."""
    require_finite("load", load, "m/s")
    bar = float(np.sqrt(material.E / material.rho))
    require(abs(float(load)) < bar, f"load (the impact velocity) must be below the bar wave speed sqrt(E/rho) = "
            f"{bar:.0f} m/s in magnitude, got {load} m/s (a traction in Pa?)")


def kalthoff_winkler(case: int = 1, *, dx=0.5e-3, horizon=2e-3, load=16.5, t_end=80e-6, dt=50e-9,
                     dump_interval=2.5e-6, dtype="float32", model="coupled", partial_volume="full",
                     allow_unstable=False, scheme="explicit", G_c=None, s_c=None, material=None) -> Simulation:
    """Kalthoff–Winkler impact test (paper §6.2; REFERENCE.md §3): the full 100 × 200 mm specimen.

    Maraging steel, two 50 mm notches from the left edge at y = 75 and 125 mm; the first node
    column between the notches moves at ``load`` = V0 (m/s) along +x from t = 0 (u_y free); no
    no-fail zone.
    δ = 2 mm, Δx = 0.5 mm, Δt = 50 ns, 80 µs, dumps every 2.5 µs; coupled: XFE nodes at x < 43 mm.
    ``case`` is accepted for a uniform interface and must be 1; ``material``, ``G_c``, ``s_c`` as
    :func:`branching`.
    """
    options = dict(locals())
    require_case(case, (1,))
    check_times(dt, t_end, dump_interval)
    material, material_name = _material("maraging_steel", material, G_c)
    _require_impact_speed(load, material)
    lattice = _lattice(100e-3, 200e-3, dx, horizon, material.thickness)
    dx, horizon = lattice.dx, float(horizon)
    notches = (Segment((0.0, 75e-3), (50e-3, 75e-3)), Segment((0.0, 125e-3), (50e-3, 125e-3)))
    require_choice("scheme", scheme, ("explicit", "implicit"))
    problem = Problem.from_dict(dict(
        name="kalthoff_winkler",
        body=[{"add": {"rectangle": [0.0, 0.0, lattice.length, lattice.height]}}],
        material=_material_spec(material, material_name, s_c),
        discretisation=dict(dx=dx, horizon=horizon, partial_volume=partial_volume),
        time=_time(dt, t_end, dump_interval, scheme, allow_unstable),
        cracks=[{"points": [list(n.start), list(n.end)]} for n in notches],
        # the first node column strictly between the notches
        sets={"impact": {"box": [0.0, 75e-3 + 1e-3 * dx, dx, 125e-3 - 1e-3 * dx]}},
        loads=[{"kind": "velocity", "set": "impact", "value": [float(load), "free"]}],
        model=dict(_model(model, lattice, KW_INTERFACE_X, notches), dtype=str(dtype)),
        references=_references("kalthoff_winkler", material, options),
    ))
    config = dict(paper_case=case, material=material_name, impact_velocity_m_s=load, partial_volume=partial_volume,
                  G_c_j_m2=float(material.G_c), s_c=s_c)
    return discretise(problem, config=config)
