"""The host side of an adaptive run: where PD is, rebuilt between chunks of the jitted loop.

:class:`AdaptiveDivision` builds the first :class:`~jaxpd.adaptive.AdaptiveModel` and, at each
switch (every ``switch_every`` steps, called by the runner), follows the tips, converts the wake,
recomputes the PD region, and rebuilds the model's arrays at their fixed capacities, so the next
chunk runs the same compiled program. The state is carried over:

* expansion (XFE → PD): ahead of a tip the field is continuous, so the nodes keep their
  displacement and velocity (docs/adaptive.md);
* contraction (PD → XFE): elements far behind every tip that the crack crosses once become
  Heaviside-cut XFE elements (:class:`~jaxpd.adaptive.wake.Wake`); the nodes keep their
  displacement and velocity, and the Heaviside rows of newly cut elements get the jump across
  the path (:func:`~jaxpd.adaptive.cuts.jump_dofs`), so the opening is kept; rows that already
  existed keep their values; bonds are never restored;
* the acceleration (and the breaking of the new PD nodes' bonds) is left to the next
  chunk: its first step, of size zero, recomputes them with the new operator
  (:func:`~jaxpd.solve.simulate` with ``restart=True``), in the same compiled program.

The XFE elements take the bulk stiffness of the PD lattice's bonds (:func:`lattice_stiffness`),
so PD and XFE carry a wave alike and a node that switches sides meets the same medium.
"""

from __future__ import annotations

import copy
import dataclasses
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxpd.adaptive.cuts import fit_plane, jump_dofs, key_positions, path_layout
from jaxpd.adaptive.model import AdaptiveModel
from jaxpd.adaptive.region import mark_disc, pd_region
from jaxpd.adaptive.slots import SlotHistory, build_slots, directions
from jaxpd.adaptive.tracks import CrackTracks
from jaxpd.adaptive.edges import BondGraph
from jaxpd.adaptive.wake import Wake
from jaxpd.arrays import to_host
from jaxpd.checks import require, require_positive
from jaxpd.coupling.model import bonded_to, element_corners, region_kinds, xfe_elements
from jaxpd.geometry import Lattice
from jaxpd.materials import Material, critical_stretch, micromodulus
from jaxpd.pd.bonds import build_family, half_offsets, volume_factor
from jaxpd.pd.breaking import BreakingRule, HardBreaking
from jaxpd.pd.force import PDForce
from jaxpd.xfem.basis import element_nodes
from jaxpd.xfem.element import q4_stiffness
from jaxpd.xfem.cut import signed_distance
from jaxpd.xfem.enrichment import ElementCache, build_enrichment
from jaxpd.xfem.mass import lumped_mass
from jaxpd.xfem.stability import model_critical_dt


@dataclasses.dataclass(frozen=True)
class AdaptiveOptions:
    """How an adaptive run divides the plate (lengths in m; None: the default).

    - ``margin``: PD radius around each tip (default 3 δ); ``wake``: elements farther than this
      from every tip go back to XFE (default ``margin`` + 2 δ); ``tube``: PD radius around the
      cracked nodes the converted wake does not hold (default δ).
    - ``pd_capacity``: PD nodes the model can hold (default: two squares of what one tip needs,
      ``(2 margin + wake)/Δx + 2P + 4`` nodes on a side, P the horizon in nodes, for the tips of
      branched cracks, junctions and stray damage; at most the body's nodes).
    - ``switch_every``: steps between switches (default: the dump interval / 4), counted from each
      dump: a dump interval that is not a multiple of it adds a switch at every dump.
    - ``element_capacity``: Heaviside-enriched elements the model can hold (default: twice the
      lattice's rows plus columns, plus the pre-cracks').
    - ``lattice_stiffness``: the XFE elements take the bulk stiffness of the PD lattice's bonds
      (:func:`lattice_stiffness`, e.g. 0.974 E for δ = 4Δx with full volumes), so both parts carry
      a wave alike and a switch keeps the energy; False: the material's E, as the static coupled
      model.
    """

    margin: float | None = None
    wake: float | None = None
    tube: float | None = None
    pd_capacity: int | None = None
    switch_every: int | None = None
    element_capacity: int | None = None
    lattice_stiffness: bool = True

    def __post_init__(self):
        for name in ("margin", "wake", "tube"):
            value = getattr(self, name)
            if value is not None:
                require(np.ndim(value) == 0, f"{name} must be a number > 0, got {value!r}")
                require_positive(name, value, "m")
        for name in ("pd_capacity", "switch_every", "element_capacity"):
            value = getattr(self, name)
            require(value is None or (isinstance(value, int) and value >= 1),
                    f"{name} must be an integer >= 1, got {value!r}")
        require(isinstance(self.lattice_stiffness, bool), f"lattice_stiffness must be true or false, got "
                f"{self.lattice_stiffness!r}")


def lattice_stiffness(horizon: float, dx: float, partial_volume: str) -> float:
    """C11 of the PD bonds of an interior lattice node under a uniform strain, over the
    continuum's E/(1 − ν²) = 9E/8 (plane stress, ν = 1/3): how much stiffer the discrete family is
    than the micromodulus assumes (dimensionless; < 1 when it is softer; REFERENCE.md §1 gives
    0.9743 for full volumes at δ = 4Δx). ``horizon``, ``dx`` in m.

    Closed form, in float64: under u = (εx, 0) a bond along the unit vector e has the linearised
    stretch s = ε e_x², so a node's half family stores Σ ½ c0 V² β |ξ| s² (its share of the
    bonds), against ½ (9E/8) ε² V in the continuum. With c0 = 9E/(π t δ³) and V = t Δx², E and
    t cancel: the ratio is 8 Δx² / (π δ³) Σ β |ξ| e_x⁴ over the half family.
    """
    off = np.asarray(half_offsets(horizon, dx, partial_volume), float)
    length = np.hypot(off[:, 0], off[:, 1]) * dx
    beta = volume_factor(length, horizon, dx, partial_volume)
    e_x = off[:, 0] * dx / length
    return float(8.0 * dx * dx / (math.pi * horizon**3) * np.sum(beta * length * e_x**4))


@jax.jit
def _bond_state(force: PDForce, history):
    """``(lattice, damage, intact)`` of a bond ``history``, a :class:`SlotHistory` (merged) or a
    whole lattice's: the lattice history ``(n_off, ny+2P, nx+2P)`` (it stays on the device, for
    the slots of a move), the damage ``(ny, nx)`` and the intact bonds (weight at least 1/2, family
    only), bool: what the bond graph reads, a quarter of the weights' bytes to move to the host.
    One program, so a switch merges the slots once."""
    lattice = history.merged() if isinstance(history, SlotHistory) else history
    return lattice, force.damage(lattice), force.weights(lattice) >= 0.5


_moved_history = jax.jit(SlotHistory.moved)


def _nearest(x: np.ndarray, y: np.ndarray, nodes: np.ndarray, point: np.ndarray, guess: float) -> float:
    """Distance (m) from ``point`` ``(2,)`` (m) to the nearest of the ``nodes`` ``(ny, nx)`` (at
    least one True; coordinates ``x``, ``y`` ``(ny, nx)`` in m), looked for in squares around the
    point from half-width ``guess`` (m) up, doubled until the nearest node found lies within the
    square's inscribed circle."""
    reach = guess
    while True:
        near = nodes & (np.abs(x - point[0]) <= reach) & (np.abs(y - point[1]) <= reach)
        if near.any():
            distance = float(np.min(np.hypot(x[near] - point[0], y[near] - point[1])))
            if distance <= reach:
                return distance
        reach *= 2


class AdaptiveDivision:
    """The host state of one adaptive run (see the module docstring).

    Built by :func:`jaxpd.problem.discretise` for ``model = "adaptive"``. ``cracks``: every
    pre-crack as its segments; ``tracked``: which of them grow (their tips are followed);
    ``load``, ``velocity_bc``: grid patterns as for :func:`~jaxpd.coupling.build_coupled_model`.
    """

    def __init__(self, lattice: Lattice, material: Material, horizon: float, *, cracks, tracked, body, no_fail,
                 load, velocity_bc, partial_volume: str, s_c, rule: BreakingRule = HardBreaking(), dtype,
                 options: AdaptiveOptions):
        self.lattice, self.material, self.horizon, self.rule = lattice, material, float(horizon), rule
        self.dtype = jnp.dtype(dtype)
        self.body = np.asarray(body, bool)
        dx = lattice.dx
        margin = options.margin or 3 * horizon
        self.margin, self.tube = margin, options.tube or horizon
        self.wake_radius = options.wake or margin + 2 * horizon
        require(self.wake_radius > self.margin, f"wake ({self.wake_radius:g} m) must exceed margin ({self.margin:g} m): the wake "
                "is converted behind the PD disc of each tip")
        self.junction_radius = horizon + 2 * dx
        self._switch_every = options.switch_every
        self.switch_every = 1
        family, alive = build_family(lattice, horizon, micromodulus(material, horizon), partial_volume=partial_volume,
                                     cracks=tuple(s for c in cracks for s in c), no_fail=no_fail,
                                     exists=None if self.body.all() else self.body, dtype=self.dtype)
        self.family = family
        self._family, self._breakable = np.asarray(family.family), np.asarray(family.breakable)
        p = family.halo
        side = int(math.ceil((2 * margin + self.wake_radius) / dx)) + 2 * p + 4
        self.pd_capacity = options.pd_capacity or min(2 * side * side, int(self.body.sum()))
        self.s_c = jnp.asarray(critical_stretch(material, horizon) if s_c is None else s_c, self.dtype)
        self.wake = Wake(lattice)
        for c in cracks:
            self.wake.add_exact([s.start for s in c] + [c[-1].end])
        self.tracks = CrackTracks([c for c, t in zip(cracks, tracked) if t], lattice)
        precut = sum(int(np.ceil(np.hypot(*np.subtract(s.end, s.start)) / dx)) * 2 for c in cracks for s in c)
        self.element_capacity = options.element_capacity or precut + 2 * (lattice.nx + lattice.ny)
        self.dof_capacity = 2 * self.element_capacity + 8
        shape = (2,) + lattice.shape
        mask, vel = velocity_bc if velocity_bc is not None else (np.zeros(shape, bool), np.zeros(shape))
        mask = np.asarray(mask, bool) | ~self.body[None]
        zeros_a = np.zeros((self.dof_capacity, 2), self.dtype)
        grid = lambda f: np.asarray(np.broadcast_to(f, shape), self.dtype)  # noqa: E731
        self.load, self.free, self.velocity = jax.device_put((  # converted on the host: nothing to compile
            (grid(np.zeros(shape) if load is None else load), zeros_a), (grid(~mask), np.ones_like(zeros_a)),
            (grid(np.where(mask, vel, 0.0)), zeros_a)))
        scale = lattice_stiffness(horizon, dx, partial_volume) if options.lattice_stiffness else 1.0
        self.xfe_material = eqx.tree_at(lambda m: m.E, material, np.asarray(float(material.E) * scale))
        self.k_e = jnp.asarray(jax.jit(q4_stiffness, static_argnums=4)(self.xfe_material.E, material.nu, dx,
                                                                       material.thickness, True), self.dtype)
        self._mass = jax.jit(lumped_mass)
        self._elements = ElementCache()  # Heaviside element stiffness and mass, kept over switches
        whole = PDForce(bonds=family, s_c=self.s_c, horizon=jnp.asarray(self.horizon, self.dtype),
                        rows=jax.device_put(np.ones(lattice.shape, self.dtype)), rule=rule)
        lattice_history = rule.initial(alive, self.dtype)
        shape = (self.pd_capacity, len(directions(family.offsets)[0]))  # the slots of a model's history
        no_slots = SlotHistory(lattice_history, np.full(shape, np.asarray(rule.broken(self.dtype))),
                               np.full(shape, lattice_history.size, np.int32))  # all padded: merged, the lattice's
        self.pd = self._divide(whole, no_slots)[0]  # the bond state's program then serves every switch
        self.model, self.layout = self._assemble(self.pd, critical_dt=np.asarray(0.0))
        self.wake.renamed.clear()  # the first layout has every path under its final id
        self.history0 = self.model.slotted(lattice_history)
        stable_dt = self._stable_dt(self.model, self.history0)
        self.model = dataclasses.replace(self.model, critical_dt=np.asarray(stable_dt))
        self.events: list[dict] = []
        self._first_pd, self._last_step, self._end_step = int(self.pd.sum()), 0, 0
        self.transfer_rows = self.transfer_bonds = None
        self._programs = set()
        self._snapshot(self.model)

    def stepped(self, n_steps: int, model: AdaptiveModel, state) -> None:
        """Note a chunk of ``n_steps`` steps of ``(model, state)``. The run's compiled stepping
        programs are the distinct chunk signatures (steps, pytree structure, leaf shapes and
        dtypes: what ``jax.jit`` keys its cache on), reported as ``stepping_programs``; the chunk's
        last step ends the region's time in :meth:`report`."""
        self._end_step = int(state.step) + n_steps
        leaves, structure = jax.tree.flatten((model, state))
        avals = tuple((np.shape(x), str(getattr(x, "dtype", type(x).__name__)),
                       bool(getattr(x, "weak_type", isinstance(x, (int, float))))) for x in leaves)
        self._programs.add((n_steps, structure, avals))

    @property
    def last_switch_step(self) -> int:
        """The step of the last switch (0 before the first)."""
        return self._last_step

    def start(self, dump_every: int, model: AdaptiveModel) -> None:
        """Take the run's dump interval (steps; the default switch interval is a quarter of it)
        and its first model (with the run's load schedule); :meth:`reset` comes back here."""
        self.switch_every = self._switch_every or max(1, dump_every // 4)
        self.model = model
        self._snapshot(model)

    def _snapshot(self, model: AdaptiveModel) -> None:
        """Keep the division as it is now, with ``model`` as the first one, for :meth:`reset`."""
        self._fresh = (copy.deepcopy(self.wake), copy.deepcopy(self.tracks), self.pd, self.layout, model)

    def reset(self, model: AdaptiveModel | None = None) -> AdaptiveModel:
        """Go back to the start of the run (region, wake, tip tracks, switch log), so the same
        simulation can run again; returns the first model. ``model``: a first model other than
        the run's own, e.g. ``sim.model.with_parameters(s_c=...)`` or with another breaking rule;
        every model the division builds then takes its critical stretch, material (G_c) and
        breaking rule. Its other parameters (E, loads) must be the run's own."""
        wake, tracks, pd, layout, first = self._fresh
        model = first if model is None else model
        same = isinstance(model, AdaptiveModel) and float(model.material.E) == float(first.material.E) and all(
            np.array_equal(to_host(a), to_host(b)) for a, b in zip(model.load, first.load))
        require(same, "an adaptive run restarts from its own first model, with only its s_c, G_c or breaking rule "
                "changed (not E or the loads)")
        self.wake, self.tracks, self.pd, self.layout = copy.deepcopy(wake), copy.deepcopy(tracks), pd, layout
        self.s_c, self.material, self.rule = model.s_c, model.material, model.rule
        self.model, self.events, self._programs = model, [], set()
        self.transfer_rows = self.transfer_bonds = None
        self._last_step = self._end_step = 0
        return model

    # -- dividing -------------------------------------------------------------------------------
    def _bonds(self, force: PDForce, history):
        """``(damage (ny, nx), sides, lattice)`` of the bond ``history`` (:func:`_bond_state`): the
        damage map, the :class:`~jaxpd.adaptive.edges.BondGraph` with the converted elements'
        edges as converted, and the lattice history (device)."""
        lattice, damage, intact = _bond_state(force, history)
        damage, intact = np.asarray(to_host(damage)), np.asarray(to_host(intact))
        sides = BondGraph(intact, self.family.offsets, self.family.halo, self.body)
        sides.fix(self.wake.cut)
        return damage, sides, lattice

    def _divide(self, force: PDForce, history):
        """``(pd (ny, nx), converted, sides, lattice)`` from the bond ``history``: the tips
        followed, the wake converted, the PD region; ``converted``: whether the wake grew;
        ``sides``, ``lattice``: :meth:`_bonds`' of the bonds now."""
        damage, sides, lattice = self._bonds(force, history)
        self.tracks.update(damage)
        near = np.zeros(self.lattice.shape, bool)  # no conversion near a tip or a branch point
        for point in self.tracks.tips:
            mark_disc(near, self.lattice, point, self.wake_radius)
        for point in self.tracks.junctions:
            mark_disc(near, self.lattice, point, self.junction_radius)
        zone = element_corners(self.body & ~near).all(axis=0)
        candidates = zone & (sides.element_cuts() > 0)
        converted = self.wake.convert(candidates, sides)
        hold = np.zeros(self.lattice.shape, bool)
        inside = element_corners(self.body).all(axis=0)
        for j, i in self.wake.crossed(candidates, sides) + self.wake.beyond_ends():
            if inside[j, i]:  # a tip, a branch, a fragment, an open end: not converted
                hold[j:j + 2, i:i + 2] = True
        pd = pd_region(self.lattice, self.body, self.tracks, damage, self.wake.nodes(), hold, margin=self.margin,
                       tube=self.tube, junction_radius=self.junction_radius)
        return pd, converted, sides, lattice

    def _assemble(self, pd: np.ndarray, critical_dt):
        """``(model, layout)`` for the PD nodes ``pd`` ``(ny, nx)`` and the converted wake."""
        lat = self.lattice
        xfe_nodes = self.body & ~pd
        elements = xfe_elements(self.body, pd)
        layout = path_layout(lat, elements, self.wake.pieces())
        require(len(layout.elements) <= self.element_capacity and layout.n_rows <= self.dof_capacity,
                f"the adaptive model's enriched blocks are full ({len(layout.elements)} cut elements for "
                f"{self.element_capacity}, {layout.n_rows} enriched rows for {self.dof_capacity}): raise "
                "element_capacity")
        enrichment = build_enrichment(layout, self.xfe_material, capacity=self.dof_capacity,
                                      element_capacity=self.element_capacity, tip_element_capacity=0, dtype=self.dtype,
                                      element_cache=self._elements)
        xfe_rows = jax.device_put(xfe_nodes.astype(self.dtype))
        m_u, m_a = (np.asarray(m) for m in self._mass(self.material, lat.dx, enrichment, xfe_rows))
        grid_mass = np.where(xfe_nodes, m_u, float(self.material.rho) * lat.volume)
        *slots, slot_pass = build_slots(pd, self._family, self._breakable, self.family.offsets, self.family.halo,
                                        self.pd_capacity)
        coupling = elements & element_corners(pd).any(axis=0)
        kinds = region_kinds(pd, xfe_nodes, coupling, bonded_to(xfe_nodes, self.family.offsets))
        mass = (np.broadcast_to(grid_mass, (2,) + lat.shape).astype(self.dtype),
                np.broadcast_to(m_a[:, None], (self.dof_capacity, 2)).astype(self.dtype))
        arrays = jax.device_put((slots, np.asarray(slot_pass, np.int32), kinds, mass,
                                 np.asarray(self.horizon, self.dtype)))  # one transfer
        (nodes, partners, stores, breakable), slot_pass, kinds, mass, horizon = arrays
        schedule = getattr(getattr(self, "model", None), "schedule", None)
        model = AdaptiveModel(
            material=self.material, bonds=self.family, s_c=self.s_c, horizon=horizon, slot_nodes=nodes,
            slot_partners=partners, slot_stores=stores, slot_breakable=breakable, slot_pass=slot_pass,
            xfe_rows=xfe_rows, element_stiffness=self.k_e, enrichment=enrichment, kinds=kinds, mass=mass,
            load=self.load, free=self.free, velocity=self.velocity, critical_dt=critical_dt, rule=self.rule,
            schedule=schedule)
        return model, layout

    def _stable_dt(self, model: AdaptiveModel, history) -> float:
        """min(Silling–Askari PD step, 0.95 × the power-iteration limit of the first layout) (s)."""
        pd_dt = self.family.stable_dt(float(self.material.rho) * self.lattice.volume)
        rng = np.random.default_rng(0)
        x0 = jax.device_put(tuple(np.asarray(rng.standard_normal(m.shape), self.dtype) for m in model.mass))
        fixed = dataclasses.replace(model, fixed_pass=int(model.slot_pass))  # one pass to compile
        power = float(model_critical_dt(fixed, history, x0, 200))
        return min(pd_dt, 0.95 * power)

    # -- switching ------------------------------------------------------------------------------
    def switch(self, model: AdaptiveModel, state):
        """``(model, state)`` after following the tips in ``state``: the same ones when the
        region stays, else the rebuilt model and the carried-over state (module docstring)."""
        old = self.pd
        self._last_step = int(state.step)
        pd, converted, sides, lattice = self._divide(model.pd_window()[0], state.bonds)
        if not converted and np.array_equal(pd, old):
            return model, state
        return self.move(model, state, pd, sides, lattice=lattice, tip_clearance_m=self._clearance(old))

    def move(self, model: AdaptiveModel, state, pd: np.ndarray, sides=None, *, lattice=None, **facts):
        """``(model, state)`` with the PD nodes ``pd`` ``(ny, nx)`` bool and the wake as it is: the
        model rebuilt and the state carried over (module docstring), the switch logged with
        ``facts``. ``sides``: the :class:`~jaxpd.adaptive.edges.BondGraph` of ``state`` (built
        when new Heaviside rows need it); ``lattice``: the state's lattice history, if the caller
        has it (:meth:`_bonds`; else merged again). The state's acceleration is still the old
        model's: step it with ``simulate(..., restart=True)``, whose first, zero-size step
        recomputes it."""
        old = self.pd
        new, layout = self._assemble(pd, model.critical_dt)
        if sides is None:
            _, sides, lattice = self._bonds(model.pd_window()[0], state.bonds)
        before = to_host(state.u[0])
        state, fresh = self._carry(layout, state, sides, model, new, lattice)
        if fresh:
            facts["opening_gap"] = self._opening_gap(layout, before, to_host(state.u[1]), sides, fresh)
        self.events.append(dict(step=int(state.step), time_s=float(state.t), to_pd=int((pd & ~old).sum()),
                                to_xfe=int((old & ~pd).sum()), n_pd_nodes=int(pd.sum()),
                                n_cut_elements=len(layout.elements), **facts))
        self.pd, self.layout, self.model = pd, layout, new
        return new, state

    def report(self) -> dict:
        """JSON-ready facts of the run so far: every switch (step, time, nodes that turned PD and
        XFE, PD nodes, cut elements, tip clearance to the old region's edge in m, the opening gap
        of the pieces it converted, :meth:`_opening_gap`), the mean PD fraction of the lattice
        over the steps, the PD capacity, the smallest clearance, the largest opening gap and
        the number of compiled stepping programs (:meth:`stepped`)."""
        steps = [0] + [e["step"] for e in self.events] + [max(self._end_step, *(e["step"] for e in self.events), 0)]
        counts = [self._first_pd] + [e["n_pd_nodes"] for e in self.events]
        held = np.diff(steps)
        mean = float(np.dot(held, counts) / held.sum()) if held.sum() else float(counts[-1])
        return dict(switches=self.events, mean_pd_fraction=mean / self.lattice.n_nodes,
                    pd_capacity=self.pd_capacity, switch_every=self.switch_every,
                    min_tip_clearance_m=min((e["tip_clearance_m"] for e in self.events if "tip_clearance_m" in e),
                                            default=None),
                    max_opening_gap=max((e["opening_gap"] for e in self.events if e.get("opening_gap") is not None),
                                        default=None),
                    stepping_programs=len(self._programs))

    def _clearance(self, pd: np.ndarray) -> float:
        """Smallest distance (m) from an open tip to a body node outside the PD region ``pd``."""
        outside = self.body & ~pd
        tips = self.tracks.tips
        if not len(tips) or not outside.any():
            return float("inf")
        x, y = self.lattice.coordinates()
        return float(min(_nearest(x, y, outside, tip, self.margin) for tip in tips))

    def _opening_gap(self, layout, grid: np.ndarray, enriched: np.ndarray, sides, fresh) -> float | None:
        """How well the pieces that just became XFE keep the crack's opening: the largest
        |[[u]]_XFE − [[u]]_PD| at such a piece's midpoint, over the largest |[[u]]_PD| there
        (dimensionless; None if there is none). They are the pieces with a ``fresh`` Heaviside row.
        [[u]]_XFE = Σ N_i 2 a_i from the carried enriched dofs ``enriched`` ``(capacity, 2)``;
        [[u]]_PD: the gap between the least-squares planes through each side's nodes near the
        piece in the field ``grid`` ``(2, ny, nx)`` just before the switch."""
        lat = self.lattice
        xy = lat.points()
        values = grid.reshape(2, -1)
        fresh = set(fresh)
        gaps, scale = [], 0.0
        for (j, i), piece in zip(layout.elements.tolist(), layout.element_crack.tolist()):
            corners = element_nodes(layout, j, i).tolist()
            if not any(layout.heaviside_row[(piece, n)] in fresh for n in corners):
                continue
            segment = layout.cracks[piece]
            mid = (np.asarray(segment.start) + np.asarray(segment.end)) / 2
            xi, eta = (mid - xy[j * lat.nx + i]) / lat.dx
            weights = ((1 - xi) * (1 - eta), xi * (1 - eta), xi * eta, (1 - xi) * eta)
            xfe = sum(w * 2 * enriched[layout.heaviside_row[(piece, n)]] for w, n in zip(weights, corners))
            node = corners[0]
            own, other = sides.sides(node)
            coefs = [fit_plane(xy, values, node, nodes, lat.dx) for nodes in (own, other)]
            if any(coef is None for coef in coefs):
                continue
            planes = [coef[0] + (mid - xy[node]) / lat.dx @ coef[1:] for coef in coefs]
            side = np.sign(signed_distance(segment, xy[node])[0])
            pd = (planes[0] - planes[1]) * side  # u⁺ − u⁻ at the midpoint
            gaps.append(np.hypot(*(xfe - pd)))
            scale = max(scale, float(np.hypot(*pd)))
        return float(max(gaps) / scale) if gaps and scale > 0 else None

    def _carried_rows(self, layout):
        """``(to_row, from_row, signs)``: the enriched rows of ``layout`` that existed before the
        switch, keyed by (path, node), the rows they come from and ±1 (a path that joined another
        is looked up under its new id, negated if it turned round; a key held twice takes the
        surviving path's own row first). Consumes :attr:`Wake.renamed`."""
        crack, node = self.layout.dof_crack, self.layout.dof_node
        ident, sign = crack.copy(), np.ones(len(crack))
        moved = np.zeros(len(crack), bool)
        for old, (new_id, turned) in self.wake.renamed.items():
            at = crack == old
            ident[at], sign[at], moved[at] = new_id, -1.0 if turned else 1.0, True
        self.wake.renamed.clear()
        n = self.lattice.n_nodes
        order = np.argsort(moved, kind="stable")  # the paths' own rows first
        keys, first = np.unique(ident[order] * n + node[order], return_index=True)  # first of each key
        at, found = key_positions(keys, np.asarray(layout.dof_crack) * n + np.asarray(layout.dof_node))
        source = order[first[at[found]]]
        return np.flatnonzero(found), source, sign[source]

    def _carry(self, layout, state, sides, old: AdaptiveModel, new: AdaptiveModel, lattice):
        """``(state, fresh)``: ``state`` on the new ``layout``, grid dofs as they are, enriched rows by
        (path, node) (those of a path that joined another under its new id, negated if it turned
        round; the surviving path's own row first), the jump of the field across the crack
        (``sides``) on the ``fresh`` rows (new ones); the bond history moved from ``old``'s slots
        to ``new``'s; the acceleration as it was (the next chunk's zero step recomputes it,
        module docstring). The maps of the enriched rows and of the bond history stay as
        :attr:`transfer_rows` ``(grid (2, ny, nx), table (capacity, 2)) -> table`` and
        :attr:`transfer_bonds` ``(history tangent) -> history tangent`` (a
        :class:`~jaxpd.adaptive.slots.SlotHistory` of tangents, None leaves for zeros) until the
        next switch. ``lattice``: the state's lattice history if at hand (:meth:`_bonds`), else None."""
        to_row, from_row, signs = self._carried_rows(layout)
        fresh = np.setdiff1d(np.arange(layout.n_rows), to_row).tolist()

        def enriched(grid, table):
            grid, table = to_host(grid), to_host(table)
            out = np.zeros((self.dof_capacity, 2))
            out[to_row] = signs[:, None] * table[from_row]
            if fresh:
                out[fresh] = jump_dofs(layout, grid, fresh, sides)
            return jnp.asarray(out, self.dtype)

        self.transfer_rows = enriched  # linear in (grid, table): tangents cross the switch the same way

        def bonds(tangent):  # None: a zero tangent (a bool history's, or the lattice's that no step changed)
            parts = (tangent.lattice, tangent.slots)
            if all(part is None for part in parts):
                return tangent
            dtype = next(part.dtype for part in parts if part is not None)
            whole, slots = (jnp.zeros(shape, dtype) if part is None else part
                            for part, shape in zip(parts, (self._family.shape, old.slot_stores.shape)))
            moved = _moved_history(SlotHistory(whole, slots, old.slot_stores), new.slot_stores, 0.0)
            return dataclasses.replace(moved, stores=None)  # an int leaf has no tangent

        self.transfer_bonds = bonds  # linear too
        u = (state.u[0], enriched(state.u[0], state.u[1]))
        v = (state.v[0], enriched(state.v[0], state.v[1]))
        bonds = (_moved_history(state.bonds, new.slot_stores, self.rule.broken(self.dtype)) if lattice is None
                 else new.slotted(lattice))
        return dataclasses.replace(state, u=u, v=v, bonds=bonds), fresh
