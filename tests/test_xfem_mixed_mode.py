"""Mixed-mode XFE reference: inclined-crack K_I / K_II against the infinite-plate solution, the
maximum-hoop-stress kink angle, and the sign of K_II and of the kink."""

import numpy as np
import pytest

from jaxpd.geometry import Segment
from jaxpd.materials import Material
from jaxpd import xfem

E, NU, H, SIGMA = 1.0e9, 0.3, 1e-3, 1.0e6
DX = 1e-3


def material():
    return Material(E=E, nu=NU, rho=1000.0, G_c=1.0, thickness=H)


def hoop(theta, k_i, k_ii):
    """Near-tip hoop stress σ_θθ √(2πr) (Williams expansion, first term)."""
    return np.cos(theta / 2) * (k_i * np.cos(theta / 2) ** 2 - 1.5 * k_ii * np.sin(theta))


def inclined_segment(center, a, beta):
    t = np.array([np.cos(beta), np.sin(beta)])
    return Segment(tuple(center - a * t), tuple(center + a * t))


@pytest.fixture(scope="module")
def central():
    """Central crack, half-length a = 5 Δx, at β to x, in a square plate whose mesh is W = 10 (2a) wide,
    uniaxial tension σ in y. The centre is offset from the lattice so that no node is on the crack."""
    n = 101  # mesh (n - 1) Δx = 100 Δx
    a = 5 * DX
    center = np.array([n * DX / 2 + 0.31 * DX, n * DX / 2 + 0.13 * DX])
    out = {}
    for deg in (30, 45):
        beta = np.radians(deg)
        seg = inclined_segment(center, a, beta)
        out[deg] = (beta, a, xfem.plate_stress_intensity(n * DX, n * DX, DX, material(), seg, SIGMA))
    return out


@pytest.mark.parametrize("deg", [30, 45])
def test_inclined_central_crack_matches_infinite_plate(central, deg):
    # infinite plate: K_I = σ √(πa) cos²β, K_II = σ √(πa) sin β cos β. With a / W = 0.05 the finite
    # width raises both by about 0.6 % (Feddersen's secant factor √sec(πa/W)); no correction applied.
    beta, a, (k_i, k_ii) = central[deg]
    k0 = SIGMA * np.sqrt(np.pi * a)
    err_i = k_i / (k0 * np.cos(beta) ** 2) - 1
    err_ii = k_ii / (k0 * np.sin(beta) * np.cos(beta)) - 1
    assert abs(err_i) < 0.05 and abs(err_ii) < 0.05, (err_i, err_ii)
    assert abs(k_ii / k_i / np.tan(beta) - 1) < 0.01  # the ratio, which sets the kink angle


def test_central_crack_k_ii_sign_and_kink_toward_horizontal(central):
    # tip frame of the end tip: x1 = (cos β, sin β); the remote σ_yy gives σ12 = σ sin β cos β > 0, so
    # K_II > 0 and the crack kinks clockwise (θ_c < 0), back toward the x axis (normal to the load)
    for beta, _, (k_i, k_ii) in central.values():
        theta = xfem.mts_kink_angle(k_i, k_ii)
        assert k_i > 0 and k_ii > 0 and theta < 0
        assert abs(beta + theta) < 0.5 * beta
        exact = xfem.mts_kink_angle(np.cos(beta), np.sin(beta))
        assert abs(theta - exact) < np.radians(0.3)


@pytest.mark.parametrize("sign", [1, -1])
def test_inclined_edge_crack_kinks_toward_horizontal(sign):
    # an edge crack from the left edge at ±30° under tension in y; mirrored about y, K_II and the
    # kink change sign and the kinked crack heads back toward horizontal either way
    length, height, a, beta = 40 * DX, 60 * DX, 12 * DX, sign * np.radians(30)
    start = np.array([0.0, height / 2 + 0.27 * DX])
    end = start + a * np.array([np.cos(beta), np.sin(beta)])
    k_i, k_ii = xfem.plate_stress_intensity(length, height, DX, material(), Segment(tuple(start), tuple(end)), SIGMA)
    theta = xfem.mts_kink_angle(k_i, k_ii)
    assert k_i > 0 and np.sign(k_ii) == sign and np.sign(theta) == -sign
    assert abs(beta + theta) < 0.5 * abs(beta)


def test_mts_kink_angle_limits():
    assert xfem.mts_kink_angle(1.0, 0.0) == 0.0
    assert xfem.mts_kink_angle(0.0, 0.0) == 0.0
    assert abs(np.degrees(xfem.mts_kink_angle(0.0, 1.0)) + 70.53) < 0.1
    assert abs(np.degrees(xfem.mts_kink_angle(0.0, -2.0)) - 70.53) < 0.1
    assert abs(xfem.mts_kink_angle(1.0, 1e-12) + 2e-12) < 1e-18  # θ_c ≈ −2 K_II / K_I, smooth through 0
    assert isinstance(xfem.mts_kink_angle(1.0, 0.5), float)


def test_mts_kink_angle_maximises_hoop_stress():
    k_i = np.array([1.0, 1.0, 1.0, 0.3, 0.0, 1.0, 2.0])
    k_ii = np.array([0.2, 1.0, -0.5, 1.0, -1.0, 3.0, 0.01])
    theta_c = xfem.mts_kink_angle(k_i, k_ii)
    assert theta_c.shape == k_i.shape
    grid = np.linspace(-np.pi, np.pi, 400_001)
    for ki, kii, tc in zip(k_i, k_ii, theta_c):
        best = grid[np.argmax(hoop(grid, ki, kii))]
        assert abs(best - tc) < 1e-4, (ki, kii, best, tc)
        assert abs(ki * np.sin(tc) + kii * (3 * np.cos(tc) - 1)) < 1e-12 * max(abs(ki), abs(kii))
        assert np.sign(tc) == -np.sign(kii)
