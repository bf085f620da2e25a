"""The XFEM/PD coupled model of the paper's §4, on one lattice, without overlap, for any PD region.

The nodes of the body are PD nodes (the PD region, any node set) or XFE nodes (the rest):

* PD nodes bond to every node in their horizon, XFE nodes included; only the PD node's row
  receives the bond force (Eq. 31).
* The XFE elements are the Q4 elements with an XFE corner; those that also have PD corners are the
  coupling elements Ω2, whose standard rows at the PD corners are zeroed for stiffness and mass
  while their enriched rows are kept (Eqs. 32–37).
* The pre-crack is Heaviside enrichment in the XFE region and removed bonds (PD–PD and PD–XFE) in
  PD; every crack tip must lie in PD (no crack-tip enrichment).

The paper's layout (XFE left of a vertical line, Table 3) is the PD region ``x >= interface_x``.
For speed the PD force is evaluated only on the PD window, the bounding box of the PD nodes grown
by the horizon (the XFE nodes they bond to), and the XFE force on the XFE window, the bounding box
of the XFE elements; the dofs are split at the PD window's first column (see :class:`CoupledModel`).
"""

from __future__ import annotations

import dataclasses
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from scipy import ndimage

from jaxpd.checks import require, require_dtype_enabled, require_model_inputs, require_positive, require_shape
from jaxpd.geometry import Lattice, Segment
from jaxpd.materials import Material, critical_stretch, micromodulus
from jaxpd.model import REGIONS, scale_loads
from jaxpd.pd.bonds import build_family
from jaxpd.pd.breaking import BreakingRule, HardBreaking
from jaxpd.pd.force import PDForce
from jaxpd.schedule import Schedule
from jaxpd.xfem.cut import classify
from jaxpd.xfem.element import q4_stiffness
from jaxpd.xfem.enrichment import Enrichment, build_enrichment
from jaxpd.xfem.enrichment import stiffness_action as xfe_stiffness, xfe_energy
from jaxpd.xfem.mass import lumped_mass
from jaxpd.xfem.model import AbstractLumpedModel, cut_elements
from jaxpd.xfem.slabs import SlabbedXFE, slab_xfe
from jaxpd.xfem.stability import model_critical_dt


def _cut(grid: jnp.ndarray, window: tuple[int, int, int, int]) -> jnp.ndarray:
    r0, r1, c0, c1 = window
    return grid[..., r0:r1, c0:c1]


def _place(field: jnp.ndarray, rows: tuple[int, int], cols: tuple[int, int], shape: tuple[int, int]) -> jnp.ndarray:
    """A ``(2, rows, cols)`` field placed at ``rows``/``cols`` of a ``(2, *shape)`` block, zeros elsewhere
    (no padding at all when it fills the block, as in the paper's layout)."""
    widths = ((0, 0), (rows[0], shape[0] - rows[1]), (cols[0], shape[1] - cols[1]))
    return field if all(w == (0, 0) for w in widths) else jnp.pad(field, widths)


class CoupledModel(AbstractLumpedModel):
    """XFEM far field + PD near field (final).

    Dofs: ``(left (2, ny, c0), right (2, ny, nx − c0), a (capacity, 2))`` (m): the nodal
    displacements split at the PD window's first column ``c0``, and the enriched dofs. The PD force
    reads and writes its window inside ``right`` (all of it in the paper's layout, so no slice and
    no padding: the split measured 3× faster on the CPU than slicing one full grid), the XFE force
    the columns of its window from both blocks.

    **Fields**

    - ``material``.
    - ``pd_box``: static ``(r0, r1, c0, c1)``, the node rows and columns of the PD force's window;
      ``pd``: its :class:`~jaxpd.pd.PDForce` (``rows`` = the PD nodes of the window).
    - ``xfe_box``: static, the same for the XFE elements' corners; ``enrichment`` and
      ``xfe_rows`` (1 on XFE nodes: standard rows kept) live on it; ``element_stiffness`` ``(8, 8)`` (N/m).
    - ``kinds``: ``(ny, nx)`` int8 region id of every node (:data:`~jaxpd.model.REGIONS`).
    - ``mass`` (kg), ``load`` (N), ``free``, ``velocity`` (m/s): triples like the dofs.
    - ``critical_dt``: stable step (s): min of the PD Silling–Askari step and 0.95 × the
      power-iteration estimate of 2/sqrt(λ_max(M⁻¹K)) of the coupled operator.
    - ``schedule``: loads and velocities that vary in time, or None.
    - ``xfe_slabs``: the XFE elements' stiffness action split into column slabs over devices
      (:mod:`jaxpd.xfem.slabs`, set by :func:`jaxpd.shard`), or None on one device.
    """

    material: Material
    pd_box: tuple[int, int, int, int] = eqx.field(static=True)
    xfe_box: tuple[int, int, int, int] = eqx.field(static=True)
    pd: PDForce
    xfe_rows: jnp.ndarray
    element_stiffness: jnp.ndarray
    enrichment: Enrichment
    kinds: jnp.ndarray
    mass: tuple
    load: tuple
    free: tuple
    velocity: tuple
    critical_dt: jnp.ndarray
    schedule: Schedule | None = None
    xfe_slabs: SlabbedXFE | None = None

    @property
    def shape(self) -> tuple[int, int]:
        """Lattice shape ``(ny, nx)``."""
        left, right = self.mass[0], self.mass[1]
        return left.shape[1], left.shape[2] + right.shape[2]

    def _pd_input(self, right):
        r0, r1, c0, c1 = self.pd_box
        return right[:, r0:r1, : c1 - c0]

    def _xfe_input(self, left, right):
        r0, r1, c0, c1 = self.xfe_box
        split = self.pd_box[2]
        parts = [left[:, r0:r1, c0:min(c1, split)], right[:, r0:r1, max(c0, split) - split : max(c1 - split, 0)]]
        parts = [p for p in parts if p.shape[-1]]
        return parts[0] if len(parts) == 1 else jnp.concatenate(parts, axis=-1)

    def _combine(self, k_pd, dofs):
        """K d on the three dof blocks from the PD window's K u (``k_pd``) and the XFE elements."""
        left, right, a = dofs
        window = self._xfe_input(left, right)
        if self.xfe_slabs is None:
            k_x, k_a = xfe_stiffness(window, a, self.element_stiffness, self.enrichment, self.xfe_rows)
        else:
            k_x, k_a = self.xfe_slabs(window, a)
        r0, r1, c0, c1 = self.xfe_box
        split = self.pd_box[2]
        n_left = min(c1, split) - c0 if c0 < split else 0
        k_left = (_place(k_x[:, :, :n_left], (r0, r1), (c0, c0 + n_left), left.shape[1:]) if n_left
                  else jnp.zeros_like(left))
        k_right = _place(k_pd, self.pd_box[:2], (0, self.pd_box[3] - split), right.shape[1:])
        if k_x.shape[-1] > n_left:
            start = max(c0, split) - split
            k_right = k_right + _place(k_x[:, :, n_left:], (r0, r1), (start, c1 - split), right.shape[1:])
        return k_left, k_right, k_a

    def internal_force(self, dofs, history):
        """``(forces, history)``: restoring forces −K d (N) on the three dof blocks, bonds broken first."""
        f_pd, history = self.pd(self._pd_input(dofs[1]), history)
        return jax.tree.map(jnp.negative, self._combine(-f_pd, dofs)), history

    def stiffness(self, dofs, history):
        """K d (N) with the bond state of ``history`` held fixed."""
        return self._combine(-self.pd.frozen(self._pd_input(dofs[1]), history), dofs)

    def elastic_energy(self, dofs, history) -> jnp.ndarray:
        """Elastic energy (J): the PD nodes' share of the window's bond energies plus the XFE
        nodes' share of the element energies (each bond's energy split evenly between its ends,
        each element's between its corners; :func:`~jaxpd.xfem.enrichment.xfe_energy`). The
        coupled K is not symmetric, so ½ dᵀK d would change under a rigid translation; this does
        not (docs/adaptive.md)."""
        bonds = self.pd.energy(self._pd_input(dofs[1]), history, nodes=self.pd.rows)
        window = self._xfe_input(dofs[0], dofs[1])
        return bonds + xfe_energy(window, dofs[2], self.element_stiffness, self.enrichment, self.xfe_rows)

    def damage(self, history) -> jnp.ndarray:
        """Damage φ ``(ny, nx)`` of the PD nodes (0 on XFE nodes)."""
        r0, r1, c0, c1 = self.pd_box
        d = (self.pd.damage(history) * self.pd.rows)[None]
        return _place(d, (r0, r1), (c0, c1), self.shape)[0]

    def n_broken(self, history) -> jnp.ndarray:
        return self.pd.n_broken(history)

    def grid_displacement(self, dofs) -> jnp.ndarray:
        """Nodal displacement ``(..., 2, ny, nx)`` (m): the standard dofs (ψ_i(x_i) = 0, REFERENCE §4)."""
        return jnp.concatenate([dofs[0], dofs[1]], axis=-1)

    def grid_dofs(self, grid):
        """The three dof blocks of a ``(..., 2, ny, nx)`` grid field, enriched dofs 0."""
        split = self.pd_box[2]
        return (grid[..., :split], grid[..., split:],
                jnp.zeros(grid.shape[:-3] + (self.enrichment.capacity, 2), grid.dtype))

    def split_xfe(self, mesh) -> "CoupledModel":
        """This model with its XFE elements' stiffness action split into column slabs over the
        1-D device ``mesh`` (:mod:`jaxpd.xfem.slabs`; the results stay bitwise)."""
        return dataclasses.replace(self, xfe_slabs=slab_xfe(self.element_stiffness, self.enrichment, self.xfe_rows,
                                                            mesh))

    def _scale_elements(self, E):
        model = super()._scale_elements(E)
        if self.xfe_slabs is None:
            return model
        return dataclasses.replace(model, xfe_slabs=self.xfe_slabs.scaled(self._stiffness_ratio(E)))

    def with_parameters(self, *, E=None, s_c=None, G_c=None, load_scale=None) -> "CoupledModel":
        pd, material = self.pd.with_parameters(self.material, E=E, s_c=s_c, G_c=G_c)
        model = self if E is None else self._scale_elements(E)
        model = eqx.tree_at(lambda m: (m.pd, m.material), model, (pd, material))
        return model if load_scale is None else scale_loads(model, load_scale)

    def parameters(self) -> dict:
        return dict(E=self.material.E, s_c=self.pd.s_c, G_c=self.material.G_c)

    def pd_window(self):
        return self.pd, (self.pd_box[0], self.pd_box[2])

    def with_breaking_rule(self, rule, history):
        pd, history = self.pd.with_rule(rule, history)
        return eqx.tree_at(lambda m: m.pd, self, pd), history

    def region(self) -> np.ndarray:
        """Region id per node ``(ny, nx)`` (:data:`jaxpd.model.REGIONS`)."""
        return np.asarray(self.kinds, np.int8)

    def counts(self) -> dict:
        kinds = self.region()
        pd = int(np.isin(kinds, (REGIONS["pd"], REGIONS["coupling_pd"])).sum())
        return dict(n_bonds=int(np.asarray(self.pd.bonds.family).sum()), n_pd_nodes=pd,
                    n_xfe_nodes=int(np.isin(kinds, (REGIONS["xfe"], REGIONS["coupling_xfe"])).sum()),
                    n_cut_elements=cut_elements(self.enrichment))


def _window(lattice: Lattice, rows: tuple[int, int], cols: tuple[int, int]) -> Lattice:
    x0, y0 = lattice.origin
    return Lattice(nx=cols[1] - cols[0], ny=rows[1] - rows[0], dx=lattice.dx, thickness=lattice.thickness,
                   origin=(x0 + cols[0] * lattice.dx, y0 + rows[0] * lattice.dx))


def node_bounds(mask: np.ndarray, grow: int, shape) -> tuple[int, int, int, int]:
    """``(r0, r1, c0, c1)``: the bounding box of ``mask``'s True entries grown by ``grow``, clipped."""
    rows, cols = np.nonzero(mask)
    return (max(0, int(rows.min()) - grow), min(shape[0], int(rows.max()) + 1 + grow),
            max(0, int(cols.min()) - grow), min(shape[1], int(cols.max()) + 1 + grow))


def _pd_nodes(lattice: Lattice, pd_region, body: np.ndarray) -> np.ndarray:
    """The PD nodes: ``pd_region`` as a ``(ny, nx)`` bool mask, or as x >= ``pd_region`` (m, the paper's
    interface), within the body."""
    if np.ndim(pd_region) == 0:
        x, _ = lattice.coordinates()
        return (x >= float(pd_region)) & body
    require_shape("pd_region", pd_region, lattice.shape)
    return np.asarray(pd_region, bool) & body


def element_corners(mask: np.ndarray) -> np.ndarray:
    """Per element ``(ny - 1, nx - 1)``: the values of the node mask at its four corners, stacked first."""
    return np.stack([mask[:-1, :-1], mask[:-1, 1:], mask[1:, 1:], mask[1:, :-1]])


def xfe_elements(body: np.ndarray, pd_nodes: np.ndarray) -> np.ndarray:
    """``(ny - 1, nx - 1)`` bool: the XFE elements of a coupled model, the Q4 elements with all four
    corners in the ``body`` and at least one corner not in ``pd_nodes`` (both ``(ny, nx)`` bool)."""
    return element_corners(body).all(axis=0) & element_corners(body & ~pd_nodes).any(axis=0)


def bonded_to(nodes: np.ndarray, offsets) -> np.ndarray:
    """``(ny, nx)`` bool: the nodes within one bond (any of the half-family ``offsets`` or their
    opposites) of a node of ``nodes``, those included."""
    m = max(max(abs(di), abs(dj)) for di, dj in offsets)
    reach = np.zeros((2 * m + 1, 2 * m + 1), bool)
    reach[m, m] = True
    for di, dj in offsets:
        reach[m + dj, m + di] = reach[m - dj, m - di] = True
    return ndimage.binary_dilation(nodes, structure=reach)


def region_kinds(pd_nodes, xfe_nodes, coupling_elements, bonded_to_xfe) -> np.ndarray:
    """Region ids: coupling XFE = XFE corners of coupling elements, coupling PD = PD nodes bonded to an XFE node."""
    kinds = np.full(pd_nodes.shape, REGIONS["pd"], np.int8)
    kinds[xfe_nodes] = REGIONS["xfe"]
    corner = np.zeros(pd_nodes.shape, bool)
    for dj, di in ((0, 0), (0, 1), (1, 1), (1, 0)):
        corner[dj : dj + coupling_elements.shape[0], di : di + coupling_elements.shape[1]] |= coupling_elements
    kinds[corner & xfe_nodes] = REGIONS["coupling_xfe"]
    kinds[bonded_to_xfe & pd_nodes] = REGIONS["coupling_pd"]
    kinds[~(pd_nodes | xfe_nodes)] = REGIONS["outside"]
    return kinds


def build_coupled_model(
    lattice: Lattice,
    material: Material,
    horizon: float,
    pd_region,
    *,
    cracks: tuple[Segment, ...] = (),
    no_fail: np.ndarray | None = None,
    load: np.ndarray | None = None,
    velocity_bc: tuple[np.ndarray, np.ndarray] | None = None,
    partial_volume: str = "full",
    s_c: float | None = None,
    rule: BreakingRule = HardBreaking(),
    exists: np.ndarray | None = None,
    dtype=jnp.float32,
    power_iterations: int = 200,
) -> tuple[CoupledModel, jnp.ndarray]:
    """Build a :class:`CoupledModel` and its initial bond history.

    **Arguments** as :func:`jaxpd.pd.build_model` (``s_c`` and ``exists`` too), plus ``pd_region``:
    the PD nodes, a ``(ny, nx)`` bool mask, or a number ``interface_x`` (m) for the paper's layout
    (nodes with x >= it are PD, those left of it XFE). ``load`` and ``velocity_bc`` act on the grid dofs.
    """
    dtype = jnp.dtype(dtype)
    if s_c is not None:
        require_positive("s_c", s_c)
    require_model_inputs(lattice.shape, no_fail=no_fail, load=load, velocity_bc=velocity_bc)
    require_dtype_enabled(dtype)
    body = np.ones(lattice.shape, bool) if exists is None else np.asarray(exists, bool)
    require_shape("exists", body, lattice.shape)
    pd_nodes = _pd_nodes(lattice, pd_region, body)
    xfe_nodes = body & ~pd_nodes
    xfe_mask = xfe_elements(body, pd_nodes)
    coupling_elements = xfe_mask & element_corners(pd_nodes).any(axis=0)
    m = int(math.ceil(horizon / lattice.dx - 1e-9))
    require(pd_nodes.sum() > 0 and xfe_mask.sum() >= 1,
            f"pd_region must leave both PD nodes ({int(pd_nodes.sum())}) and XFE elements ({int(xfe_mask.sum())})")
    shape = (2,) + lattice.shape
    # PD: the window of PD nodes and the XFE nodes they bond to
    pd_window = node_bounds(pd_nodes, m, lattice.shape)
    r0, r1, c0, c1 = pd_window
    pd_lattice = _window(lattice, (r0, r1), (c0, c1))
    lo = np.asarray(pd_lattice.origin)
    pd_cracks = tuple(c for c in (crack.clip_box(lo, lo + (pd_lattice.length, pd_lattice.height)) for crack in cracks)
                      if c is not None)
    window_pd = pd_nodes[r0:r1, c0:c1]
    family, intact = build_family(
        pd_lattice, horizon, micromodulus(material, horizon), partial_volume=partial_volume, cracks=pd_cracks,
        no_fail=None if no_fail is None else np.asarray(no_fail)[r0:r1, c0:c1], pd_nodes=window_pd,
        exists=None if exists is None else body[r0:r1, c0:c1], dtype=dtype,
    )
    pd = PDForce(bonds=family, s_c=jnp.asarray(critical_stretch(material, horizon), dtype),
                 horizon=jnp.asarray(horizon, dtype), rows=jnp.asarray(window_pd, dtype), rule=rule)
    if s_c is not None:
        pd, material = pd.with_parameters(material, s_c=s_c)
    # XFE: the elements with an XFE corner, on the window of their corners
    xr0, xr1, xc0, xc1 = node_bounds(xfe_mask, 0, xfe_mask.shape)
    xfe_window = (xr0, xr1 + 1, xc0, xc1 + 1)
    xfe_lattice = _window(lattice, (xr0, xr1 + 1), (xc0, xc1 + 1))
    layout = classify(xfe_lattice, xfe_mask[xr0:xr1, xc0:xc1], list(cracks))
    enrichment = build_enrichment(layout, material, dtype=dtype)
    k_e = jnp.asarray(jax.jit(q4_stiffness, static_argnums=4)(material.E, material.nu, lattice.dx, material.thickness,
                                                               True), dtype)
    xfe_rows = _cut(xfe_nodes, xfe_window)
    m_u, m_a = jax.jit(lumped_mass)(material, lattice.dx, enrichment, jnp.asarray(xfe_rows))
    grid_mass = np.full(lattice.shape, float(material.rho) * lattice.volume)
    window_mass = grid_mass[xr0 : xr1 + 1, xc0 : xc1 + 1]
    window_mass[xfe_rows] = np.asarray(m_u)[xfe_rows]
    mask, vel = velocity_bc if velocity_bc is not None else (np.zeros(shape, bool), np.zeros(shape))
    mask = np.asarray(mask, bool) | ~body[None]  # nodes outside the body stay at rest
    zeros_a = np.zeros((enrichment.capacity, 2), dtype)
    bonded_to_xfe = bonded_to(xfe_nodes, family.offsets)

    def blocks(field, enriched):  # a (2, ny, nx) host field and an enriched block as the three dof blocks
        field = np.asarray(np.broadcast_to(field, shape), dtype)
        return field[:, :, :c0], field[:, :, c0:], enriched

    fields = jax.device_put(dict(  # built and converted on the host: one transfer, nothing to compile
        xfe_rows=np.asarray(xfe_rows, dtype),
        kinds=region_kinds(pd_nodes, xfe_nodes, coupling_elements, bonded_to_xfe),
        mass=blocks(grid_mass, np.broadcast_to(np.asarray(m_a)[:, None], zeros_a.shape).astype(dtype)),
        load=blocks(np.zeros(shape) if load is None else load, zeros_a),
        free=blocks(~mask, np.ones_like(zeros_a)),
        velocity=blocks(np.where(mask, vel, 0.0), zeros_a),
    ))
    model = CoupledModel(material=material, pd_box=pd_window, xfe_box=xfe_window, pd=pd, element_stiffness=k_e,
                         enrichment=enrichment, critical_dt=np.asarray(0.0), **fields)
    history = rule.initial(intact, dtype)
    pd_dt = family.stable_dt(float(material.rho) * lattice.volume)
    rng = np.random.default_rng(0)  # a random start holds the highest mode (host numbers: nothing to compile)
    x0 = jax.device_put(blocks(rng.standard_normal(shape), np.asarray(rng.standard_normal(zeros_a.shape), dtype)))
    power_dt = float(model_critical_dt(model, history, x0, power_iterations))
    return dataclasses.replace(model, critical_dt=np.asarray(min(pd_dt, 0.95 * power_dt))), history
