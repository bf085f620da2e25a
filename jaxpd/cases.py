"""The paper's examples as built-in cases, shared by the CLI, tests, scripts and notebooks."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from jaxpd.checks import require, require_choice
from jaxpd.coupling import build_coupled_model
from jaxpd.geometry import Lattice, Segment
from jaxpd.materials import PRESETS, Material, duran50, maraging_steel, soda_lime
from jaxpd.model import build_model, traction_load
from jaxpd.simulation import Simulation, make_simulation

#: Paper cases of the branching plate: case -> horizon δ (m); Δx = δ / 4.
HORIZONS = {1: 4e-3, 2: 2e-3, 3: 1e-3}
MODELS = ("pd", "coupled")
#: XFE/PD interface of the glass plates (m): XFE nodes at x < 46 mm (REFERENCE.md §0, Table 3).
PLATE_INTERFACE_X = 46e-3


def _build(model, lattice, material, horizon, interface_x, dtype, **kwargs):
    """A pure-PD or a coupled model of ``lattice`` (see :func:`build_model`, :func:`build_coupled_model`)."""
    require_choice("model", model, MODELS)
    if model == "pd":
        return build_model(lattice, material, horizon, dtype=jnp.dtype(dtype), **kwargs)
    return build_coupled_model(lattice, material, horizon, interface_x, dtype=jnp.dtype(dtype), **kwargs)


def _material(default: Material, material, G_c) -> Material:
    """A case's material: ``material`` (a name of :data:`~jaxpd.materials.PRESETS` or a
    :class:`~jaxpd.materials.Material`; None: ``default``), with ``G_c`` (J/m²) if given."""
    if material is None:
        material = default
    elif not isinstance(material, Material):
        require_choice("material", material, tuple(PRESETS))
        material = PRESETS[material]()
    return material if G_c is None else material.replace(G_c=float(G_c))


def _plate(default_material, name, *, case, dx, horizon, load, t_end, dt, dump_interval, dtype, model,
           partial_volume, allow_unstable, scheme, G_c, s_c, material, notch_length=50e-3):
    """The Ha–Bobaru plate: 100 × 40 × 1 mm, notch (0, 20)–(50, 20) mm, traction on top and bottom."""
    require_choice("case", case, tuple(HORIZONS))
    material = _material(default_material, material, G_c)
    horizon = HORIZONS[case] if horizon is None else float(horizon)
    dx = horizon / 4 if dx is None else float(dx)
    require(dx > 0, f"dx must be > 0 m, got {dx}")
    require(horizon >= dx, f"horizon must be >= dx = {dx} m, got {horizon}")
    lattice = Lattice.rectangle(100e-3, 40e-3, dx, float(material.thickness))
    notch = Segment((0.0, 20e-3), (notch_length, 20e-3))
    load_field = traction_load(lattice, "top", load) + traction_load(lattice, "bottom", load)
    built, history = _build(
        model, lattice, material, horizon, PLATE_INTERFACE_X, dtype, cracks=(notch,),
        no_fail=lattice.near_edges(horizon, ("bottom", "top")), load=load_field, partial_volume=partial_volume, s_c=s_c,
    )
    config = dict(case=name, paper_case=case, model=model, material=material.name, dx_m=dx, horizon_m=horizon,
                  load_pa=load, partial_volume=partial_volume, G_c_j_m2=float(material.G_c), s_c=s_c,
                  notch=[list(notch.start), list(notch.end)],
                  plate_m=[lattice.length, lattice.height], thickness_m=lattice.thickness)
    return make_simulation(name, built, history, dt=dt, t_end=t_end, dump_interval=dump_interval,
                           cracks=(notch,), config=config, allow_unstable=allow_unstable, scheme=scheme)


def branching(case: int = 1, *, dx=None, horizon=None, load=12e6, t_end=46e-6, dt=25e-9, dump_interval=2e-6,
              dtype="float32", model="pd", partial_volume="full", allow_unstable=False,
              scheme="explicit", G_c=None, s_c=None, material=None) -> Simulation:
    """Duran 50 branching plate (paper §6.1.1): 12 MPa step traction, 46 µs, Δt = 25 ns.

    ``case`` 1/2/3 gives δ = 4/2/1 mm with Δx = δ/4; ``dx`` and ``horizon`` (m) override them.
    ``load`` (Pa), ``t_end``, ``dt``, ``dump_interval`` (s); ``material``: a preset name
    (``"duran50"``, ``"soda_lime"``, ``"maraging_steel"``) or a Material instead of Duran 50;
    ``G_c`` (J/m²) overrides the material's, ``s_c`` the critical stretch derived from it.
    """
    return _plate(duran50(), "branching", case=case, dx=dx, horizon=horizon, load=load, t_end=t_end, dt=dt,
                  dump_interval=dump_interval, dtype=dtype, model=model, partial_volume=partial_volume,
                  allow_unstable=allow_unstable, scheme=scheme, G_c=G_c, s_c=s_c, material=material)


def crack_speed(case: int = 1, *, dx=None, horizon=None, load=14e6, t_end=40e-6, dt=25e-9, dump_interval=2e-6,
                dtype="float32", model="pd", partial_volume="full", allow_unstable=False,
                scheme="explicit", G_c=None, s_c=None, material=None) -> Simulation:
    """Soda-lime crack-speed plate (paper §6.1.2): 14 MPa step traction, 40 µs, dumps every 2 µs.

    Options as :func:`branching`.
    """
    return _plate(soda_lime(), "crack_speed", case=case, dx=dx, horizon=horizon, load=load, t_end=t_end, dt=dt,
                  dump_interval=dump_interval, dtype=dtype, model=model, partial_volume=partial_volume,
                  allow_unstable=allow_unstable, scheme=scheme, G_c=G_c, s_c=s_c, material=material)


def kalthoff_winkler(case: int = 1, *, dx=0.5e-3, horizon=2e-3, load=16.5, t_end=80e-6, dt=50e-9,
                     dump_interval=2.5e-6, dtype="float32", model="coupled", partial_volume="full",
                     allow_unstable=False, scheme="explicit", G_c=None, s_c=None, material=None) -> Simulation:
    """Kalthoff–Winkler impact test (paper §6.2; REFERENCE.md §3): the full 100 × 200 mm specimen.

    Maraging steel, two 50 mm notches from the left edge at y = 75 and 125 mm; the first node
    column between the notches moves at ``load`` = V0 (m/s) along +x from t = 0 (u_y free).
    δ = 2 mm, Δx = 0.5 mm, Δt = 50 ns, 80 µs, dumps every 2.5 µs; coupled: XFE nodes at x < 43 mm.
    ``case`` is accepted for a uniform interface and must be 1; ``material``, ``G_c``, ``s_c`` as
    :func:`branching`.
    """
    require_choice("case", case, (1,))
    require(dx > 0, f"dx must be > 0 m, got {dx}")
    require(horizon >= dx, f"horizon must be >= dx = {dx} m, got {horizon}")
    material = _material(maraging_steel(), material, G_c)
    lattice = Lattice.rectangle(100e-3, 200e-3, dx, float(material.thickness))
    notches = (Segment((0.0, 75e-3), (50e-3, 75e-3)), Segment((0.0, 125e-3), (50e-3, 125e-3)))
    _, y = lattice.coordinates()
    mask = np.zeros((2,) + lattice.shape, bool)
    mask[0] = lattice.edge("left") & (y > 75e-3) & (y < 125e-3)
    built, history = _build(model, lattice, material, horizon, 43e-3, dtype, cracks=notches,
                            velocity_bc=(mask, np.where(mask, load, 0.0)), partial_volume=partial_volume, s_c=s_c)
    config = dict(case="kalthoff_winkler", paper_case=case, model=model, material=material.name, dx_m=dx,
                  horizon_m=horizon, impact_velocity_m_s=load, partial_volume=partial_volume,
                  G_c_j_m2=float(material.G_c), s_c=s_c,
                  notches=[[list(n.start), list(n.end)] for n in notches], plate_m=[lattice.length, lattice.height],
                  thickness_m=lattice.thickness)
    return make_simulation("kalthoff_winkler", built, history, dt=dt, t_end=t_end, dump_interval=dump_interval,
                           cracks=notches, config=config, allow_unstable=allow_unstable, scheme=scheme)


CASES = {"branching": branching, "crack_speed": crack_speed, "kalthoff_winkler": kalthoff_winkler}


def get_case(name: str, **options) -> Simulation:
    """Build the built-in case ``name`` (one of :data:`CASES`) with keyword ``options``."""
    require_choice("case name", name, tuple(CASES))
    return CASES[name](**options)
