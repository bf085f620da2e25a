"""The Ha & Bobaru branching plate and the soda-lime crack-speed plate, pure PD (REFERENCE.md §2)."""

import numpy as np
import pytest
from runs import case_run

import jaxpd
from jaxpd.observe import mirror_asymmetry

C_R_SODA_LIME = jaxpd.rayleigh_speed(jaxpd.soda_lime())  # ν = 1/3: 3058 m/s, the lower value


def _run(name, case, dtype="float32"):
    return case_run(name, case, "pd", dtype)


@pytest.mark.parametrize("case", [1, pytest.param(2, marks=pytest.mark.slow)])
def test_branching_plate_pd(case):
    result = _run("branching", case)
    s = result.summary
    assert 64e-3 <= s["branch_x_m"] <= 76e-3
    assert len(s["tip_x_m"]) == 2
    for tip in s["tip_x_m"]:
        assert 88e-3 <= tip <= 100e-3
    tips_y = sorted(s["cracks"][0]["tip_y_m"])
    assert tips_y[0] < 20e-3 < tips_y[1]  # one branch above, one below the notch line


def test_no_growth_before_first_wave_reaches_tip():
    sim = jaxpd.branching(1, t_end=12e-6, dump_interval=0.5e-6)
    result = jaxpd.run(sim, progress=False)
    early = result.times < 3.5e-6
    assert np.all(result.n_broken[early] == result.n_broken[0])
    assert result.n_broken[-1] > result.n_broken[0]  # the count is live: the crack starts by 12 µs


def test_loaded_rows_tear_off_without_the_no_fail_zone():
    """Why the glass cases (and the README's own-plate example) keep bonds within δ of the loaded
    edges unbreakable: the traction acts on the outermost row, which breaks away first without it."""
    lattice = jaxpd.Lattice.rectangle(length=0.1, height=0.04, dx=1e-3, thickness=1e-3)
    notch = jaxpd.Segment((0.0, 0.02), (0.05, 0.02))
    load = jaxpd.traction_load(lattice, "top", 12e6) + jaxpd.traction_load(lattice, "bottom", 12e6)
    edge_damage = {}
    for zone in (True, False):
        no_fail = lattice.near_edges(4e-3, ("bottom", "top")) if zone else None
        model, bonds = jaxpd.build_model(lattice, jaxpd.duran50(), horizon=4e-3, cracks=(notch,), load=load,
                                         no_fail=no_fail)
        sim = jaxpd.make_simulation("p", model, bonds, lattice=lattice, dt=25e-9, t_end=4e-6, dump_interval=1e-6,
                                    cracks=(notch,))
        damage = jaxpd.run(sim, progress=False, keep_fields=False).damage[-1]
        edge_damage[zone] = max(damage[0].max(), damage[-1].max())
    assert edge_damage[True] == 0.0
    assert edge_damage[False] > 0.35  # the loaded rows have torn off by 4 µs, before the notch grows


def test_branching_float64_is_mirror_symmetric_and_matches_float32():
    r64 = _run("branching", 1, "float64")
    r32 = _run("branching", 1)
    assert mirror_asymmetry(r64.damage[-1]) == 0.0
    assert abs(r64.summary["branch_x_m"] - r32.summary["branch_x_m"]) <= 2 * 1e-3


@pytest.mark.parametrize("case", [1, pytest.param(2, marks=pytest.mark.slow)])
def test_soda_lime_crack_speed(case):
    s = _run("crack_speed", case).summary
    speeds = np.array([v for v in s["cracks"][0]["speeds_m_s"] if v is not None])
    assert np.all(speeds < C_R_SODA_LIME)
    if case >= 2:  # case 1 is quantised in 500 m/s steps (REFERENCE §7): reported, not bounded
        assert 1450 <= s["max_speed_m_s"] <= 2000


@pytest.mark.slow
def test_branching_plate_pd_case3():
    s = _run("branching", 3).summary
    assert 64e-3 <= s["branch_x_m"] <= 76e-3
    assert all(88e-3 <= tip <= 100e-3 for tip in s["tip_x_m"])


@pytest.mark.slow
def test_soda_lime_crack_speed_case3():
    s = _run("crack_speed", 3).summary
    speeds = np.array([v for v in s["cracks"][0]["speeds_m_s"] if v is not None])
    assert 1450 <= s["max_speed_m_s"] <= 2000
    assert np.all(speeds < C_R_SODA_LIME)
