"""Q4 element, stencil force and enriched blocks against the assembled sparse stiffness."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxpd.geometry import Lattice, Segment
from jaxpd.materials import Material
from jaxpd import xfem

E, NU, H = 2.0e9, 0.3, 1e-3


pytestmark = pytest.mark.usefixtures("x64")


def material():
    return Material(E=E, nu=NU, rho=1000.0, G_c=1.0, thickness=H)


def test_q4_stiffness_closed_form_and_rigid_modes():
    k = np.asarray(xfem.q4_stiffness(E, NU, 1e-3, H))
    c = E * H / (1 - NU**2)
    assert k[0, 0] == pytest.approx(c * (0.5 - NU / 6), rel=1e-12)  # classical square-element entry
    assert np.allclose(k, k.T, rtol=0, atol=1e-12 * abs(k).max())
    eig = np.linalg.eigvalsh(k)
    assert np.sum(np.abs(eig) < 1e-10 * eig.max()) == 3


def test_plane_strain_matrix():
    d = np.asarray(xfem.constitutive_matrix(E, NU, plane_stress=False))
    lam, mu = E * NU / ((1 + NU) * (1 - 2 * NU)), E / (2 * (1 + NU))
    assert np.allclose(d, [[lam + 2 * mu, lam, 0], [lam, lam + 2 * mu, 0], [0, 0, mu]], rtol=1e-12)


def _cracked_layout(tip: bool):
    lat = Lattice(nx=9, ny=8, dx=1e-3, thickness=H)
    end = (5.3e-3, 5.7e-3) if tip else (9e-3, 6.6e-3)
    seg = Segment((0.0, 2.2e-3), end)
    return xfem.classify(lat, np.ones((7, 8), bool), [seg], tip_enrichment=tip)


@pytest.mark.parametrize("tip", [False, True])
def test_forces_match_sparse_assembly(tip):
    layout = _cracked_layout(tip)
    enr = xfem.build_enrichment(layout, material())
    assert (enr.tip.rows.shape[0] > 0) == tip and not bool(enr.overflow)
    k = xfem.q4_stiffness(E, NU, 1e-3, H)
    rng = np.random.default_rng(0)
    u = rng.normal(size=(2, 8, 9)) * 1e-6
    a = rng.normal(size=(enr.capacity, 2)) * 1e-6
    fu, fa = xfem.enriched_force(jnp.asarray(u), jnp.asarray(a), enr)
    fu = fu + xfem.standard_force(jnp.asarray(u), k, enr.standard_mask)
    K = xfem.assemble_stiffness(k, enr)
    ref = K @ np.concatenate([u.ravel(), a.ravel()])
    scale = np.abs(ref).max()
    assert np.allclose(np.asarray(fu).ravel(), ref[: u.size], atol=1e-12 * scale)
    assert np.allclose(np.asarray(fa).ravel(), ref[u.size :], atol=1e-12 * scale)
    assert abs(K - K.T).max() < 1e-12 * abs(K).max()


def test_row_mask_zeroes_standard_rows_only():
    layout = _cracked_layout(False)
    enr = xfem.build_enrichment(layout, material())
    k = xfem.q4_stiffness(E, NU, 1e-3, H)
    rng = np.random.default_rng(1)
    u = jnp.asarray(rng.normal(size=(2, 8, 9)))
    a = jnp.asarray(rng.normal(size=(enr.capacity, 2)))
    active = jnp.asarray(np.arange(9)[None, :].repeat(8, 0) < 7)  # last two columns are "PD" nodes
    fu, fa = xfem.enriched_force(u, a, enr, row_active=active)
    fu_all, fa_all = xfem.enriched_force(u, a, enr)
    fs = xfem.standard_force(u, k, enr.standard_mask, row_active=active)
    fs_all = xfem.standard_force(u, k, enr.standard_mask)
    assert np.all(np.asarray(fu)[:, :, 7:] == 0) and np.all(np.asarray(fs)[:, :, 7:] == 0)
    assert np.array_equal(np.asarray(fu)[:, :, :7], np.asarray(fu_all)[:, :, :7])
    assert np.array_equal(np.asarray(fs)[:, :, :7], np.asarray(fs_all)[:, :, :7])
    assert np.array_equal(np.asarray(fa), np.asarray(fa_all))  # enriched rows are kept
    f_tot, fa_tot = jax.jit(xfem.stiffness_action)(u, a, k, enr, active)
    assert np.allclose(np.asarray(f_tot), np.asarray(fu + fs), rtol=1e-13, atol=1e-13 * float(jnp.abs(fs).max()))
    assert np.allclose(np.asarray(fa_tot), np.asarray(fa), rtol=1e-13)


def test_standard_force_jits_and_respects_element_mask():
    k = xfem.q4_stiffness(E, NU, 1e-3, H)
    mask = np.zeros((4, 5), bool)
    mask[1, 2] = True
    u = jnp.asarray(np.random.default_rng(2).normal(size=(2, 5, 6)))
    f = jax.jit(xfem.standard_force)(u, k, jnp.asarray(mask))
    corners = [(1, 2), (1, 3), (2, 3), (2, 2)]
    d = np.concatenate([np.asarray(u)[:, j, i] for j, i in corners])
    fe = np.asarray(k) @ d
    for a_, (j, i) in enumerate(corners):
        assert np.allclose(np.asarray(f)[:, j, i], fe[2 * a_ : 2 * a_ + 2], rtol=1e-12)
    assert np.count_nonzero(np.asarray(f)) == 8


def test_standard_force_of_a_mirrored_field_is_the_mirrored_force_bit_for_bit():
    """float32: the stencil sums each node's four elements in a mirror-symmetric order with a
    mirror-symmetric k_e, so mirroring the field about y (or x) mirrors the force exactly."""
    k_e = jnp.asarray(xfem.q4_stiffness(65e9, 0.2, 0.5e-3, 0.01, True), jnp.float32)
    sym = np.asarray(xfem.mirror_symmetric(k_e))
    np.testing.assert_allclose(sym, np.asarray(k_e), rtol=1e-6, atol=1e-6 * float(jnp.abs(k_e).max()))
    u = jax.random.normal(jax.random.PRNGKey(3), (2, 40, 60), jnp.float32) * 1e-6
    mask = np.ones((39, 59), bool)
    mask[5:9, 10:30] = False  # a hole, mirrored below
    mask[-9:-5, 10:30] = False
    force = np.asarray(xfem.standard_force(u, k_e, mask))
    flip_y, flip_x = np.array([1, -1], np.float32)[:, None, None], np.array([-1, 1], np.float32)[:, None, None]
    assert force.dtype == np.float32
    np.testing.assert_array_equal(np.asarray(xfem.standard_force(u[:, ::-1] * flip_y, k_e, mask[::-1])),
                                  force[:, ::-1] * flip_y)
    np.testing.assert_array_equal(np.asarray(xfem.standard_force(u[:, :, ::-1] * flip_x, k_e, mask[:, ::-1])),
                                  force[:, :, ::-1] * flip_x)
