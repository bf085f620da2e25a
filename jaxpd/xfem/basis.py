"""Enriched basis functions and per-element quadrature rules (host side, numpy, float64).

The scalar basis of an element is ordered: 4 standard shape functions ``N_a``; then, for a Heaviside
element (``M = 4``), ``N_a ψ_a`` with ``ψ_a = H(x) − H(x_a)``; for a tip element (``M = 20``) the same 4
Heaviside functions followed by ``N_a (F_k(x) − F_k(x_a))``, index ``4 + 4 a + (k − 1)``, k = 1..4.
Each scalar function carries an x and a y dof (element dof ``2 s + c``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from jaxpd.xfem.cut import EnrichmentLayout, CrackTip, clip_segment, signed_distance
from jaxpd.xfem.element import shape_functions
from jaxpd.xfem.quadrature import clip_half_plane, fan, gauss_legendre, insert_on_boundary, rule_on_triangles

#: Enriched scalar functions per element in the Heaviside and the tip block.
HEAVISIDE_WIDTH, TIP_WIDTH = 4, 20


class ElementBasis(NamedTuple):
    """Basis of one element at ``q`` points.

    ``nodes`` (4,) flat node ids; ``rows`` (M,) enriched-dof rows (-1: inactive); ``values`` (q, 4 + M);
    ``grads`` (q, 4 + M, 2) (1/m); ``psi`` (q, M) the enrichment functions without ``N_a``.
    """

    nodes: np.ndarray
    rows: np.ndarray
    values: np.ndarray
    grads: np.ndarray
    psi: np.ndarray


def branch_functions(tip: CrackTip, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """√r {sin θ/2, cos θ/2, sin θ/2 sin θ, cos θ/2 sin θ} about ``tip`` at ``points`` (q, 2).

    θ ∈ (−π, π] is measured from the propagation direction, so the crack faces are θ = ±π.
    **Returns** values (q, 4) (√m) and global gradients (q, 4, 2) (1/√m).
    """
    c, s = np.cos(tip.angle), np.sin(tip.angle)
    d = np.asarray(points, float) - tip.point
    xl, yl = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]
    r, th = np.hypot(xl, yl), np.arctan2(yl, xl)
    sh, ch, st, ct = np.sin(th / 2), np.cos(th / 2), np.sin(th), np.cos(th)
    g = np.stack([sh, ch, sh * st, ch * st], axis=1)
    dg = np.stack([ch / 2, -sh / 2, ch / 2 * st + sh * ct, -sh / 2 * st + ch * ct], axis=1)
    sr = np.sqrt(r)[:, None]
    gx_l = (ct[:, None] * g / 2 - st[:, None] * dg) / sr
    gy_l = (st[:, None] * g / 2 + ct[:, None] * dg) / sr
    grads = np.stack([c * gx_l - s * gy_l, s * gx_l + c * gy_l], axis=-1)
    return sr * g, grads


def element_nodes(layout: EnrichmentLayout, j: int, i: int) -> np.ndarray:
    nx = layout.lattice.nx
    return np.array([j * nx + i, j * nx + i + 1, (j + 1) * nx + i + 1, (j + 1) * nx + i])


def _heaviside(layout: EnrichmentLayout, crack: int, points: np.ndarray) -> np.ndarray:
    return np.sign(signed_distance(layout.cracks[crack], points)[0])


def element_basis(layout: EnrichmentLayout, j: int, i: int, points: np.ndarray) -> ElementBasis:
    """Scalar basis of element (j, i) at global ``points`` (q, 2) (m); M = 0 for a standard element."""
    lat = layout.lattice
    nodes = element_nodes(layout, j, i)
    xy = lat.points()[nodes]
    N, dN = shape_functions((np.asarray(points, float) - xy[0]) * (2 / lat.dx) - 1)
    dN = dN * (2 / lat.dx)
    e = layout.element_index.get((j, i))
    if e is None:
        return ElementBasis(nodes, np.zeros(0, int), N, dN, np.zeros((len(N), 0)))
    crack = int(layout.element_crack[e])
    width = TIP_WIDTH if layout.element_tip[e] else HEAVISIDE_WIDTH
    rows = -np.ones(width, int)
    psi = np.zeros((len(N), width))
    psi_grad = np.zeros((len(N), width, 2))  # gradient of psi itself (zero for Heaviside)
    if layout.cut[j, i] == crack:
        h = _heaviside(layout, crack, points)
        h_nodes = _heaviside(layout, crack, xy)
        for a, n in enumerate(nodes):
            r = layout.heaviside_row.get((crack, int(n)))
            if r is not None:
                rows[a], psi[:, a] = r, h - h_nodes[a]
    if width == TIP_WIDTH:
        for a, n in enumerate(nodes):
            if int(n) in layout.tip_row:
                t, r = layout.tip_row[int(n)]
                F, dF = branch_functions(layout.tips[t], points)
                F_node, _ = branch_functions(layout.tips[t], xy[a : a + 1])
                cols = slice(4 + 4 * a, 8 + 4 * a)
                rows[cols] = r + np.arange(4)
                psi[:, cols], psi_grad[:, cols] = F - F_node, dF
    corner = np.concatenate([np.arange(4), np.repeat(np.arange(4), 4)])[:width]  # corner of each enriched function
    active = rows >= 0
    psi, psi_grad = psi * active, psi_grad * active[:, None]
    values = np.concatenate([N, N[:, corner] * psi], axis=1)
    grads = np.concatenate([dN, dN[:, corner] * psi[..., None] + N[:, corner, None] * psi_grad], axis=1)
    return ElementBasis(nodes, rows, values, grads, psi)


def element_rule(layout: EnrichmentLayout, j: int, i: int, order: int) -> tuple[np.ndarray, np.ndarray]:
    """Quadrature points (q, 2) (m) and weights (q,) (m²) for element (j, i).

    Standard elements: ``order`` × ``order`` Gauss. Enriched elements: collapsed Gauss of ``order`` on
    triangles that each lie on one side of the crack; a tip element is fanned from its tip.
    """
    lat = layout.lattice
    x0 = lat.points()[j * lat.nx + i]
    square = x0 + lat.dx * np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    e = layout.element_index.get((j, i))
    if e is None:
        g, w = gauss_legendre(order)
        pts = x0 + lat.dx * (np.stack(np.meshgrid(g, g, indexing="ij"), axis=-1).reshape(-1, 2) + 1) / 2
        return pts, np.outer(w, w).ravel() * lat.dx**2 / 4
    crack = int(layout.element_crack[e])
    seg = layout.cracks[crack]
    tip = next((t for t in layout.tips if t.element == (j, i)), None)
    if tip is not None:  # fan from the tip, with the √r substitution
        t0, t1 = clip_segment(seg, square[0], square[2])
        t_entry = t0 if np.allclose(tip.point, seg.end) else t1
        entry = np.asarray(seg.start, float) + t_entry * np.subtract(seg.end, seg.start)
        polygon = insert_on_boundary(square, entry)
        (x_lo, y_lo), (x_hi, y_hi) = square[0], square[2]
        for foot in ((tip.point[0], y_lo), (x_hi, tip.point[1]), (tip.point[0], y_hi), (x_lo, tip.point[1])):
            polygon = insert_on_boundary(polygon, np.asarray(foot))  # keeps each triangle's angle ≤ 90°
        return rule_on_triangles(fan(polygon, apex=tip.point), order, singular=True)
    elif layout.cut[j, i] == crack:
        tvec = np.subtract(seg.end, seg.start) / np.linalg.norm(np.subtract(seg.end, seg.start))
        normal = np.array([-tvec[1], tvec[0]])
        off = normal @ np.asarray(seg.start, float)
        sides = (clip_half_plane(square, normal, off), clip_half_plane(square, -normal, -off))
        triangles = np.concatenate([fan(side) for side in sides])
    else:  # fan from the boundary point nearest the tip, where the branch functions vary fastest
        centre = square[0] + lat.dx / 2
        t = min((tp for tp in layout.tips if tp.crack == crack), key=lambda tp: np.linalg.norm(tp.point - centre))
        near = np.clip(t.point, square[0], square[2])
        return rule_on_triangles(fan(insert_on_boundary(square, near), apex=near), order, singular=True)
    return rule_on_triangles(triangles, order)
