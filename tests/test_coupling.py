"""The XFEM/PD coupled model (paper §4; REFERENCE.md §0, §6)."""

import equinox as eqx
import jax.numpy as jnp
import numpy as np
import pytest

from runs import advance, case_run, energy_drift

import jaxpd
from jaxpd.coupling import build_coupled_model
from jaxpd.model import REGIONS
from jaxpd.observe import mirror_asymmetry

DX = 1e-3


def _strip(nx, ny, interface_x, **kw):
    mat = jaxpd.duran50()
    lattice = jaxpd.Lattice(nx=nx, ny=ny, dx=DX, thickness=1e-3)
    model, history = build_coupled_model(lattice, mat, 4 * DX, interface_x, dtype=jnp.float64, **kw)
    return mat, lattice, model, history


@pytest.mark.parametrize("case, pd_nodes, xfe_nodes, cut", [(1, 2160, 1840, 47),
                                                             pytest.param(2, 8640, 7360, 93, marks=pytest.mark.slow),
                                                             pytest.param(3, 34560, 29440, 185, marks=pytest.mark.slow)])
def test_node_counts_match_paper_table3(case, pd_nodes, xfe_nodes, cut):
    sim = jaxpd.branching(case, model="coupled", t_end=1e-7)
    model = sim.model
    assert (model.counts()["n_pd_nodes"], model.counts()["n_xfe_nodes"]) == (pd_nodes, xfe_nodes)
    n_cut = model.counts()["n_cut_elements"]
    assert abs(n_cut - cut) <= 1  # REFERENCE F2: the layout gives one fewer
    assert model.enrichment.capacity == 2 * (n_cut + 1)  # 2 rows per cut-element column + 2
    assert not bool(model.enrichment.overflow)
    region = model.region()
    m, n_xfe = 4, xfe_nodes // sim.lattice.ny  # XFE nodes at x < 46 mm: whole columns
    assert np.all(region[:, : n_xfe - 1] == REGIONS["xfe"])
    assert np.all(region[:, n_xfe - 1] == REGIONS["coupling_xfe"])
    assert np.all(region[:, n_xfe : n_xfe + m] == REGIONS["coupling_pd"])
    assert np.all(region[:, n_xfe + m :] == REGIONS["pd"])
    assert model.pd_box == (0, sim.lattice.ny, n_xfe - m, sim.lattice.nx)  # the PD window: PD nodes + δ
    assert model.xfe_box == (0, sim.lattice.ny, 0, n_xfe + 1)


@pytest.mark.slow
def test_kalthoff_winkler_counts():
    model = jaxpd.kalthoff_winkler(t_end=1e-7).model
    counts = model.counts()
    assert (counts["n_pd_nodes"], counts["n_xfe_nodes"], counts["n_cut_elements"]) == (45600, 34400, 172)


def test_crack_tip_in_xfe_region_is_refused():
    lattice = jaxpd.Lattice(nx=60, ny=20, dx=DX, thickness=1e-3)
    with pytest.raises(ValueError, match="lies inside the XFE region"):
        build_coupled_model(lattice, jaxpd.duran50(), 4 * DX, 40e-3, cracks=(jaxpd.Segment((0, 10e-3), (20e-3, 10e-3)),))


def test_coupled_energy_is_kept_without_breaking(x64):
    """A Gaussian bump on the PD/XFE interface of a free plate (bonds unbreakable), 1000 steps:
    the total energy, with the coupled model's strain-only elastic energy (each bond's and
    element's energy split between its ends), stays within 0.5 % of its start while the energy
    moves between strain and motion. The coupling is not symmetric, so it is not exactly kept
    (it swings by about 3.6e-3, over 2000 steps too; pure PD and pure XFEM on the same plate and
    2000 steps by 4e-4)."""
    dx, dt = 1e-3, 25e-9
    lattice = jaxpd.Lattice(nx=60, ny=40, dx=dx, thickness=1e-3)
    model, history = build_coupled_model(lattice, jaxpd.duran50(), 3 * dx, 30e-3, s_c=1.0, dtype=jnp.float64,
                                         power_iterations=100)
    x, y = lattice.coordinates()
    bump = 1e-6 * np.exp(-(((x - 30e-3) ** 2 + (y - 20e-3) ** 2) / (5e-3) ** 2))
    state = jaxpd.initial_state(model, history, model.grid_dofs(jnp.asarray(np.stack([bump, 0.5 * bump]))))
    drift, moved, _ = energy_drift(model, state, lambda s: advance(model, s, dt, 100), 10)
    assert moved > 0.3
    assert drift < 5e-3


@pytest.mark.slow
@pytest.mark.parametrize("strain", [(1e-3, 0.0, 0.0), (0.0, 1e-3, 0.0), (2e-4, -5e-4, 7e-4)])
def test_uniform_strain_gives_no_ghost_forces(strain, x64):
    """A linear field exx x + eyy y + gxy y: zero force on every node more than δ from the plate edges."""
    mat, lattice, model, history = _strip(60, 24, 30e-3)
    exx, eyy, gxy = strain
    x, y = lattice.coordinates()
    u = np.stack([exx * x + gxy * y, eyy * y])
    dofs = model.grid_dofs(jnp.asarray(u))
    forces, _ = model.internal_force(dofs, history)
    f = np.asarray(model.grid_displacement(forces))
    inner = lattice.box(4 * DX + 1e-9, lattice.length - 4 * DX - 1e-9, 4 * DX + 1e-9, lattice.height - 4 * DX - 1e-9)
    scale = float(jnp.max(model.pd.bonds.stiffness)) * max(map(abs, strain)) * 48  # sum of bond forces (N)
    assert np.max(np.abs(f[:, inner])) < 1e-12 * scale
    assert np.max(np.abs(f)) > 1e-3 * scale  # the edges do carry forces: the check is live


@pytest.mark.slow
def test_pulse_crosses_from_xfe_into_pd_with_small_reflection(x64):
    """Right-going Gaussian (half-width 10Δx), u_y held at 0: reflected amplitude < 3 %, energy < 5e-4.

    The strip has free top and bottom edges, whose PD surface softening adds to the reflection
    near them; 48 rows keep the whole-strip figure (3.3e-4) within the bound, the centre rows
    reflect 1.2e-4 of the energy, as on a periodic strip (REFERENCE.md §6).
    """
    nx, ny, interface = 300, 48, 150e-3
    shape = (2, ny, nx)
    hold_y = np.zeros(shape, bool)
    hold_y[1] = True
    mat, lattice, model, history = _strip(nx, ny, interface, velocity_bc=(hold_y, np.zeros(shape)))
    x, _ = lattice.coordinates()
    c = float(jaxpd.longitudinal_speed(mat))
    width, x0 = 10 * DX, 75e-3
    g = 1e-6 * np.exp(-(((x - x0) / width) ** 2))
    u0 = np.stack([g, 0 * g])
    v0 = np.stack([2 * c * (x - x0) / width**2 * g, 0 * g])
    state = jaxpd.initial_state(model, history, model.grid_dofs(jnp.asarray(u0)))
    state = eqx.tree_at(lambda s: s.v, state, model.grid_dofs(jnp.asarray(v0, state.u[0].dtype)))
    dt = 25e-9
    mass = np.asarray(model.grid_displacement(model.mass))

    def kinetic(s, where):
        v = np.asarray(model.grid_displacement(s.v))
        return 0.5 * float(np.sum((mass * v**2)[:, where]))

    xfe = x < interface - 20 * DX  # away from the interface
    e_incident = 2 * kinetic(state, xfe)  # a travelling wave carries equal kinetic and strain energy
    amp_incident = np.max(np.abs(u0[0, ny // 2]))
    n = int(round((interface - x0 + 45 * DX) / (c * dt)))  # the pulse is well past the interface
    state = advance(model, state, dt, n)
    u = np.asarray(model.grid_displacement(state.u))[0, ny // 2]
    amp_reflected = np.max(np.abs(u[xfe[0]]))
    e_reflected = 2 * kinetic(state, xfe)
    assert amp_reflected / amp_incident < 0.03
    assert e_reflected / e_incident < 5e-4
    transmitted = np.max(np.abs(u[x[0] > interface + 10 * DX]))
    assert transmitted > 0.9 * amp_incident  # the pulse did go through


def _branch_checks(summary, tips_range):
    assert 64e-3 <= summary["branch_x_m"] <= 76e-3
    assert len(summary["tip_x_m"]) == 2
    assert all(tips_range[0] <= t <= tips_range[1] for t in summary["tip_x_m"])


@pytest.mark.parametrize("case", [1, 2, pytest.param(3, marks=pytest.mark.slow)])
@pytest.mark.slow
def test_branching_coupled_matches_paper_and_pure_pd(case):
    coupled = case_run("branching", case, "coupled", "float64")
    pd = case_run("branching", case, "pd", "float64")
    s, p = coupled.summary, pd.summary
    _branch_checks(s, (90e-3, 98e-3))
    dx = coupled.simulation.config["dx_m"]
    assert abs(s["branch_x_m"] - p["branch_x_m"]) <= max(2 * dx, 2e-3)
    for a, b in zip(sorted(s["tip_x_m"]), sorted(p["tip_x_m"])):
        assert abs(a - b) <= max(3 * dx, 3e-3)
    assert mirror_asymmetry(coupled.damage[-1]) == 0.0
    assert s["scheme"] == "explicit" and s["n_xfe_nodes"] > 0


@pytest.mark.slow
@pytest.mark.parametrize("case", [2, 3])
def test_branching_coupled_float32_is_mirror_symmetric_and_near_float64(case):
    """float32 coupled branching: the XFE stencil's mirror-symmetric sums keep the two branches a
    mirror pair (they drifted 11 / 14.5 mm apart before), final tips within 1Δx of float64."""
    single = case_run("branching", case, "coupled", "float32")
    double = case_run("branching", case, "coupled", "float64")
    assert mirror_asymmetry(single.damage[-1]) == 0.0
    dx = single.simulation.config["dx_m"]
    for a, b in zip(sorted(single.summary["tip_x_m"]), sorted(double.summary["tip_x_m"])):
        assert abs(a - b) <= 1.01 * dx


@pytest.mark.parametrize("case", [1, 2, pytest.param(3, marks=pytest.mark.slow)])
@pytest.mark.slow
def test_soda_lime_coupled_speed(case):
    s = case_run("crack_speed", case, "coupled").summary
    speeds = np.array([v for v in s["cracks"][0]["speeds_m_s"] if v is not None])
    assert np.all(speeds < jaxpd.rayleigh_speed(jaxpd.soda_lime()))
    if case >= 2:
        assert 1450 <= s["max_speed_m_s"] <= 2000
        assert abs(s["branch_x_m"] - 68e-3) <= 5e-3


@pytest.mark.slow
def test_kalthoff_winkler_coupled():
    result = case_run("kalthoff_winkler", 1, "coupled", "float64")
    s = result.summary
    c_r = jaxpd.rayleigh_speed(jaxpd.maraging_steel())
    for start, angle in zip(s["initiation_time_s"], s["crack_angle_deg"]):
        assert 17.5e-6 <= start <= 27.5e-6
        assert 60.0 <= angle <= 75.0
    assert abs(s["crack_angle_deg"][0] - s["crack_angle_deg"][1]) <= 5.0
    lower, upper = (np.asarray(c["tips_m"][-1][0]) for c in s["cracks"])
    assert mirror_asymmetry(result.damage[-1]) == 0.0  # mirror images about y = 100 mm (float64)
    np.testing.assert_allclose(lower, [upper[0], 200e-3 - upper[1]], rtol=0, atol=1e-12)
    assert lower[1] < 75e-3 < 125e-3 < upper[1]  # each crack runs away from the impacted strip
    for crack in s["cracks"]:
        speeds = np.array([v for v in crack["speeds_m_s"] if v is not None])
        assert 0 < speeds.max() < c_r


@pytest.mark.slow
def test_explicit_and_implicit_schemes_agree_on_coupled_case1():
    explicit = case_run("branching", 1, "coupled").summary
    sim = jaxpd.branching(1, model="coupled", scheme="implicit")
    implicit = jaxpd.run(sim, progress=False).summary
    assert implicit["scheme"] == "implicit"
    assert abs(implicit["branch_x_m"] - explicit["branch_x_m"]) <= 2 * 1e-3
    assert implicit["krylov_iterations_max"] < 100  # every solve converged
