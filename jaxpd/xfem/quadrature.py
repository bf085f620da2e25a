"""Sub-cell quadrature for cut Q4 elements (host side, numpy, float64).

A cut element is split into triangles that each lie on one side of the crack; each triangle is
integrated with a collapsed (Duffy) n × n Gauss rule whose collapsed vertex is the triangle's first
vertex. For a straight crack n = 2 integrates the Q4 stiffness exactly (quadratic integrand); placing a
crack tip at the collapsed vertex cancels the 1/r singularity of the branch-function products.
"""

from __future__ import annotations

import functools

import numpy as np


@functools.cache
def gauss_legendre(n: int) -> tuple[np.ndarray, np.ndarray]:
    """Points and weights of the ``n``-point Gauss–Legendre rule on [-1, 1], computed once per
    ``n`` (numpy solves an eigenproblem for them; a cut element asks for them once per triangle)."""
    g, w = np.polynomial.legendre.leggauss(n)
    g.flags.writeable = w.flags.writeable = False
    return g, w


def triangle_rule(vertices: np.ndarray, n: int, singular: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Collapsed Gauss rule on the triangle ``vertices`` (3, 2) (m): points (n², 2) and weights (n²,) (m²).

    Exact for polynomials of degree ≤ 2 n − 2; the point density grows towards ``vertices[0]``.
    ``singular=True`` substitutes s = σ² along the collapsed direction, which makes √r-type
    integrands about ``vertices[0]`` (branch functions and their products) polynomial.
    """
    g, w = gauss_legendre(n)
    s, t = (g + 1) / 2, (g + 1) / 2  # s: from vertex 0 to the opposite edge, t: along that edge
    ws = w / 2
    if singular:
        s, ws = s**2, ws * 2 * s
    v0, v1, v2 = np.asarray(vertices, dtype=float)
    S, T = np.meshgrid(s, t, indexing="ij")
    points = v0 + S[..., None] * ((1 - T[..., None]) * (v1 - v0) + T[..., None] * (v2 - v0))
    area2 = abs((v1 - v0)[0] * (v2 - v0)[1] - (v1 - v0)[1] * (v2 - v0)[0])
    weights = np.outer(ws, w / 2) * S * area2
    return points.reshape(-1, 2), weights.ravel()


def clip_half_plane(polygon: np.ndarray, normal: np.ndarray, offset: float) -> np.ndarray:
    """The part of the convex ``polygon`` (k, 2) where ``normal · x ≥ offset``: (k', 2), counter-clockwise kept."""
    out = []
    k = len(polygon)
    for idx in range(k):
        p, q = polygon[idx], polygon[(idx + 1) % k]
        dp, dq = p @ normal - offset, q @ normal - offset
        if dp >= 0:
            out.append(p)
        if dp * dq < 0:
            out.append(p + dp / (dp - dq) * (q - p))
    return np.array(out).reshape(-1, 2)


def fan(polygon: np.ndarray, apex: np.ndarray | None = None) -> np.ndarray:
    """Triangles (t, 3, 2) fanning a convex polygon (k, 2) from ``apex`` (default its first vertex).

    With an ``apex`` inside the polygon every edge gives one triangle; degenerate triangles are dropped.
    """
    if apex is None:
        apex = polygon[0]
        edges = [(polygon[m], polygon[m + 1]) for m in range(1, len(polygon) - 1)]
    else:
        edges = [(polygon[m], polygon[(m + 1) % len(polygon)]) for m in range(len(polygon))]
    tris = np.array([[apex, p, q] for p, q in edges]).reshape(-1, 3, 2)
    e1, e2 = tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0]
    area2 = np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    scale = np.max(np.ptp(polygon, axis=0)) ** 2
    return tris[area2 > 1e-12 * scale]


def insert_on_boundary(polygon: np.ndarray, point: np.ndarray) -> np.ndarray:
    """``polygon`` (k, 2) with ``point`` (on one of its edges) inserted as a vertex in order."""
    k = len(polygon)
    best, best_dist = 0, np.inf
    for idx in range(k):
        p, q = polygon[idx], polygon[(idx + 1) % k]
        t = np.clip((point - p) @ (q - p) / ((q - p) @ (q - p)), 0.0, 1.0)
        dist = np.linalg.norm(p + t * (q - p) - point)
        if dist < best_dist:
            best, best_dist = idx, dist
    return np.insert(polygon, best + 1, point, axis=0)


def rule_on_triangles(triangles: np.ndarray, n: int, singular: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Concatenated collapsed Gauss rules on ``triangles`` (t, 3, 2): points (t n², 2), weights (t n²,)."""
    rules = [triangle_rule(tri, n, singular) for tri in triangles]
    return np.concatenate([r[0] for r in rules]), np.concatenate([r[1] for r in rules])
