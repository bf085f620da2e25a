"""Bilinear Q4 elements on the uniform lattice: constitutive matrix, element stiffness, stencil force.

The Q4 mesh has the lattice nodes as corners: element ``(j, i)``, shape ``(ny - 1, nx - 1)`` over the
grid, has corners ``0: (j, i)``, ``1: (j, i + 1)``, ``2: (j + 1, i + 1)``, ``3: (j + 1, i)``
(counter-clockwise, local coordinates ``(ξ, η)`` = ``(-1,-1), (1,-1), (1,1), (-1,1)``). Element
degrees of freedom are ordered corner-major, ``2 * corner + component``.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

#: Local coordinates (ξ, η) of the four corners, shape (4, 2).
CORNERS = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
#: Lattice offsets (dj, di) of the four corners from the element's lower-left node, shape (4, 2).
CORNER_OFFSETS = np.array([[0, 0], [0, 1], [1, 1], [1, 0]])


def constitutive_matrix(E, nu, plane_stress: bool = True, xp=jnp):
    """Isotropic elasticity matrix D (Pa), shape (3, 3), Voigt order (xx, yy, xy) with engineering shear.

    ``plane_stress=False`` gives plane strain. ``xp=numpy`` builds it on the host in float64.
    """
    E, nu = xp.asarray(E, dtype=None if xp is jnp else float), xp.asarray(nu, dtype=None if xp is jnp else float)
    if plane_stress:
        c, lam = E / (1 - nu**2), nu
    else:
        c, lam = E * (1 - nu) / ((1 + nu) * (1 - 2 * nu)), nu / (1 - nu)
    one, zero = xp.ones_like(c), xp.zeros_like(c)
    rows = ([one, lam * one, zero], [lam * one, one, zero], [zero, zero, (1 - lam) / 2 * one])
    return c * xp.stack([xp.stack(row) for row in rows])


def shape_functions(xi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Q4 shape functions at local points ``xi`` (..., 2): values (..., 4) and d/d(ξ, η) (..., 4, 2)."""
    xi = np.asarray(xi, dtype=float)
    a = 1 + xi[..., None, 0] * CORNERS[:, 0]
    b = 1 + xi[..., None, 1] * CORNERS[:, 1]
    values = a * b / 4
    grads = np.stack([CORNERS[:, 0] * b / 4, CORNERS[:, 1] * a / 4], axis=-1)
    return values, grads


def strain_operator(grads, xp=jnp):
    """Strain-displacement matrix B, shape (..., 3, 2 S), from scalar basis gradients (..., S, 2) (1/m).

    Column ``2 s + c`` maps component ``c`` of basis function ``s`` to (ε_xx, ε_yy, γ_xy).
    """
    gx, gy = grads[..., 0], grads[..., 1]
    zero = xp.zeros_like(gx)
    row_x = xp.stack([gx, zero], axis=-1)
    row_y = xp.stack([zero, gy], axis=-1)
    row_xy = xp.stack([gy, gx], axis=-1)
    return xp.stack([row_x, row_y, row_xy], axis=-3).reshape(*gx.shape[:-1], 3, 2 * gx.shape[-1])


def q4_stiffness(E, nu, dx, thickness, plane_stress: bool = True) -> jnp.ndarray:
    """Stiffness (N/m) of the square Q4 element of side ``dx`` (m), 2 × 2 Gauss, shape (8, 8).

    Built with jax.numpy, so it is differentiable in ``E``, ``nu``, ``dx`` and ``thickness``.
    """
    g = 1 / np.sqrt(3.0)
    _, dN = shape_functions(CORNERS * g)  # (4 Gauss points, 4 nodes, 2)
    d = constitutive_matrix(E, nu, plane_stress)
    B = strain_operator(jnp.asarray(dN) * (2 / jnp.asarray(dx)))  # (4, 3, 8)
    weight = jnp.asarray(thickness) * jnp.asarray(dx) ** 2 / 4  # Gauss weight 1 × det J
    return weight * jnp.einsum("gki,kl,glj->ij", B, d, B)


#: The corner permutations of the mirror images of an element, about a vertical and a horizontal
#: line (CORNER_OFFSETS order), and the sign each mirror gives the x and y components.
_MIRRORS = ((np.array([1, 0, 3, 2]), np.array([-1.0, 1.0])), (np.array([3, 2, 1, 0]), np.array([1.0, -1.0])))


def mirror_symmetric(k_e: jnp.ndarray) -> jnp.ndarray:
    """``k_e`` (8, 8) averaged over its images under the two mirrors of the square, as
    ((k + Pᵧk Pᵧ) + (Pₓk Pₓ + PₓPᵧk PᵧPₓ))/4, which rounds to the same value for every entry and its
    mirror images: the stencil of a mirror-symmetric plate stays mirror-symmetric bit for bit."""
    def image(k, mirror):
        perm, sign = mirror
        index = (2 * perm[:, None] + np.arange(2)).ravel()
        flip = np.tile(sign, 4)
        return k[index][:, index] * flip[:, None] * flip[None, :]

    k_x = image(k_e, _MIRRORS[0])
    return ((k_e + image(k_e, _MIRRORS[1])) + (k_x + image(k_x, _MIRRORS[1]))) / 4


def _mirror_sum(t: list) -> jnp.ndarray:
    """t₀ + t₁ + t₂ + t₃ over the four corners as (t₀ + t₃) + (t₁ + t₂): each mirror of the square
    swaps the corners within the pairs or the pairs themselves, so a mirrored node rounds alike."""
    return (t[0] + t[3]) + (t[1] + t[2])


def scatter_corners(f: jnp.ndarray) -> jnp.ndarray:
    """Sum per-element corner values ``f`` (4, C, ny - 1, nx - 1) onto the grid: (C, ny, nx)."""
    pads = [((0, 0), (dj, 1 - dj), (di, 1 - di)) for dj, di in CORNER_OFFSETS]
    return sum(jnp.pad(f[k], pads[k]) for k in range(4))


def standard_force(u: jnp.ndarray, k_e: jnp.ndarray, element_mask: jnp.ndarray, row_active=None) -> jnp.ndarray:
    """Internal nodal force K u (N) of the standard Q4 elements selected by ``element_mask``.

    All elements share the one matrix ``k_e``: each node sums, over the four elements around it,
    the 2 × 2 blocks of ``k_e`` times shifted slices of the grid (no gathers, one fused loop).

    **Arguments**

    - ``u``: grid displacement (2, ny, nx) (m).
    - ``k_e``: element stiffness (8, 8) (N/m), e.g. from :func:`q4_stiffness`.
    - ``element_mask``: (ny - 1, nx - 1), which elements exist (bool or 0/1 weights).
    - ``row_active``: optional (ny, nx) bool; nodes where it is False get no force (their standard
      rows are zeroed, paper Eqs. 32–34), while their displacements still act on their neighbours.

    **Returns** the nodal force (2, ny, nx) (N).
    """
    _, ny, nx = u.shape
    k4 = mirror_symmetric(k_e).reshape(4, 2, 4, 2).astype(u.dtype)
    up = jnp.pad(u, ((0, 0), (1, 1), (1, 1)))
    mp = jnp.pad(element_mask.astype(u.dtype), 1)
    per_corner = []
    for a, (ja, ia) in enumerate(CORNER_OFFSETS):
        terms = []
        for b, (jb, ib) in enumerate(CORNER_OFFSETS):  # corner b of the element whose corner a is this node
            dj, di = int(jb - ja), int(ib - ia)
            ub = up[:, 1 + dj : 1 + dj + ny, 1 + di : 1 + di + nx]
            terms.append([k4[a, c, b, 0] * ub[0] + k4[a, c, b, 1] * ub[1] for c in range(2)])
        present = mp[1 - ja : 1 - ja + ny, 1 - ia : 1 - ia + nx]
        per_corner.append([present * _mirror_sum([t[c] for t in terms]) for c in range(2)])
    fx, fy = (_mirror_sum([f[c] for f in per_corner]) for c in range(2))
    force = jnp.stack([fx, fy])
    return force if row_active is None else force * row_active.astype(u.dtype)
