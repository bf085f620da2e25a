"""The built-in specimens beyond the paper (jaxpd/cases/specimens.py): physics, not just a run."""

import jax
import numpy as np
import pytest

import jaxpd
from jaxpd import xfem
from jaxpd.observe import TIP_THRESHOLD


def _initiation(result, centre, radius):
    """(time s, [left, right] x of the first cracked nodes (m)) at the first dump with φ ≥ 0.35 on
    nodes within 3 Δx of the hole."""
    la = result.simulation.lattice
    x, y = la.coordinates()
    near = np.hypot(x - centre, y - centre) <= radius + 3 * la.dx
    for t, d in zip(result.times, result.damage):
        hot = (d >= TIP_THRESHOLD) & near
        if hot.any():
            return t, x[hot], y[hot]
    raise AssertionError("no crack started at the hole")


@pytest.fixture(scope="module")
def hole_pd():
    with jax.enable_x64(True):
        return jaxpd.run(jaxpd.hole_plate(dtype="float64"), progress=False, keep_fields=False)


def test_hole_plate_cracks_start_on_the_axis_across_the_load(hole_pd):
    sim = hole_pd.simulation
    c, r, dx = 40e-3, 10e-3, sim.lattice.dx
    t, xs, ys = _initiation(hole_pd, c, r)
    assert 5e-6 < t < 25e-6  # after the stress wave from the edges (20+ mm at c_L ≈ 5.4 mm/µs) reaches the hole
    assert np.all(np.abs(ys - c) <= dx)  # on the horizontal axis through the centre (the load is along y)
    left, right = xs[xs < c], xs[xs > c]
    assert len(left) and len(right)  # both sides at once
    assert np.all(np.abs(left - (c - r)) <= 2 * dx) and np.all(np.abs(right - (c + r)) <= 2 * dx)
    final = hole_pd.damage[-1]
    assert np.array_equal(final, final[::-1]) and np.array_equal(final, final[:, ::-1])  # mirror-symmetric (float64)
    assert (final >= TIP_THRESHOLD).sum() > 20  # the cracks grew


@pytest.mark.slow
def test_hole_plate_coupled_agrees_with_pure_pd(hole_pd, x64):
    coupled = jaxpd.run(jaxpd.hole_plate(dtype="float64", model="coupled"), progress=False, keep_fields=False)
    counts = coupled.simulation.model.counts()
    assert counts["n_xfe_nodes"] > counts["n_pd_nodes"] > 0  # a PD box inside an XFE plate
    t_pd, x_pd, _ = _initiation(hole_pd, 40e-3, 10e-3)
    t_c, x_c, _ = _initiation(coupled, 40e-3, 10e-3)
    dx = hole_pd.simulation.lattice.dx
    assert abs(t_c - t_pd) <= 1e-6
    for side in (np.less, np.greater):
        assert abs(x_c[side(x_c, 40e-3)].mean() - x_pd[side(x_pd, 40e-3)].mean()) <= 2 * dx


@pytest.mark.slow
def test_crack_face_pressure_branches_like_the_edge_loaded_plate():
    faces = jaxpd.run(jaxpd.crack_face_pressure(1), progress=False, keep_fields=False).summary
    edges = jaxpd.run(jaxpd.branching(1), progress=False, keep_fields=False).summary
    print("faces", faces["branch_x_m"], faces["tip_x_m"], "edges", edges["branch_x_m"], edges["tip_x_m"])
    assert faces["branch_x_m"] is not None and 55e-3 < faces["branch_x_m"] < edges["branch_x_m"] + 4e-3
    tips_y = sorted(faces["cracks"][0]["tip_y_m"])
    assert tips_y[0] < 20e-3 < tips_y[1] and abs((tips_y[0] - 20e-3) + (tips_y[1] - 20e-3)) <= 1e-3  # mirror pair
    assert max(faces["tip_x_m"]) < max(edges["tip_x_m"])  # the load at the faces decays as the crack opens


@pytest.mark.slow
@pytest.mark.parametrize("angle", [30.0, 45.0])
def test_inclined_crack_kinks_at_the_maximum_hoop_stress_angle(angle):
    """The initial kink over the first 3 mm of growth is within 12° of the MTS angle from K_I, K_II
    of the same geometry (static XFEM interaction integral)."""
    sim = jaxpd.inclined_crack(angle_deg=angle)
    la, crack = sim.lattice, sim.cracks[0]
    k_i, k_ii = xfem.plate_stress_intensity(la.length, la.height, la.dx, sim.model.material, crack)
    assert k_i > 0 and k_ii > 0  # mixed mode, opening
    predicted = angle + np.degrees(xfem.mts_kink_angle(k_i, k_ii))
    measured = jaxpd.run(sim, progress=False, keep_fields=False).cracks[0].angle_deg(3e-3)
    print(f"angle {angle}: K_II/K_I = {k_ii / k_i:.3f}, MTS direction {predicted:.1f}°, measured {measured:.1f}°")
    assert abs(measured - predicted) <= 12.0
    assert measured < angle - 10.0  # it turns towards the plane normal to the load
