"""Lumped masses, a longitudinal pulse and the critical time step of XFE meshes."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxpd.geometry import Lattice, Segment
from jaxpd.materials import duran50, longitudinal_speed
import equinox as eqx

from jaxpd import xfem
from jaxpd.solve import initial_state
from runs import advance
from jaxpd.xfem.model import build_xfem_model

DX = 1e-3


pytestmark = pytest.mark.usefixtures("x64")


def mesh(nx, ny, cracks=()):
    mat = duran50()
    lat = Lattice(nx=nx, ny=ny, dx=DX, thickness=float(mat.thickness))
    layout = xfem.classify(lat, np.ones((ny - 1, nx - 1), bool), cracks)
    enr = xfem.build_enrichment(layout, mat)
    return mat, lat, layout, enr, xfem.q4_stiffness(mat.E, mat.nu, DX, mat.thickness)


def row_crack(nx, ny, frac=0.5):
    """A crack across the plate inside element row ny // 2 - 1, at fraction ``frac`` of its height."""
    y = (ny // 2 - 1 + 0.5 + frac) * DX
    return [Segment((0.0, y), (nx * DX, y))]


def stiffness(k, enr):
    return lambda d: xfem.stiffness_action(d[0], d[1], k, enr)


def test_lumped_mass_halving_crack():
    mat, lat, layout, enr, _ = mesh(8, 6, row_crack(8, 6))
    m_e = float(mat.rho) * DX**2 * float(mat.thickness)
    m_u, m_a = (np.asarray(m) for m in xfem.lumped_mass(mat, DX, enr))
    assert m_u.sum() == pytest.approx(m_e * 7 * 5, rel=1e-12)  # the FE mesh spans node centres
    assert m_u[0, 0] == pytest.approx(m_e / 4) and m_u[0, 3] == pytest.approx(m_e / 2)  # corner, edge
    interior = np.asarray(enr.dof_node) % lat.nx
    inner = (interior > 0) & (interior < lat.nx - 1)
    assert np.allclose(m_a[inner], 2 * m_e / 2, rtol=1e-12)  # two cut elements, m_e/2 each
    assert np.allclose(m_a[~inner], m_e / 2, rtol=1e-12)
    active = np.ones(lat.shape, bool)
    active[:, -2:] = False
    m_u_c, m_a_c = xfem.lumped_mass(mat, DX, enr, row_active=jnp.asarray(active))
    assert np.all(np.asarray(m_u_c)[:, -2:] == 0) and np.array_equal(np.asarray(m_a_c), m_a)


def test_lumped_mass_off_centre_cut():
    mat, _, _, enr, _ = mesh(4, 4, row_crack(4, 4, frac=0.25))
    m_e = float(mat.rho) * DX**2 * float(mat.thickness)
    _, m_a = xfem.lumped_mass(mat, DX, enr)
    row = np.asarray(enr.dof_node) // 4  # node row 1 (below the crack, A_opp = 3/4) or 2 (A_opp = 1/4)
    per_element = np.where(row == 1, m_e * 3 / 4, m_e / 4)
    n_elements = np.where(np.asarray(enr.dof_node) % 4 % 3 == 0, 1, 2)
    assert np.allclose(np.asarray(m_a), per_element * n_elements, rtol=1e-12)


def test_longitudinal_pulse_speed():
    """u_y held at 0 (plane-wave conditions): a right-going Gaussian travels at c_L = sqrt(E/(ρ(1-ν²))).

    Runs through the shared central-difference scan (:func:`jaxpd.simulate`) with an XFEMModel.
    """
    mat = duran50()
    lat = Lattice(nx=400, ny=3, dx=DX, thickness=float(mat.thickness))
    hold_y = np.zeros((2,) + lat.shape, bool)
    hold_y[1] = True
    model, history = build_xfem_model(lat, mat, velocity_bc=(hold_y, np.zeros(hold_y.shape)), dtype=jnp.float64)
    x, _ = lat.coordinates()
    c = float(longitudinal_speed(mat))
    dt = 0.5 * DX / c
    width, x0 = 10 * DX, 100 * DX
    g = 1e-6 * np.exp(-(((x - x0) / width) ** 2))
    u0 = (jnp.asarray(np.stack([g, 0 * g])), jnp.zeros((model.enrichment.capacity, 2)))
    state = initial_state(model, history, u0)
    state = eqx.tree_at(lambda s: s.v, state, (jnp.asarray(np.stack([2 * c * (x - x0) / width**2 * g, 0 * g])),
                                                state.v[1]))  # u(x - c t)
    record = []
    for _ in range(900):
        state = advance(model, state, dt, 1)
        record.append(np.asarray(state.u[0][0, 1, [150, 300]]))
    record = np.asarray(record)

    def peak_time(sig):
        n = int(np.argmax(sig))
        y0, y1, y2 = sig[n - 1 : n + 2]
        return (n + 1 + 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2)) * dt

    speed = (x[0, 300] - x[0, 150]) / (peak_time(record[:, 1]) - peak_time(record[:, 0]))
    assert abs(speed / c - 1) < 0.01


def critical_ratio(cracks, n=20):
    mat, _, _, enr, k = mesh(n, n, cracks)
    m_u, m_a = xfem.lumped_mass(mat, DX, enr)
    key_u, key_a = jax.random.split(jax.random.PRNGKey(0))
    x0 = (jax.random.normal(key_u, (2, n, n)), jax.random.normal(key_a, (enr.capacity, 2)))
    dt = jax.jit(lambda x: xfem.critical_time_step(stiffness(k, enr), (m_u[None], m_a[:, None]), x, 2000))(x0)
    return float(dt) / (DX / float(longitudinal_speed(mat)))


def test_critical_step_uncut_and_cut_row():
    uncut = critical_ratio([])
    cut = critical_ratio(row_crack(20, 20))
    assert 0.98 < uncut < 1.02  # Δt = Δx / c_L for uniform lumped Q4 (free edges lower it by 0.3 %)
    assert 0.85 < cut < uncut


def test_power_iteration_matches_dense_eigenvalue():
    mat, _, _, enr, k = mesh(8, 8, row_crack(8, 8, frac=0.3))
    m_u, m_a = xfem.lumped_mass(mat, DX, enr)
    K = xfem.assemble_stiffness(k, enr).toarray()
    M = np.concatenate([np.tile(np.asarray(m_u).ravel(), 2), np.repeat(np.asarray(m_a), 2)])
    s = 1 / np.sqrt(M)
    lam = np.linalg.eigvalsh(s[:, None] * K * s[None, :]).max()
    key_u, key_a = jax.random.split(jax.random.PRNGKey(1))
    x0 = (jax.random.normal(key_u, (2, 8, 8)), jax.random.normal(key_a, (enr.capacity, 2)))
    est = jax.jit(lambda x: xfem.max_eigenvalue(stiffness(k, enr), (m_u[None], m_a[:, None]), x, 3000))(x0)
    assert float(est) == pytest.approx(lam, rel=1e-3)
