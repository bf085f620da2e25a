"""Mixed-mode reference values (host side, numpy): the maximum-hoop-stress kink angle and the
(K_I, K_II) of a cracked rectangular plate by a static XFE solve.

Sign convention (the one of :func:`~jaxpd.xfem.fracture.stress_intensity`): the crack-tip frame has
x1 along the crack's propagation direction and x2 along its left normal (x1 turned 90°
counter-clockwise); K_II > 0 when the near-tip shear stress σ12 ahead of the tip is positive in that
frame. Angles in the tip frame are positive counter-clockwise from x1.
"""

from __future__ import annotations

import jax
import numpy as np

from jaxpd.checks import require, require_positive
from jaxpd.geometry import Lattice, Segment
from jaxpd.materials import Material
from jaxpd.xfem.cut import classify, clip_segment
from jaxpd.xfem.element import q4_stiffness
from jaxpd.xfem.enrichment import build_enrichment
from jaxpd.xfem.fracture import stress_intensity
from jaxpd.xfem.static import solve_static


def mts_kink_angle(k_i, k_ii):
    """Kink angle θ_c (rad) of the maximum-hoop-stress criterion (Erdogan and Sih, 1963).

    θ_c is the root of the shear-free condition K_I sin θ + K_II (3 cos θ − 1) = 0 at which the
    near-tip hoop stress σ_θθ ∝ cos(θ/2) [K_I cos²(θ/2) − 1.5 K_II sin θ] is largest:
    θ_c = 2 arctan[(K_I − √(K_I² + 8 K_II²)) / (4 K_II)], evaluated as
    2 arctan[−2 K_II / (K_I + √(K_I² + 8 K_II²))] (the same value, smooth through K_II = 0).

    **Arguments** ``k_i``, ``k_ii``: stress-intensity factors (Pa √m, any common unit: only their
    ratio matters), scalars or broadcastable arrays, in the sign convention of this module.

    **Returns** θ_c (rad) in the crack-tip frame, counter-clockwise from the crack's direction, in
    [−70.53°, 70.53°] for K_I ≥ 0: 0 for pure mode I (and whenever K_II = 0), negative for
    K_II > 0, −70.53° for pure mode II with K_II > 0. A float for scalar input, else an array. The
    direction of the kinked crack in the global frame is the tip's angle plus θ_c. For K_I < 0 the
    crack faces would be in contact and the criterion does not apply (the formula is still evaluated).
    """
    k_i, k_ii = np.asarray(k_i, float), np.asarray(k_ii, float)
    root = np.sqrt(k_i**2 + 8 * k_ii**2)
    # K_I + root ≥ 0, and it is 0 only when K_II = 0 and K_I ≤ 0, where θ_c = 0
    theta = np.where(k_ii == 0, 0.0, 2 * np.arctan2(-2 * k_ii, k_i + root))
    return float(theta) if theta.ndim == 0 else theta


def _default_radius(lattice: Lattice, crack: Segment) -> float:
    """Half the crack length behind the tip inside the mesh (the distance between the tips for an
    interior crack), at most the distance from the tip to the mesh boundary less Δx (m)."""
    dx = lattice.dx
    lo = np.asarray(lattice.origin, float) + dx / 2
    hi = lo + np.array([lattice.nx - 1, lattice.ny - 1]) * dx
    t0, t1 = clip_segment(crack, lo, hi)
    behind = (t1 - t0) * np.linalg.norm(np.subtract(crack.end, crack.start))
    tip = np.asarray(crack.end, float)
    to_boundary = np.min(np.concatenate([tip - lo, hi - tip]))
    return float(min(behind / 2, to_boundary - dx))


def plate_stress_intensity(
    length: float,
    height: float,
    dx: float,
    material: Material,
    crack: Segment,
    traction: float = 1.0e6,
    *,
    loads: np.ndarray | None = None,
    fixed: np.ndarray | None = None,
    radius: float | None = None,
    tip_radius: float = 0.0,
    plane_stress: bool = True,
) -> tuple[float, float]:
    """(K_I, K_II) (Pa √m) at the end ``crack.end`` of one straight crack in a rectangular plate, by
    a static XFE solve with tip enrichment and the domain interaction integral.

    The plate is the lattice :meth:`Lattice.rectangle(length, height, dx) <jaxpd.geometry.Lattice.rectangle>`
    (the one a PD run of the same plate uses); the Q4 mesh has its nodes as corners, so it spans the
    node centres, (length − Δx) × (height − Δx). The whole mesh is the XFE region.

    **Arguments**

    - ``length``, ``height``, ``dx`` (m): the plate and the lattice spacing; ``material``: E, ν,
      thickness (plane stress, or plane strain with ``plane_stress=False``).
    - ``crack``: an edge crack (``start`` on or outside the mesh boundary, e.g. on the plate edge) or
      an interior one (both ends inside). ``crack.end`` is the tip that is evaluated; it must lie
      strictly inside an element, and the crack must not pass through a node (ValueError otherwise).
    - ``traction`` (Pa): uniform remote tension on the top and bottom node rows (consistent nodal
      forces σ Δx h, halved at the corners, +y on top and −y at the bottom).
    - ``loads``: nodal forces (2, ny, nx) (N) used instead of ``traction``.
    - ``fixed``: held standard dofs (2, ny, nx) bool (held at zero). By default only the rigid-body
      motion is removed: both components at the bottom node and x at the top node of the node
      column (left or right) farther from the crack's midpoint; the loads must then be
      self-equilibrated (ValueError if the held dofs carry a reaction).
    - ``radius`` (m): interaction-integral domain radius about the tip. Default: half the crack length
      behind the tip inside the mesh (for an interior crack, half the distance between its tips),
      at most the distance from the tip to the mesh boundary less Δx; it must be ≥ 2 Δx.
    - ``tip_radius`` (m): also tip-enrich every node within this distance of the tips (see
      :func:`~jaxpd.xfem.cut.classify`); 0 enriches the tip elements' nodes only.

    The build runs in 64-bit JAX regardless of the global setting.
    """
    lat = Lattice.rectangle(length, height, dx, float(np.asarray(material.thickness)))
    crack.check_inside(lat)
    shape = (2, lat.ny, lat.nx)
    if loads is None:
        require_positive("traction", traction, "Pa")
        edge = np.full(lat.nx, traction * dx * lat.thickness)
        edge[[0, -1]] /= 2
        loads = np.zeros(shape)
        loads[1, -1], loads[1, 0] = edge, -edge
    loads = np.asarray(loads, float)
    require(loads.shape == shape, f"loads must have shape {shape}, got {loads.shape}")
    rigid = fixed is None
    if rigid:
        far = 0 if 0.5 * (crack.start[0] + crack.end[0]) > lat.origin[0] + length / 2 else -1
        fixed = np.zeros(shape, bool)
        fixed[:, 0, far] = True
        fixed[0, -1, far] = True
    fixed = np.asarray(fixed, bool)
    require(fixed.shape == shape, f"fixed must have shape {shape}, got {fixed.shape}")
    E, nu = float(np.asarray(material.E)), float(np.asarray(material.nu))
    with jax.enable_x64(True):
        layout = classify(lat, np.ones((lat.ny - 1, lat.nx - 1), bool), [crack], tip_enrichment=True,
                          tip_radius=tip_radius)
        tips = [t for t, tip in enumerate(layout.tips) if np.allclose(tip.point, crack.end, rtol=0, atol=1e-9 * dx)]
        require(bool(tips), f"crack end {crack.end} must lie inside the mesh, strictly inside an element")
        if radius is None:
            radius = _default_radius(lat, crack)
            require(radius >= 2 * dx, f"the crack is too short or its tip too close to the plate edge for dx = {dx} m"
                    f" (default interaction radius {radius:.3g} m < 2 dx): refine dx or pass radius")
        enrichment = build_enrichment(layout, material, plane_stress=plane_stress, dtype=np.float64)
        k_e = q4_stiffness(E, nu, dx, lat.thickness, plane_stress)
        sol = solve_static(k_e, enrichment, fixed, np.zeros(shape), loads)
    if rigid:
        leak = np.abs(sol.reaction[fixed]).max()
        require(leak <= 1e-8 * np.abs(loads).sum(), f"the loads are not self-equilibrated (reaction {leak:.3g} N "
                "at the rigid-body supports): pass fixed")
    return stress_intensity(layout, material, sol.u, sol.a, tip=tips[0], radius=radius, plane_stress=plane_stress)
