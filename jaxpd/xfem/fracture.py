"""Post-processing of XFE solutions (host side, numpy): displacements at points, crack opening, K_I / K_II.

Solutions are passed as ``u`` (2, ny, nx) and ``a`` (rows, 2) (m), the enriched-dof table (padded
rows beyond the layout's rows are ignored; rows missing from a truncated table count as zero).
"""

from __future__ import annotations

import numpy as np

from jaxpd.materials import Material
from jaxpd.xfem.basis import element_basis, element_nodes, element_rule
from jaxpd.xfem.cut import EnrichmentLayout
from jaxpd.xfem.element import constitutive_matrix


def _table(layout: EnrichmentLayout, a) -> np.ndarray:
    """Enriched dofs (n_rows + 1, 2), with a trailing zero row that inactive entries (-1) read."""
    a = np.asarray(a, float)[: layout.n_rows]
    out = np.zeros((layout.n_rows + 1, 2))
    out[: len(a)] = a
    return out


def _element_dofs(basis, u, table) -> np.ndarray:
    """Dofs (4 + M, 2) of one element, in the order of its scalar basis."""
    u_nodes = np.asarray(u, float).reshape(2, -1).T
    return np.concatenate([u_nodes[basis.nodes], table[basis.rows]])


def _owner(layout: EnrichmentLayout, points: np.ndarray) -> np.ndarray:
    """Element (j, i) (q, 2) containing each point (clamped to the mesh)."""
    lat = layout.lattice
    rel = (np.asarray(points, float) - np.asarray(lat.origin) - lat.dx / 2) / lat.dx
    ij = np.floor(rel).astype(int)
    return np.stack([np.clip(ij[:, 1], 0, lat.ny - 2), np.clip(ij[:, 0], 0, lat.nx - 2)], axis=1)


def displacement_at(layout: EnrichmentLayout, u, a, points: np.ndarray, owners: np.ndarray | None = None) -> np.ndarray:
    """Displacement (q, 2) (m) at ``points`` (q, 2) (m).

    Each point is evaluated in element ``owners`` (q, 2) = (j, i), by default the one containing it.
    """
    points = np.asarray(points, float)
    owners = _owner(layout, points) if owners is None else owners
    table = _table(layout, a)
    out = np.zeros((len(points), 2))
    for j, i in np.unique(owners, axis=0):
        sel = np.all(owners == (j, i), axis=1)
        basis = element_basis(layout, int(j), int(i), points[sel])
        out[sel] = basis.values @ _element_dofs(basis, u, table)
    return out


def crack_opening(layout: EnrichmentLayout, u, a, crack: int, s: np.ndarray) -> np.ndarray:
    """Displacement jump u(+) − u(−) across crack ``crack`` at distances ``s`` (n,) (m) from its start.

    **Returns** (n, 2) (m): (sliding, opening) components along the crack direction and its left normal;
    opening > 0 means the faces separate.
    """
    seg = layout.cracks[crack]
    start = np.asarray(seg.start, float)
    t = np.subtract(seg.end, seg.start) / np.linalg.norm(np.subtract(seg.end, seg.start))
    n = np.array([-t[1], t[0]])
    points = start + np.asarray(s, float)[:, None] * t
    owners = _owner(layout, points)
    eps = 1e-7 * layout.lattice.dx
    plus = displacement_at(layout, u, a, points + eps * n, owners)
    jump = plus - displacement_at(layout, u, a, points - eps * n, owners)
    return np.stack([jump @ t, jump @ n], axis=1)


def _williams(r, th, mu, kappa):
    """Mode I and II near-tip fields for unit K in the tip frame: stresses (2, q, 2, 2) (Pa per Pa√m)
    and d(u)/dx1 (2, q, 2) (per Pa√m)."""
    sr = np.sqrt(2 * np.pi * r)
    h, h3 = th / 2, 3 * th / 2
    s, c = np.sin(h), np.cos(h)
    sig_I = np.stack([c * (1 - s * np.sin(h3)), c * (1 + s * np.sin(h3)), c * s * np.cos(h3)]) / sr
    sig_II = np.stack([-s * (2 + c * np.cos(h3)), s * c * np.cos(h3), c * (1 - s * np.sin(h3))]) / sr
    # u = sqrt(r / 2π) / (2μ) f(θ); du/dx1 = (cos θ f / 2 − sin θ f') / (2μ sqrt(2π r))
    f_I = np.stack([c * (kappa - 1 + 2 * s**2), s * (kappa + 1 - 2 * c**2)])
    df_I = np.stack([-s / 2 * (kappa - 1 + 2 * s**2) + 2 * s * c**2, c / 2 * (kappa + 1 - 2 * c**2) + 2 * s**2 * c])
    f_II = np.stack([s * (kappa + 1 + 2 * c**2), -c * (kappa - 1 - 2 * s**2)])
    df_II = np.stack([c / 2 * (kappa + 1 + 2 * c**2) - 2 * s**2 * c, s / 2 * (kappa - 1 - 2 * s**2) + 2 * c**2 * s])
    du = [(np.cos(th) * f / 2 - np.sin(th) * df) / (2 * mu * sr) for f, df in ((f_I, df_I), (f_II, df_II))]
    tensors = [np.stack([np.stack([v[0], v[2]], -1), np.stack([v[2], v[1]], -1)], -2) for v in (sig_I, sig_II)]
    return np.stack(tensors), np.stack([d.T for d in du])


def stress_intensity(
    layout: EnrichmentLayout,
    material: Material,
    u,
    a,
    tip: int = 0,
    radius: float | None = None,
    plane_stress: bool = True,
    order: int = 4,
) -> tuple[float, float]:
    """Stress-intensity factors (K_I, K_II) (Pa √m) at ``layout.tips[tip]`` by the domain interaction integral.

    The weight q is 1 at region nodes within ``radius`` (m, default 3 Δx) of the tip and 0 elsewhere,
    interpolated by the Q4 shape functions; the integral runs over the elements where q varies, with
    ``order``-point Gauss rules (sub-triangles in enriched elements). Crack faces must be traction-free
    and straight inside the domain.
    """
    lat = layout.lattice
    tip_info = layout.tips[tip]
    radius = 3 * lat.dx if radius is None else radius
    E, nu = float(np.asarray(material.E)), float(np.asarray(material.nu))
    D = np.asarray(constitutive_matrix(E, nu, plane_stress, xp=np))
    mu = E / (2 * (1 + nu))
    kappa = (3 - nu) / (1 + nu) if plane_stress else 3 - 4 * nu
    e_prime = E if plane_stress else E / (1 - nu**2)
    cs, sn = np.cos(tip_info.angle), np.sin(tip_info.angle)
    R = np.array([[cs, sn], [-sn, cs]])
    q_nodes = (np.linalg.norm(lat.points() - tip_info.point, axis=1) <= radius).astype(float)
    table = _table(layout, a)
    total = np.zeros(2)
    for j, i in np.argwhere(layout.element_mask):
        qe = q_nodes[element_nodes(layout, int(j), int(i))]
        if qe.min() == qe.max():
            continue
        points, weights = element_rule(layout, int(j), int(i), order)
        basis = element_basis(layout, int(j), int(i), points)
        grad_u = np.einsum("sc,qsk->qck", _element_dofs(basis, u, table), basis.grads)
        strain = np.stack([grad_u[:, 0, 0], grad_u[:, 1, 1], grad_u[:, 0, 1] + grad_u[:, 1, 0]], axis=1)
        sv = strain @ D.T
        sigma = np.stack([np.stack([sv[:, 0], sv[:, 2]], -1), np.stack([sv[:, 2], sv[:, 1]], -1)], -2)
        grad_q = basis.grads[:, :4].transpose(0, 2, 1) @ qe
        # rotate into the tip frame (x1 along the propagation direction)
        sigma_l = R @ sigma @ R.T
        du_dx1 = np.einsum("ij,qjk,k->qi", R, grad_u, R[0])
        grad_q_l = grad_q @ R.T
        local = (points - tip_info.point) @ R.T
        r, th = np.hypot(local[:, 0], local[:, 1]), np.arctan2(local[:, 1], local[:, 0])
        sig_aux, du_aux = _williams(r, th, mu, kappa)
        for m in range(2):
            interaction = np.einsum("qij,qi->qj", sigma_l, du_aux[m]) + np.einsum("qij,qi->qj", sig_aux[m], du_dx1)
            w12 = np.einsum("qij,qij->q", sigma_l, _strain_of(sig_aux[m], D))
            interaction[:, 0] -= w12
            total[m] += np.sum(weights * np.einsum("qj,qj->q", interaction, grad_q_l))
    k_i, k_ii = e_prime * total / 2
    return float(k_i), float(k_ii)


def _strain_of(sigma: np.ndarray, D: np.ndarray) -> np.ndarray:
    """Strain tensors (q, 2, 2) of stress tensors (q, 2, 2) for the elasticity matrix D (3, 3)."""
    voigt = np.linalg.solve(D, np.stack([sigma[:, 0, 0], sigma[:, 1, 1], sigma[:, 0, 1]])).T
    return np.stack([np.stack([voigt[:, 0], voigt[:, 2] / 2], -1), np.stack([voigt[:, 2] / 2, voigt[:, 1]], -1)], -2)
