"""Cracked XFE bodies: separated strip, edge-cracked plate K_I, enrichment table capacity."""

import jax.numpy as jnp
import numpy as np
import pytest

from jaxpd.geometry import Lattice, Segment
from jaxpd.materials import Material
from jaxpd import xfem

E, NU, H = 1.0e9, 0.3, 1e-3


pytestmark = pytest.mark.usefixtures("x64")


def material():
    return Material(E=E, nu=NU, rho=1000.0, G_c=1.0, thickness=H)


def strip(nx=10, ny=6, dx=1e-3):
    """A strip cut across its whole width midway between node rows ny/2 - 1 and ny/2."""
    lat = Lattice(nx=nx, ny=ny, dx=dx, thickness=H)
    seg = Segment((0.0, ny * dx / 2), (nx * dx, ny * dx / 2))
    layout = xfem.classify(lat, np.ones((ny - 1, nx - 1), bool), [seg])
    return lat, layout, xfem.build_enrichment(layout, material()), xfem.q4_stiffness(E, NU, dx, H)


def test_separated_strip_carries_no_force():
    lat, layout, enr, k = strip()
    _, y = lat.coordinates()
    d = 1e-5
    u = np.zeros((2, *lat.shape))
    u[1][y > lat.height / 2] = d  # top half moved rigidly away from the bottom half
    a = np.zeros((enr.capacity, 2))
    a[:, 1] = d / 2  # the field that is exactly piecewise rigid
    fu, fa = xfem.enriched_force(jnp.asarray(u), jnp.asarray(a), enr)
    fu = fu + xfem.standard_force(jnp.asarray(u), k, enr.standard_mask)
    scale = E * H * d
    assert np.abs(np.asarray(fu)).max() < 1e-12 * scale and np.abs(np.asarray(fa)).max() < 1e-12 * scale
    assert layout.n_rows == 2 * lat.nx  # two node rows, one Heaviside row each


def test_strip_opens_under_tension():
    lat, layout, enr, k = strip()
    d = 1e-5
    fixed = np.zeros((2, *lat.shape), bool)
    fixed[:, [0, -1], :] = True
    values = np.zeros((2, *lat.shape))
    values[1, -1, :] = d
    sol = xfem.solve_static(k, enr, fixed, values, np.zeros_like(values))
    s = np.linspace(0.1, 0.9, 9) * lat.length
    cod = xfem.crack_opening(layout, sol.u, sol.a, 0, s)
    assert np.allclose(cod[:, 1], d, rtol=1e-10) and np.allclose(cod[:, 0], 0, atol=1e-10 * d)
    assert np.abs(sol.a).max() > 0.4 * d
    assert np.abs(sol.reaction).max() < 1e-10 * E * H * d  # nothing is transmitted across the crack


def tada(aw):
    return 1.12 - 0.231 * aw + 10.55 * aw**2 - 21.72 * aw**3 + 30.39 * aw**4


def edge_crack_ki(n_el: int, aw: float, sigma=1e6) -> float:
    """Single-edge-cracked plate, W = 1, height (2 n_el + 1) dx > 2 W, uniform end tension, plane stress."""
    width = 1.0
    dx = width / n_el
    nx, ny = n_el + 1, 2 * n_el + 2
    lat = Lattice(nx=nx, ny=ny, dx=dx, thickness=H)
    _, y = lat.coordinates()
    y_mid = 0.5 * (y[0, 0] + y[-1, 0])  # midway between two node rows
    a = aw * width
    seg = Segment((0.0, y_mid), (dx / 2 + a, y_mid))  # from the plate edge; the mesh starts at dx/2
    layout = xfem.classify(lat, np.ones((ny - 1, nx - 1), bool), [seg], tip_enrichment=True)
    enr = xfem.build_enrichment(layout, material())
    k = xfem.q4_stiffness(E, NU, dx, H)
    edge = np.full(nx, sigma * dx * H)
    edge[[0, -1]] /= 2
    loads = np.zeros((2, ny, nx))
    loads[1, -1], loads[1, 0] = edge, -edge
    fixed = np.zeros((2, ny, nx), bool)
    fixed[:, 0, -1] = True  # rigid-body modes only: the load is self-equilibrated
    fixed[0, -1, -1] = True
    sol = xfem.solve_static(k, enr, fixed, np.zeros((2, ny, nx)), loads)
    assert np.abs(sol.reaction[fixed]).max() < 1e-8 * sigma * dx * H
    cod = xfem.crack_opening(layout, sol.u, sol.a, 0, np.linspace(0.2, 0.95, 4) * a)
    assert np.all(cod[:, 1] > 0) and np.all(np.diff(cod[:, 1]) < 0)  # open, closing towards the tip
    k_i, k_ii = xfem.stress_intensity(layout, material(), sol.u, sol.a, radius=0.5 * a)
    assert abs(k_ii) < 1e-6 * abs(k_i)
    return k_i / (sigma * np.sqrt(np.pi * a) * tada(aw))


@pytest.mark.parametrize("aw", [0.3, pytest.param(0.5, marks=pytest.mark.slow)])
def test_edge_crack_stress_intensity_converges(aw):
    errors = [abs(edge_crack_ki(n, aw) - 1) for n in (25, 45, 85)]
    assert errors[-1] < 0.05
    assert errors[0] > errors[1] > errors[2]


def test_overflow_flag():
    lat, layout, enr, _ = strip()
    assert not bool(enr.overflow)
    small = xfem.build_enrichment(layout, material(), capacity=layout.n_rows - 3)
    assert bool(small.overflow) and small.capacity == layout.n_rows - 3
    assert bool(xfem.build_enrichment(layout, material(), element_capacity=2).overflow)


def test_tip_inside_region_needs_tip_enrichment():
    lat = Lattice(nx=10, ny=6, dx=1e-3, thickness=H)
    with pytest.raises(ValueError, match="tip_enrichment"):
        xfem.classify(lat, np.ones((5, 9), bool), [Segment((0.0, 3e-3), (4.2e-3, 3e-3))])


def test_crack_through_a_node_is_rejected():
    lat = Lattice(nx=10, ny=6, dx=1e-3, thickness=H)
    with pytest.raises(ValueError, match="node"):
        xfem.classify(lat, np.ones((5, 9), bool), [Segment((0.0, 2.5e-3), (10e-3, 2.5e-3))])
