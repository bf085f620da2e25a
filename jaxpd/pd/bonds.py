"""Peridynamic bonds grouped by lattice offset, on padded, masked arrays.

On a uniform lattice every bond of a node is one of a fixed set of integer offsets
``(di, dj)``. Each bond is stored once, at its owner node, for the half set of offsets with
``di > 0`` or ``di == 0, dj > 0``; its partner is read from a shifted slice of the padded
displacement field, and the reaction is added back through the opposite slice. This turns
gathers into contiguous slices and halves the work (DESIGN.md §3).

Bond arrays live on the *extended* grid ``(ny + 2P, nx + 2P)``, ``P`` = :attr:`BondFamily.halo`:
extended node ``(J, I)`` is lattice node ``(J - P, I - P)``; bonds of halo nodes and bonds whose
partner lies outside the plate are never part of the family.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxpd.checks import require, require_choice, require_positive
from jaxpd.geometry import Lattice, Segment

PARTIAL_VOLUME = ("full", "linear", "exact")

#: The most bond offsets one XLA pass sums. XLA's CPU fusion emitter makes one fusion over many
#: more offsets (40 at δ/Δx = 5) 3–8× slower per bond (docs/performance.md), so the offsets are
#: summed in balanced passes of at most this many, each its own computation.
MAX_OFFSETS_PER_PASS = 24


def offset_passes(n_offsets: int, most: int = MAX_OFFSETS_PER_PASS) -> tuple[range, ...]:
    """Consecutive offset ranges of balanced sizes, at most ``most`` each, covering ``n_offsets``."""
    n_passes = max(1, -(-n_offsets // most))
    edges = [round(k * n_offsets / n_passes) for k in range(n_passes + 1)]
    return tuple(range(a, b) for a, b in zip(edges[:-1], edges[1:]))


def volume_factor(length: np.ndarray, horizon: float, dx: float, mode: str) -> np.ndarray:
    """Fraction β of the partner cell's volume inside the horizon (dimensionless)."""
    if mode == "full":
        return np.ones_like(length)
    if mode == "linear":
        return np.clip((horizon + 0.5 * dx - length) / dx, 0.0, 1.0)
    return np.array([_exact_fraction(float(r), horizon, dx) for r in length])


def _exact_fraction(r: float, horizon: float, dx: float, samples: int = 64) -> float:
    """Area fraction of a cell at distance ``r`` (along a lattice direction) inside the horizon.

    The cell is sampled on a ``samples``² grid; the offset direction does not matter to the
    accuracy needed here, so the cell is placed on the x axis.
    """
    g = (np.arange(samples) + 0.5) / samples - 0.5
    gx, gy = np.meshgrid(r + g * dx, g * dx)
    return float(np.mean(gx**2 + gy**2 <= horizon**2))


def half_offsets(horizon: float, dx: float, partial_volume: str = "full") -> list[tuple[int, int]]:
    """Integer offsets ``(di, dj)`` of one half of the family, ``di > 0`` or ``di == 0 < dj``.

    ``full`` keeps ``|ξ| <= δ`` (with a 1e-10 Δx tolerance); ``linear``/``exact`` keep
    partners whose cell reaches into the horizon, ``|ξ| < δ + Δx/2``.
    """
    reach = horizon + 1e-10 * dx if partial_volume == "full" else horizon + 0.5 * dx - 1e-10 * dx
    m = int(math.ceil(reach / dx))
    out = []
    for di in range(0, m + 1):
        for dj in range(-m, m + 1):
            if (di > 0 or dj > 0) and math.hypot(di, dj) * dx <= reach:
                out.append((di, dj))
    return out


class BondFamily(eqx.Module):
    """The bonds of a lattice, grouped by offset.

    **Fields**

    - ``offsets``: static tuple of ``n_off`` integer offsets ``(di, dj)`` (half the family).
    - ``halo``: static padding width P (nodes).
    - ``unit``: ``(n_off, 2)`` reference unit vectors e.
    - ``length``: ``(n_off,)`` reference lengths |ξ| (m).
    - ``stiffness``: ``(n_off,)`` bond coefficients c0 V_k V_j β (N); the bond force is
      ``stiffness * s`` along e.
    - ``family``: ``(n_off, ny + 2P, nx + 2P)`` bool, the bond exists (both ends in the plate).
    - ``breakable``: same shape, bool, the bond may break (neither end in a no-fail zone).
    - ``periodic_y``: static; the lattice wraps around in y (bonds cross the top/bottom edge).
    """

    offsets: tuple[tuple[int, int], ...] = eqx.field(static=True)
    halo: int = eqx.field(static=True)
    unit: jnp.ndarray
    length: jnp.ndarray
    stiffness: jnp.ndarray
    family: jnp.ndarray
    breakable: jnp.ndarray
    periodic_y: bool = eqx.field(static=True, default=False)

    @property
    def n_offsets(self) -> int:
        return len(self.offsets)

    def fold(self, step, carry, outputs=None) -> tuple[object, object]:
        """Fold ``carry, y_n = step(n, carry)`` over the offsets in order; returns ``(carry, ys)``,
        ``ys`` the ``y_n`` stacked over offsets (None when ``step`` returns None for ``y_n``).

        The offsets go in :func:`offset_passes`; with more than one pass each runs as a
        ``lax.cond`` branch, which keeps its fusion apart from the others' (XLA inlines nested
        jits and drops optimisation barriers on the CPU). The condition, a positive bond
        length, always holds; the other branch returns ``carry`` and, for ``ys``, the slices of
        ``outputs`` (an ``(n_off, ...)`` pytree, e.g. the history a step would have replaced).
        The arithmetic and its order are those of one loop over the offsets.
        """
        passes = offset_passes(self.n_offsets, MAX_OFFSETS_PER_PASS)

        def run(carry, offsets):
            ys = []
            for n in offsets:
                carry, y = step(n, carry)
                ys.append(y)
            return carry, (None if ys[0] is None else jax.tree.map(lambda *a: jnp.stack(a), *ys))

        if len(passes) == 1:
            return run(carry, passes[0])
        always = self.length[0] > 0
        done = []
        for offsets in passes:
            def keep(carry, offsets=offsets):
                kept = None if outputs is None else jax.tree.map(lambda a: a[offsets.start:offsets.stop], outputs)
                return carry, kept
            carry, ys = jax.lax.cond(always, lambda c, offsets=offsets: run(c, offsets), keep, carry)
            done.append(ys)
        return carry, (None if done[0] is None else jax.tree.map(lambda *a: jnp.concatenate(a), *done))

    def interior(self, field: jnp.ndarray, di: int = 0, dj: int = 0) -> jnp.ndarray:
        """The ``(..., ny, nx)`` window of an extended-grid field, shifted by ``(di, dj)``."""
        p = self.halo
        ny, nx = field.shape[-2] - 2 * p, field.shape[-1] - 2 * p
        return field[..., p + dj : p + dj + ny, p + di : p + di + nx]

    def pad(self, u: jnp.ndarray) -> jnp.ndarray:
        """Pad a ``(2, ny, nx)`` field by 2P on each side (zeros, or wrapped in y if periodic)."""
        q = 2 * self.halo
        if self.periodic_y:
            u = jnp.pad(u, ((0, 0), (q, q), (0, 0)), mode="wrap")
            return jnp.pad(u, ((0, 0), (0, 0), (q, q)))
        return jnp.pad(u, ((0, 0), (q, q), (q, q)))

    def reaction(self, field: jnp.ndarray, di: int, dj: int) -> jnp.ndarray:
        """Per-bond ``field`` on the extended grid, gathered at the bonds' partners ``(..., ny, nx)``."""
        if self.periodic_y:
            p = self.halo
            ny = field.shape[-2] - 2 * p
            rows = field[..., p : p + ny, :]
            widths = [(0, 0)] * (field.ndim - 2) + [(p, p), (0, 0)]
            field = (np.pad if isinstance(field, np.ndarray) else jnp.pad)(rows, widths, mode="wrap")
        return self.interior(field, -di, -dj)

    def ends(self, field: jnp.ndarray, n: int) -> tuple[jnp.ndarray, jnp.ndarray]:
        """``(at_k, at_j)``: a field padded by :meth:`pad` ``(C, ny + 4P, nx + 4P)`` at every
        extended node k and at its offset-``n`` partner j = k + ξ, each ``(C, ny + 2P, nx + 2P)``."""
        p = self.halo
        di, dj = self.offsets[n]
        ne_y, ne_x = field.shape[1] - 2 * p, field.shape[2] - 2 * p
        return field[:, p : p + ne_y, p : p + ne_x], field[:, p + dj : p + dj + ne_y, p + di : p + di + ne_x]

    def stretch(self, u: jnp.ndarray, n: int) -> jnp.ndarray:
        """Linearised stretch s = e·(u_j − u_k)/|ξ| of offset ``n`` at every extended node.

        ``u`` is the displacement padded by :meth:`pad`, shape ``(2, ny + 4P, nx + 4P)`` (m).
        """
        uk, uj = self.ends(u, n)
        e = self.unit[n]
        return (e[0] * (uj[0] - uk[0]) + e[1] * (uj[1] - uk[1])) / self.length[n]

    def stable_dt(self, nodal_mass: float) -> float:
        """Silling–Askari stable step sqrt(2 m / Σ_j k_j/|ξ_j|) over the full family (s), host float.

        ``nodal_mass``: ρV of a node (kg); the sum runs over both ends' offsets.
        """
        spring = 2.0 * float(jnp.sum(self.stiffness / self.length))
        return float(np.sqrt(2.0 * nodal_mass / spring))

    def n_family(self) -> jnp.ndarray:
        """Number of family bonds of every node, ``(ny, nx)``."""
        return self.count(self.family)

    def bonded(self) -> np.ndarray:
        """``(ny, nx)`` bool, host: the nodes with a family bond at either end (``n_family() > 0``,
        without compiling anything)."""
        family = np.asarray(self.family)
        ends = (self.interior(family[n]) | self.reaction(family[n], di, dj) for n, (di, dj) in enumerate(self.offsets))
        return np.logical_or.reduce(list(ends))

    def count(self, weights: jnp.ndarray) -> jnp.ndarray:
        """Sum over both ends of per-bond weights ``(n_off, ny+2P, nx+2P)``, per node ``(ny, nx)``.

        The per-offset weights are taken with ``jnp.split`` rather than indexing, whose transpose
        would build one full ``(n_off, ny+2P, nx+2P)`` cotangent per offset: this keeps the
        reverse-mode memory of the damage observable at a few bond arrays.
        """
        parts = jnp.split(weights.astype(self.stiffness.dtype), self.n_offsets)

        def add(n, total):
            di, dj = self.offsets[n]
            return total + self.interior(parts[n][0]) + self.reaction(parts[n][0], di, dj), None

        return self.fold(add, jnp.zeros_like(self.interior(parts[0][0])))[0]


def build_family(
    lattice: Lattice,
    horizon: float,
    micromodulus,
    *,
    partial_volume: str = "full",
    cracks: tuple[Segment, ...] = (),
    no_fail: np.ndarray | None = None,
    exists: np.ndarray | None = None,
    pd_nodes: np.ndarray | None = None,
    periodic_y: bool = False,
    dtype=jnp.float32,
) -> tuple[BondFamily, np.ndarray]:
    """Build the bond family of ``lattice`` and the initially intact bonds.

    **Arguments**

    - ``horizon``: δ (m), at least Δx.
    - ``micromodulus``: c0 (N/m⁶), scalar (array or float).
    - ``partial_volume``: ``"full"`` (the paper's), ``"linear"`` or ``"exact"`` volume correction.
    - ``cracks``: pre-cracks; every bond crossing one starts broken.
    - ``no_fail``: ``(ny, nx)`` bool, nodes whose bonds never break.
    - ``exists``: ``(ny, nx)`` bool, nodes that take part in bonds (default: all). Bonds need
      both ends to exist.
    - ``pd_nodes``: ``(ny, nx)`` bool, PD nodes (default: all). A bond needs at least one PD end;
      the others (XFE nodes of a coupled model) only lend their displacement.
    - ``periodic_y``: wrap the lattice around in y (for verification strips).

    **Returns** ``(family, alive0)`` with ``alive0`` the ``(n_off, ny+2P, nx+2P)`` bool intact
    mask at t = 0 (family minus bonds crossing a pre-crack).
    """
    require_positive("horizon", horizon, "m")
    require(horizon >= lattice.dx * (1 - 1e-9), f"horizon must be >= dx = {lattice.dx} m, got {horizon}")
    require_choice("partial_volume", partial_volume, PARTIAL_VOLUME)
    for crack in cracks:
        crack.check_inside(lattice)
    offsets = half_offsets(horizon, lattice.dx, partial_volume)
    p = max(max(abs(di), abs(dj)) for di, dj in offsets)
    ny, nx = lattice.shape
    node_exists = np.ones(lattice.shape, bool) if exists is None else np.asarray(exists, bool)
    node_no_fail = np.zeros(lattice.shape, bool) if no_fail is None else np.asarray(no_fail, bool)

    def extend(a):  # pad by 2P: zeros, or wrapped in y for a periodic lattice
        if periodic_y:
            a = np.pad(a, ((2 * p, 2 * p), (0, 0)), mode="wrap")
            return np.pad(a, ((0, 0), (2 * p, 2 * p)))
        return np.pad(a, 2 * p)

    node_pd = np.ones(lattice.shape, bool) if pd_nodes is None else np.asarray(pd_nodes, bool)
    ext, ext_nf, ext_pd = extend(node_exists), extend(node_no_fail), extend(node_pd)
    owner = np.pad(node_exists, p)  # bonds are owned by lattice nodes only, never by halo nodes
    xs = lattice.origin[0] + (np.arange(nx + 2 * p) - p + 0.5) * lattice.dx
    ys = lattice.origin[1] + (np.arange(ny + 2 * p) - p + 0.5) * lattice.dx
    gx, gy = np.meshgrid(xs, ys)
    pts = np.stack([gx, gy], axis=-1)

    def window(a, di, dj):
        return a[p + dj : p + dj + ny + 2 * p, p + di : p + di + nx + 2 * p]

    family, breakable, alive = [], [], []
    for di, dj in offsets:
        fam = owner & window(ext, di, dj) & (window(ext_pd, 0, 0) | window(ext_pd, di, dj))
        brk = fam & ~window(ext_nf, 0, 0) & ~window(ext_nf, di, dj)
        cut = np.zeros_like(fam)
        partner = pts + np.array([di, dj]) * lattice.dx
        for crack in cracks:
            cut |= crack.crosses(pts, partner)
        family.append(fam)
        breakable.append(brk)
        alive.append(fam & ~cut)
    off = np.array(offsets, float)
    length = np.hypot(off[:, 0], off[:, 1]) * lattice.dx
    beta = volume_factor(length, horizon, lattice.dx, partial_volume)
    volume = lattice.volume
    fam = BondFamily(
        offsets=tuple(offsets),
        halo=p,
        unit=np.asarray(off * lattice.dx / length[:, None], dtype),
        length=np.asarray(length, dtype),
        stiffness=np.asarray(micromodulus, dtype) * np.asarray(volume * volume * beta, dtype),
        family=np.stack(family),
        breakable=np.stack(breakable),
        periodic_y=periodic_y,
    )
    fam = jax.device_put(fam)  # one transfer, no compile (the dtype conversions and products above are on the host)
    return fam, np.stack(alive)
