"""The adaptive XFE/PD division (jaxpd.adaptive): its jitted model against the static coupled
model, the wake read off the bonds, the state transfer, the PD slots, switches without fracture,
and switching runs against pure PD."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxpd
from jaxpd import plot
from jaxpd.adaptive.cuts import NODE_CLEARANCE, jump_dofs, path_layout, rasterise
from jaxpd.adaptive.division import AdaptiveOptions, _nearest, lattice_stiffness
from jaxpd.adaptive.edges import BondGraph
from jaxpd.adaptive.region import dilated, disc
from jaxpd.adaptive.slots import SlotHistory, build_slots, pass_sizes, slot_forces
from jaxpd.adaptive.tracks import _centred
from jaxpd.adaptive.verify import switch_consistency
from jaxpd.adaptive.wake import Wake
from jaxpd.geometry import Lattice, Segment
from jaxpd.grad import tip_observable
from jaxpd.grad.calibration import calibrate, synthetic_target, tip_history
from jaxpd.materials import duran50, micromodulus
from jaxpd.pd.bonds import build_family
from jaxpd.pd.breaking import SigmoidBreaking, StraightThroughBreaking
from jaxpd.pd.force import PDForce
from jaxpd.solve import simulate
from jaxpd.xfem.cut import EnrichmentLayout, classify


def _problem(dtype="float32", **adaptive):
    problem = jaxpd.Problem.from_dict(jaxpd.branching(1, dtype=dtype, model="coupled").config["problem"])
    return problem, problem.replace(model={"kind": "adaptive", "adaptive": adaptive})


def test_paper_region_gives_the_coupled_model(x64):
    """With the paper's region (PD at x >= 46 mm), the adaptive model's masses, region ids and
    the damage of PD nodes are exactly the static coupled model's, and its force equal to
    round-off (the same sums in the same order, from programs XLA compiles apart)."""
    problem, adaptive = _problem("float64", pd_capacity=20_000, lattice_stiffness=False)
    coupled = jaxpd.discretise(problem)
    sim = jaxpd.discretise(adaptive)
    x, _ = sim.lattice.coordinates()
    model, _ = sim.adapt._assemble(x >= 46e-3, sim.model.critical_dt)
    assert np.array_equal(model.region(), coupled.model.region())
    u = np.random.default_rng(1).standard_normal((2,) + sim.lattice.shape) * 1e-6
    f_coupled, _ = coupled.model.internal_force(coupled.model.grid_dofs(jnp.asarray(u)), coupled.state.bonds)
    history = model.slotted(sim.model.bond_history(sim.state.bonds))  # the first region's history, re-slotted
    f_adaptive, _ = model.internal_force(model.grid_dofs(jnp.asarray(u)), history)
    f_coupled = np.concatenate([f_coupled[0], f_coupled[1]], axis=-1)
    np.testing.assert_allclose(f_adaptive[0], f_coupled, rtol=0, atol=1e-13 * np.abs(f_coupled).max())
    np.testing.assert_array_equal(np.concatenate([coupled.model.mass[0], coupled.model.mass[1]], axis=-1),
                                  model.mass[0])
    pd = x >= 46e-3  # XFE nodes keep their damage in the adaptive model (0 in the coupled one)
    np.testing.assert_array_equal(np.asarray(coupled.model.damage(coupled.state.bonds))[pd],
                                  np.asarray(model.damage(history))[pd])
    energy = float(coupled.model.elastic_energy(coupled.model.grid_dofs(jnp.asarray(u)), coupled.state.bonds))
    np.testing.assert_allclose(float(model.elastic_energy(model.grid_dofs(jnp.asarray(u)), history)), energy,
                               rtol=1e-12)
    moved = model.grid_dofs(jnp.asarray(u + 1e-4))  # a rigid translation changes no strain
    np.testing.assert_allclose(float(model.elastic_energy(moved, history)), energy, rtol=1e-9)


@pytest.mark.parametrize("ratio, partial_volume", [(4, "full"), (4, "linear"), (6, "exact")])
def test_lattice_stiffness_is_the_bonds_energy(x64, ratio, partial_volume):
    """The closed form of the lattice's C11 ratio is what the PD force stores: the energy of one
    interior node's half family under a uniform strain (the force's own sum, float64), over the
    continuum's; and REFERENCE.md §1's 0.9743 (full) and 1.0158 (linear volumes) at δ = 4Δx."""
    dx, horizon, strain = 0.5e-3, ratio * 0.5e-3, 1e-4
    material = duran50()
    p = ratio + 1
    lattice = Lattice(nx=4 * p + 1, ny=4 * p + 1, dx=dx, thickness=float(material.thickness))
    family, alive = build_family(lattice, horizon, micromodulus(material, horizon), partial_volume=partial_volume,
                                 dtype=jnp.float64)
    force = PDForce(bonds=family, s_c=jnp.asarray(1.0), horizon=jnp.asarray(horizon), rows=jnp.ones(lattice.shape))
    x, _ = lattice.coordinates()
    centre = np.zeros(family.family.shape[1:])
    centre[family.halo + 2 * p, family.halo + 2 * p] = 1.0
    energy = float(force.padded_energy(family.pad(jnp.asarray(np.stack([strain * x, 0 * x]))), alive,
                                       owned=jnp.asarray(centre)))
    continuum = 0.5 * 9.0 / 8.0 * float(material.E) * strain**2 * lattice.volume
    assert lattice_stiffness(horizon, dx, partial_volume) == pytest.approx(energy / continuum, rel=1e-12)
    if ratio == 4 and partial_volume != "exact":
        expected = {"full": 0.9743, "linear": 1.0158}[partial_volume]
        assert lattice_stiffness(horizon, dx, partial_volume) == pytest.approx(expected, abs=5e-5)


def test_rasterised_path_runs_edge_to_edge_clear_of_nodes():
    lattice = Lattice(nx=30, ny=20, dx=1.0, thickness=1.0)
    rng = np.random.default_rng(0)
    for _ in range(20):
        points = rng.uniform((1, 1), (29, 19), size=(4, 2))
        path = rasterise(points, lattice)
        rel = (path[1:-1] - 0.5) % 1.0
        on_line = np.minimum(rel, 1 - rel).min(axis=1)
        assert np.all(on_line < 1e-9)  # every inner vertex on a node row or column line
        nodes = lattice.points()
        gaps = np.hypot(*(nodes[:, None] - path[None]).T).min(axis=0)
        assert np.all(gaps[1:-1] >= NODE_CLEARANCE - 1e-9)
        mids = (path[1:] + path[:-1]) / 2  # each piece inside the element of its midpoint
        cells = np.floor(mids - 0.5)
        for a, b, cell in zip(path[:-1], path[1:], cells):
            for end in (a, b):
                assert np.all(end - 0.5 >= cell - 1e-9) and np.all(end - 0.5 <= cell + 1 + 1e-9)


def _cracked(crack: Segment, nx=20, ny=12, loosen_row=None):
    """A lattice (Δx = 1, δ = 3) with the bonds across ``crack`` broken, and its :class:`BondGraph`;
    ``loosen_row``: also break the neighbour bonds from that node row to the one below (a strip
    loosened from the face, as a fast PD crack leaves)."""
    lattice = Lattice(nx=nx, ny=ny, dx=1.0, thickness=1.0)
    family, alive = build_family(lattice, 3.0, micromodulus(duran50(), 3.0), cracks=(crack,), dtype=jnp.float32)
    weights = np.asarray(alive, float) * np.asarray(family.family)
    if loosen_row is not None:
        n = family.offsets.index((0, 1))
        weights[n, family.halo + loosen_row - 1, family.halo:family.halo + nx] = 0.0
    return lattice, BondGraph(weights, family.offsets, family.halo, np.ones(lattice.shape, bool))


def test_bond_graph_cuts_the_edges_its_definition_cuts():
    """Every edge is cut exactly when its bond is broken and its ends share fewer intact partners
    than half the smaller of their intact families (class docstring), counted here node by node;
    on a crack with a loosened strip and random broken bonds besides."""
    lattice, sides = _cracked(Segment((0.0, 5.3), (20.0, 7.8)), loosen_row=9)
    family, alive = build_family(lattice, 3.0, micromodulus(duran50(), 3.0), cracks=(Segment((0.0, 5.3), (20.0, 7.8)),),
                                 dtype=jnp.float32)
    weights = np.asarray(alive, float) * np.asarray(family.family)
    weights[family.offsets.index((0, 1)), family.halo + 8, family.halo:family.halo + 20] = 0.0
    weights *= np.random.default_rng(3).random(weights.shape) > 0.15
    sides = BondGraph(weights, family.offsets, family.halo, np.ones(lattice.shape, bool))
    p, (ny, nx) = family.halo, lattice.shape

    def partners(j, i):
        out = set()
        for n, (di, dj) in enumerate(family.offsets):
            if weights[n, p + j, p + i] >= 0.5:
                out.add((j + dj, i + di))
            if weights[n, p + j - dj, p + i - di] >= 0.5:
                out.add((j - dj, i - di))
        return out

    for kind, (ei, ej) in enumerate(((1, 0), (0, 1))):
        n = family.offsets.index((ei, ej))
        for j in range(ny - ej):
            for i in range(nx - ei):
                a, b = partners(j, i), partners(j + ej, i + ei)
                expected = weights[n, p + j, p + i] < 0.5 and len(a & b) < 0.5 * min(len(a), len(b))
                assert sides.cut[kind][j, i] == expected, (kind, j, i)
    assert sides.cut[0].any() and sides.cut[1].any()


def test_region_helpers_match_their_plain_definitions():
    """The cropped dilation is scipy's on the whole lattice, and the nearest-node search the
    brute-force minimum, for random masks."""
    from scipy import ndimage

    rng = np.random.default_rng(0)
    lattice = Lattice(nx=37, ny=23, dx=0.5e-3, thickness=1.0)
    x, y = lattice.coordinates()
    for density in (0.0, 0.002, 0.05, 0.6):
        mask = rng.random(lattice.shape) < density
        for structure in (np.ones((5, 5), bool), disc(3.2), disc(0.4)):
            assert np.array_equal(dilated(mask, structure), ndimage.binary_dilation(mask, structure=structure))
        if mask.any():
            for point in rng.uniform(-2e-3, 20e-3, (5, 2)):
                brute = np.min(np.hypot(x[mask] - point[0], y[mask] - point[1]))
                assert _nearest(x, y, mask, point, 1e-3) == brute


def test_jump_dofs_keep_a_linear_field_with_a_jump():
    """A field linear on each side of a straight crack with a jump J: the enriched dofs are J/2."""
    crack = Segment((0.0, 4.3), (20.0, 8.3))  # misses every node
    lattice, sides = _cracked(crack)
    x, y = lattice.coordinates()
    above = y > 4.3 + 0.2 * x
    jump = np.array([2e-3, 5e-3])
    grid = np.stack([1e-4 * x + 2e-4 * y, -3e-4 * x + 1e-4 * y]) + jump[:, None, None] * above
    wake = Wake(lattice)
    wake.add_exact([crack.start, crack.end])
    layout = path_layout(lattice, np.ones((11, 19), bool), wake.pieces())
    dofs = jump_dofs(layout, grid, range(layout.n_rows), sides)
    np.testing.assert_allclose(dofs, np.broadcast_to(jump / 2, dofs.shape), rtol=1e-9)


def test_a_rebuild_from_the_element_cache_integrates_only_its_new_elements(monkeypatch):
    """The Heaviside elements cached between rebuilds (float32 blocks): a build of part of the
    cut elements fills the cache; a rebuild of all of them integrates only the others (one
    quadrature rule each), a second rebuild none, and both give the blocks of a build without a
    cache."""
    from jaxpd.xfem import enrichment
    from jaxpd.xfem.enrichment import ElementCache, build_enrichment

    crack = Segment((0.0, 4.3), (20.0, 8.3))
    lattice, _ = _cracked(crack)
    wake = Wake(lattice)
    wake.add_exact([crack.start, crack.end])
    part = np.ones((11, 19), bool)
    part[:, 12:] = False
    layouts = [path_layout(lattice, mask, wake.pieces()) for mask in (part, np.ones((11, 19), bool))]
    options = dict(capacity=80, element_capacity=40, tip_element_capacity=0, dtype=np.float32)
    plain = build_enrichment(layouts[1], duran50(), **options)
    cache = ElementCache()
    build_enrichment(layouts[0], duran50(), element_cache=cache, **options)
    assert len(cache) == len(layouts[0].elements) > 0
    rules = []
    original = enrichment.element_rule
    monkeypatch.setattr(enrichment, "element_rule", lambda *args: rules.append(args[1:3]) or original(*args))
    rebuilt = build_enrichment(layouts[1], duran50(), element_cache=cache, **options)
    new = {tuple(e) for e in layouts[1].elements.tolist()} - {tuple(e) for e in layouts[0].elements.tolist()}
    assert new and sorted(rules) == sorted(new) and len(cache) == len(layouts[1].elements)
    again = build_enrichment(layouts[1], duran50(), element_cache=cache, **options)
    assert len(rules) == len(new)
    for built in (rebuilt, again):
        for a, b in zip(jax.tree.leaves(plain), jax.tree.leaves(built)):
            assert a.dtype == b.dtype
            np.testing.assert_array_equal(a, b)


def test_heaviside_rows_of_a_tip_layout_match_the_row_table():
    """The Heaviside row of each enriched element's corner in a layout with a tip (some corners
    tip-enriched, without a Heaviside row): the row whose kind, crack and node match, -1 where
    there is none."""
    lattice = Lattice(nx=12, ny=8, dx=1.0, thickness=1.0)
    layout = classify(lattice, np.ones((7, 11), bool), [Segment((0.0, 3.9), (6.3, 3.9))], tip_enrichment=True)
    index = np.arange(len(layout.elements))
    rows = layout.heaviside_rows(index)
    expected = -np.ones_like(rows)
    for e, ((j, i), crack) in enumerate(zip(layout.elements.tolist(), layout.element_crack.tolist())):
        for k, n in enumerate((j * 12 + i, j * 12 + i + 1, (j + 1) * 12 + i + 1, (j + 1) * 12 + i)):
            hit = np.flatnonzero((layout.dof_kind == 0) & (layout.dof_crack == crack) & (layout.dof_node == n))
            expected[e, k] = hit[0] if len(hit) else -1
    assert np.array_equal(rows, expected)
    assert (rows >= 0).any() and (rows < 0).any()


def test_path_layout_rows_match_their_plain_definitions():
    """The Heaviside rows of each cut element's corners and the first piece of each row (how a
    node's sign is chosen), computed for all elements at once, are those of an element-by-element
    walk over two paths."""
    from jaxpd.xfem.basis import element_nodes

    lattice = Lattice(nx=30, ny=20, dx=1.0, thickness=1.0)
    wake = Wake(lattice)
    wake.add_exact([(0.0, 7.3), (30.0, 12.3)])
    wake.add_exact([(4.0, 17.6), (26.0, 15.4)])
    layout = path_layout(lattice, np.ones((19, 29), bool), wake.pieces())
    assert len(set(layout.piece_path.tolist())) == 2
    by_path = {(int(c), int(n)): r for r, (c, n) in enumerate(zip(layout.dof_crack, layout.dof_node))}
    rows, first = {}, -np.ones(layout.n_rows, int)
    for (j, i), piece in zip(layout.elements, layout.element_crack):
        for n in element_nodes(layout, int(j), int(i)):
            r = by_path[(int(layout.piece_path[piece]), int(n))]
            rows[(int(piece), int(n))] = r
            first[r] = piece if first[r] < 0 else first[r]
    assert layout.heaviside_row == rows
    assert np.array_equal(layout.first_piece, first)
    every = np.arange(len(layout.elements))
    corners = [[rows[(int(piece), int(n))] for n in element_nodes(layout, int(j), int(i))]
               for (j, i), piece in zip(layout.elements, layout.element_crack)]
    assert np.array_equal(layout.heaviside_rows(every), corners)
    assert np.array_equal(EnrichmentLayout.heaviside_rows(layout, every), corners)  # the generic lookup


def test_carried_rows_match_their_plain_definition():
    """The enriched rows a switch carries over (by path and node; a renamed path under its new
    id, negated if it turned; a key held twice from the surviving path's own row) are those of a
    row-by-row dictionary, for random layouts."""
    from types import SimpleNamespace

    from jaxpd.adaptive.division import AdaptiveDivision

    rng = np.random.default_rng(1)
    n_nodes = 50
    for _ in range(20):
        def rows(paths):
            pairs = [(c, n) for c in paths for n in rng.choice(n_nodes, rng.integers(0, 12), replace=False)]
            return np.array([p[0] for p in pairs], int), np.array([p[1] for p in pairs], int)

        old_crack, old_node = rows(range(5))
        new_crack, new_node = rows(range(6))
        renamed = {1: (0, True), 3: (2, False)} if rng.random() < 0.7 else {}
        old_rows = {}
        for r, (c, n) in sorted(enumerate(zip(old_crack.tolist(), old_node.tolist())), key=lambda row: row[1][0] in renamed):
            ident, turned = renamed.get(c, (c, False))
            old_rows.setdefault((ident, n), (r, -1.0 if turned else 1.0))
        expected = [(r, *old_rows[key]) for r, key in enumerate(zip(new_crack.tolist(), new_node.tolist()))
                    if key in old_rows]
        division = SimpleNamespace(layout=SimpleNamespace(dof_crack=old_crack, dof_node=old_node),
                                   wake=SimpleNamespace(renamed=dict(renamed)), lattice=SimpleNamespace(n_nodes=n_nodes))
        to_row, from_row, signs = AdaptiveDivision._carried_rows(division, SimpleNamespace(dof_crack=new_crack,
                                                                                           dof_node=new_node))
        assert list(zip(to_row.tolist(), from_row.tolist(), signs.tolist())) == expected
        assert not division.wake.renamed


@pytest.mark.parametrize("loosen", [False, True])
def test_wake_reads_the_crack_off_the_bonds(loosen):
    """A crack known only by its broken bonds converts to one conforming path through the elements
    the crack line crosses, also when a strip next to it has lost its neighbour bonds."""
    crack = Segment((0.0, 7.3), (30.0, 12.3))  # at least 0.05 Δx from every node
    lattice, sides = _cracked(crack, nx=30, ny=20, loosen_row=12 if loosen else None)
    exact = Wake(lattice)
    exact.add_exact([crack.start, crack.end])
    wake = Wake(lattice)
    assert wake.convert(np.ones((19, 29), bool), sides)
    assert set(wake.ends) == set(exact.ends)
    assert len(set(wake.path.values())) == 1
    starts, ends = {}, {}
    for element, (a, b) in wake.ends.items():
        starts.setdefault(a, []).append(element)
        ends.setdefault(b, []).append(element)
    assert sum(edge in ends for edge in starts) == len(wake.ends) - 1  # a chain, end to start
    assert all(len(v) == 1 for v in starts.values()) and all(len(v) == 1 for v in ends.values())


def test_a_crack_tip_stays_unconverted():
    """The elements at a tip (x = 10.2) are not converted, and the first of them is across the
    path's open end."""
    lattice, sides = _cracked(Segment((0.0, 6.0), (10.2, 6.0)), nx=20, ny=12)
    wake = Wake(lattice)
    wake.convert(np.ones((11, 19), bool), sides)
    n = len(wake.ends)  # near the tip the two sides still share the bonds around it
    assert n >= 6 and set(wake.ends) == {(5, i) for i in range(n)} and (5, 9) not in wake.ends
    assert wake.beyond_ends() == [(5, n)]


def test_tied_tips_are_centred():
    """Two nodes tied for farthest from the seed, mirror images across the crack line: the tip is
    their midpoint, on the line."""
    lattice = Lattice(nx=20, ny=10, dx=1.0, thickness=1.0)
    damage = np.zeros(lattice.shape)
    damage[4:6, 8:13] = 0.5  # rows y = 4.5 and 5.5 cracked up to x = 12.5
    tip = _centred(damage, lattice, Segment((0.0, 5.0), (8.0, 5.0)), np.array([12.5, 5.5]), 2.0)
    np.testing.assert_allclose(tip, (12.5, 5.0))


def test_slots_give_the_pd_nodes_the_whole_lattice_force(x64):
    """The slots' bond forces are the whole lattice's on the PD nodes (rows = the PD mask) and zero
    elsewhere, at a random displacement that breaks bonds (a pre-crack, no-fail nodes, a hole),
    for every pass size; the history changes exactly where the whole lattice's does at a bond
    with a PD end, and nowhere else; held fixed, the force is the frozen one. A region too big
    for the capacity is refused, naming the option."""
    lattice = Lattice(nx=37, ny=23, dx=1.0, thickness=1.0)
    body = np.ones(lattice.shape, bool)
    body[10:13, 20:24] = False
    no_fail = np.zeros(lattice.shape, bool)
    no_fail[:, :2] = True
    family, alive = build_family(lattice, 3.0, 1.0, cracks=(Segment((0.0, 11.0), (15.0, 11.0)),), no_fail=no_fail,
                                 exists=body, dtype=jnp.float64)
    rng = np.random.default_rng(3)
    for n_pd in (40, 300, 600):
        pd = np.zeros(lattice.n_nodes, bool)
        pd[rng.choice(lattice.n_nodes, n_pd, replace=False)] = True
        pd = pd.reshape(lattice.shape) & body
        whole = PDForce(bonds=family, s_c=jnp.asarray(0.02), horizon=jnp.asarray(3.0), rows=jnp.asarray(pd, float))
        u = jnp.asarray(rng.standard_normal((2,) + lattice.shape) * 0.02)
        history = jnp.asarray(alive)
        f_ref, h_ref = whole(u, history)
        nodes, partners, stores, breakable, size = build_slots(pd, np.asarray(family.family),
                                                               np.asarray(family.breakable), family.offsets,
                                                               family.halo, 640)
        assert pass_sizes(640)[size] >= pd.sum() and (size == 0 or pass_sizes(640)[size - 1] < pd.sum())
        slots = jax.device_put((nodes, partners, breakable))
        start = SlotHistory.of(history, jnp.asarray(stores), False)
        f, h_slots = slot_forces(whole, u, start.slots, slots, size, update=True)
        h = SlotHistory(history, h_slots, jnp.asarray(stores)).merged()
        real = stores < history.size  # a bond in two slots (two PD ends) has one value in both
        order = np.argsort(stores[real], kind="stable")
        keys, values = stores[real][order], np.asarray(h_slots)[real][order]
        same = keys[1:] == keys[:-1]
        assert same.any() and np.array_equal(values[1:][same], values[:-1][same])
        np.testing.assert_allclose(f, f_ref, rtol=0, atol=1e-13 * float(jnp.abs(f_ref).max()))
        assert np.all(np.asarray(f)[:, ~pd] == 0)
        changed, changed_ref = np.asarray(h != history), np.asarray(h_ref != history)
        assert changed.any() and np.array_equal(changed, changed_ref & _pd_end(pd, family))
        frozen, same = slot_forces(whole, u, h_slots, slots, size, update=False)
        assert np.array_equal(same, h_slots)
        np.testing.assert_allclose(frozen, whole.frozen(u, h), rtol=0, atol=1e-13 * float(jnp.abs(f_ref).max()))
    with pytest.raises(ValueError, match="raise pd_capacity"):
        build_slots(np.ones(lattice.shape, bool), np.asarray(family.family), np.asarray(family.breakable),
                    family.offsets, family.halo, 640)


def _pd_end(pd: np.ndarray, family) -> np.ndarray:
    """``(n_off, ny+2P, nx+2P)`` bool: the bonds (at their storage node) with an end in ``pd``."""
    p = family.halo
    ext = np.pad(pd, p)
    out = []
    for di, dj in family.offsets:
        partner = np.pad(pd, 2 * p)[p + dj:p + dj + ext.shape[0], p + di:p + di + ext.shape[1]]
        out.append(ext | partner)
    return np.stack(out)


def test_built_in_cases_run_adaptive():
    """--model adaptive on a built-in case: the plate keeps its problem, the model is adaptive;
    the gradient paths that would trace a whole run refuse it and name observe_adaptive, which
    refuses parameters its switches cannot carry."""
    sim = jaxpd.branching(1, model="adaptive")
    assert sim.adapt is not None and sim.config["problem"]["model"]["kind"] == "adaptive"
    assert 0 < sim.adapt.pd.sum() < 0.2 * sim.lattice.n_nodes  # a disc around the tip, XFE elsewhere
    observable = tip_observable(sim.lattice, sim.cracks[0])
    with pytest.raises(ValueError, match="observe_adaptive"):
        jaxpd.observe_run(sim.model, sim.state, sim.dt, 1, 10, observable)
    with pytest.raises(ValueError, match="observe_adaptive"):
        tip_history(sim, sim.model.s_c, StraightThroughBreaking())
    with pytest.raises(ValueError, match="parameters must be among"):
        jaxpd.observe_adaptive(sim, observable, {"E": 1e9})
    with pytest.raises(ValueError, match="not E or the loads"):
        sim.adapt.reset(sim.model.with_parameters(E=2 * float(sim.model.material.E)))


def test_options_are_checked():
    with pytest.raises(ValueError, match="margin"):
        AdaptiveOptions(margin=-1.0)
    with pytest.raises(ValueError, match="pd_capacity"):
        AdaptiveOptions(pd_capacity=0)
    with pytest.raises(ValueError, match="lattice_stiffness must be true or false"):
        AdaptiveOptions(lattice_stiffness=1)
    _, adaptive = _problem()
    with pytest.raises(ValueError, match="model.adaptive.speed"):
        adaptive.replace(model={"adaptive": {"speed": 1}})
    with pytest.raises(ValueError, match="model.adaptive.windows is gone.*pd_capacity"):  # an older problem file
        adaptive.replace(model={"adaptive": {"windows": 8}})


def test_switching_run_keeps_one_program_and_never_restores_a_bond(tmp_path):
    """Case 1 (float32) for 30 µs: the region moves, the stepping program compiles once for the
    whole run, broken bonds never come back, the tip stays inside PD, and the file holds the
    region of every dump (drawn by the damage map)."""
    problem, adaptive = _problem()
    sim = jaxpd.discretise(adaptive.replace(time={"t_end": 30e-6}))
    before = simulate._cache_size()
    result = jaxpd.run(sim, tmp_path / "adaptive.h5", progress=False)
    assert simulate._cache_size() - before <= sim.adapt.report()["stepping_programs"] <= 2
    events = sim.adapt.events
    assert events and sum(e["to_xfe"] for e in events) > 0 and sum(e["to_pd"] for e in events) > 0
    assert np.all(np.diff(result.n_broken) >= 0)
    assert min(e["tip_clearance_m"] for e in events) > 0
    assert result.cracks[0].tips[-1][0][0] > 55e-3  # the crack ran past the pre-crack tip
    cut = [e["n_cut_elements"] for e in events]
    assert np.all(np.diff(cut) >= 0) and max(cut) > cut[0]  # the grown crack's wake became XFE
    data = jaxpd.read(tmp_path / "adaptive.h5")
    assert data.regions.shape == (len(data.times),) + sim.lattice.shape
    np.testing.assert_array_equal(data.regions[-1], sim.adapt.model.region())
    assert not np.array_equal(data.regions[0], data.regions[-1])
    ax = plot.damage_map(data, dump=len(data.times) // 2).axes[0]
    assert ax.collections and len(ax.texts) >= 2  # the dump's zones outlined and labelled


@pytest.mark.slow
def test_switches_without_fracture_reflect_little(x64):
    """A pulse crossing a PD disc that grows and shrinks: the reflected amplitude stays below 3 %,
    and the energy jump at a switch shrinks as the pulse gets smoother (it is the gap between the
    PD and XFE energies of the same field, not the transfer): below 1e-3 for a pulse of half-width
    24δ (docs/adaptive.md), not for one of 3δ."""
    sharp = switch_consistency(width=6e-3, length=80e-3, height=40e-3, radius=10e-3)
    smooth = switch_consistency(width=48e-3, length=480e-3, height=40e-3, radius=10e-3)
    assert sharp["reflection"] < 0.03 and smooth["reflection"] < 0.03
    assert smooth["max_energy_jump"] < 1e-3 < sharp["max_energy_jump"]


@pytest.mark.slow
@pytest.mark.parametrize("case", [2, 3])
def test_branching_follows_pure_pd(x64, case):
    """Cases 2 and 3 in float64: the adaptive run branches within 2 mm of pure PD, and its final
    tips lie within 2 mm of pure PD's. In case 2 every converted wake segment keeps its PD
    opening within 5 %; case 3 does not reach that (7.8 % at worst, docs/adaptive.md)."""
    problem = jaxpd.Problem.from_dict(jaxpd.branching(case, dtype="float64").config["problem"])
    cracks, sims = {}, {}
    for kind in ("pd", "adaptive"):
        sims[kind] = jaxpd.discretise(problem.replace(model={"kind": kind}))
        cracks[kind] = jaxpd.run(sims[kind], progress=False).cracks[0]
    pd, adaptive = cracks["pd"], cracks["adaptive"]
    assert abs(adaptive.branch_point[0] - pd.branch_point[0]) < 2e-3
    gaps = np.hypot(*(adaptive.tips[-1][:, None] - pd.tips[-1][None]).T)
    assert len(adaptive.tips[-1]) == len(pd.tips[-1]) == 2 and gaps.min(axis=0).max() < 2e-3
    if case == 2:
        assert sims["adaptive"].adapt.report()["max_opening_gap"] < 0.05


@pytest.mark.slow
def test_soda_lime_crack_follows_pure_pd(x64):
    """Case 2 in float64: at every dump the farthest tip is within 1 mm (2 Δx) of pure PD's, and
    the crack speed (paper Eq. 40) averaged over three dumps (6 µs) within 10 % of pure PD's until
    the branches near the plate's far edge (the last 4 µs; docs/adaptive.md has those numbers).
    One dump's speed is quantised in steps of Δx / 2 µs = 250 m/s, 14 % of the speeds here."""
    problem = jaxpd.Problem.from_dict(jaxpd.crack_speed(2, dtype="float64").config["problem"])
    cracks = {kind: jaxpd.run(jaxpd.discretise(problem.replace(model={"kind": kind})), progress=False).cracks[0]
              for kind in ("pd", "adaptive")}
    reach = {kind: np.array([tips[:, 0].max() for tips in c.tips]) for kind, c in cracks.items()}
    assert np.abs(reach["adaptive"] - reach["pd"]).max() <= 1e-3 + 1e-12
    speeds = {kind: np.nan_to_num(c.speeds) for kind, c in cracks.items()}
    grown = np.flatnonzero(speeds["pd"] > 0)[0]
    mean = {k: np.convolve(v[grown:-2], np.ones(3) / 3, "valid") for k, v in speeds.items()}
    assert np.all(np.abs(mean["adaptive"] - mean["pd"]) <= 0.10 * mean["pd"])


@pytest.mark.slow
def test_kalthoff_winkler_follows_the_coupled_model(x64):
    """Kalthoff–Winkler in float64: both cracks' angles within 3° of the static coupled model's,
    initiation within 2.5 µs (one dump)."""
    problem = jaxpd.Problem.from_dict(jaxpd.kalthoff_winkler(dtype="float64").config["problem"])
    coupled = jaxpd.run(jaxpd.discretise(problem), progress=False).summary
    adaptive = jaxpd.run(jaxpd.discretise(problem.replace(model={"kind": "adaptive"})), progress=False).summary
    np.testing.assert_allclose(adaptive["crack_angle_deg"], coupled["crack_angle_deg"], atol=3.0)
    np.testing.assert_allclose(adaptive["initiation_time_s"], coupled["initiation_time_s"], atol=2.5e-6 + 1e-12)


@pytest.mark.slow
def test_tangents_cross_the_switches(x64):
    """Forward mode through an adaptive run (case 1, float64, sigmoid breaking, 24 µs, about 20
    switches): the tangent of the smooth tip to log s_c at every dump within 1 % (or 1 µm) of
    central differences over runs that switch at the same steps; the division starts again on
    every run, so two hard runs of one simulation give the same damage."""
    sim = jaxpd.branching(1, dtype="float64", model="adaptive", t_end=24e-6)
    observable, rule = tip_observable(sim.lattice, sim.cracks[0]), SigmoidBreaking(tau=0.05)
    s_c = float(sim.model.s_c)
    _, tangent = jaxpd.observe_adaptive(sim, observable, {"s_c": s_c}, {"s_c": s_c}, rule=rule)
    switched = [e["step"] for e in sim.adapt.events]
    sides = []
    for factor in (1 + 1e-4, 1 - 1e-4):
        sides.append(np.asarray(jaxpd.observe_adaptive(sim, observable, {"s_c": factor * s_c}, rule=rule)[0]))
        assert [e["step"] for e in sim.adapt.events] == switched
    central = (sides[0] - sides[1]) / 2e-4
    assert len(switched) > 5 and np.abs(central).max() > 5e-3  # the tip moved, and s_c moves it
    np.testing.assert_allclose(np.asarray(tangent), central, rtol=1e-2, atol=1e-6)
    first, second = (jaxpd.run(sim, progress=False) for _ in range(2))
    np.testing.assert_array_equal(first.damage, second.damage)


@pytest.mark.slow
def test_calibrate_an_adaptive_run():
    """calibrate on the adaptive soda-lime plate (case 1): from 1.2 s_c*, three Adam steps lower
    the loss at every step and move s_c toward the s_c* of the synthetic target."""
    sim = jaxpd.crack_speed(1, model="adaptive")
    s_c = float(sim.model.s_c)
    cal = calibrate(sim, synthetic_target(sim), start=1.2 * s_c, steps=3)
    values, losses = np.array(cal.history).T
    assert np.all(np.diff(losses) < 0) and np.all(np.diff(values) < 0) and cal.value / s_c < 1.12
    assert cal.verification.summary["status"] == "ok" and "adaptive" in cal.verification.summary
