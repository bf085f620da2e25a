"""Patch tests on meshes with cut (and tip) elements, float64."""

import jax.numpy as jnp
import numpy as np
import pytest

from jaxpd.geometry import Lattice, Segment
from jaxpd.materials import Material
from jaxpd import xfem

E, NU, H, DX = 70e9, 0.25, 1e-3, 1e-3
N = 14


pytestmark = pytest.mark.usefixtures("x64")


def setup(segment, tip):
    lat = Lattice(nx=N, ny=N, dx=DX, thickness=H)
    mat = Material(E=E, nu=NU, rho=1000.0, G_c=1.0, thickness=H)
    layout = xfem.classify(lat, np.ones((N - 1, N - 1), bool), [segment], tip_enrichment=tip)
    return lat, layout, xfem.build_enrichment(layout, mat), xfem.q4_stiffness(E, NU, DX, H)


THROUGH = Segment((0.0, 2.5e-3), (N * DX, 9.5e-3))  # slanted, across the whole mesh
INNER = Segment((0.0, 3.5e-3), (8.8e-3, 7.9e-3))  # tip inside the mesh


def linear_field(lat, grad):
    x, y = lat.coordinates()
    return np.stack([grad[0, 0] * x + grad[0, 1] * y + 1e-6, grad[1, 0] * x + grad[1, 1] * y - 2e-6])


@pytest.mark.parametrize("segment, tip", [(THROUGH, False), (INNER, True)])
def test_linear_field_gives_no_interior_standard_force(segment, tip):
    lat, _, enr, k = setup(segment, tip)
    u = jnp.asarray(linear_field(lat, np.array([[1.0, 0.4], [-0.7, 0.5]]) * 1e-4))
    a = jnp.zeros((enr.capacity, 2))
    fu, _ = xfem.enriched_force(u, a, enr)
    f = np.asarray(fu + xfem.standard_force(u, k, enr.standard_mask))
    scale = E * H * 1e-4 * DX  # typical element force for a strain of 1e-4
    assert np.abs(f[:, 1:-1, 1:-1]).max() < 1e-10 * scale
    assert np.abs(f).max() > 0.1 * scale  # boundary nodes do carry force


@pytest.mark.parametrize("segment, tip", [(THROUGH, False), (INNER, True)])
def test_static_solve_reproduces_crack_compatible_linear_field(segment, tip):
    """Uniaxial stress along the crack leaves its faces traction-free: the linear field is exact."""
    lat, layout, enr, k = setup(segment, tip)
    t = np.subtract(segment.end, segment.start)
    t = t / np.linalg.norm(t)
    sigma = 1e6 * np.outer(t, t)
    eps_v = np.linalg.solve(np.asarray(xfem.constitutive_matrix(E, NU, xp=np)), [sigma[0, 0], sigma[1, 1], sigma[0, 1]])
    grad = np.array([[eps_v[0], eps_v[2] / 2], [eps_v[2] / 2, eps_v[1]]])
    exact = linear_field(lat, grad)
    fixed = np.zeros((2, N, N), bool)
    fixed[:, [0, -1], :] = True
    fixed[:, :, [0, -1]] = True
    boundary = fixed[0].ravel()
    rows_on_boundary = boundary[np.minimum(np.asarray(enr.dof_node), N * N - 1)]
    sol = xfem.solve_static(k, enr, fixed, exact, np.zeros((2, N, N)), fixed_rows=rows_on_boundary)
    assert np.abs(sol.u - exact).max() < 1e-10 * np.abs(exact).max()
    assert np.abs(sol.a).max() < 1e-10 * np.abs(exact).max()
    assert layout.n_rows > 0 and (len(layout.tips) == 1) == tip
