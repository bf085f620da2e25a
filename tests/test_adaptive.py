"""The adaptive XFE/PD division (jaxpd.adaptive): its jitted model against the static coupled
model, the crack-path geometry, the state transfer, the windows, and a switching run."""

import jax.numpy as jnp
import numpy as np
import pytest

import jaxpd
from jaxpd.adaptive.cuts import NODE_CLEARANCE, jump_dofs, path_layout, rasterise
from jaxpd.adaptive.division import AdaptiveOptions
from jaxpd.adaptive.region import pack_windows
from jaxpd.geometry import Lattice
from jaxpd.solve import simulate


def _problem(dtype="float32", **adaptive):
    problem = jaxpd.Problem.from_dict(jaxpd.branching(1, dtype=dtype, model="coupled").config["problem"])
    return problem, problem.replace(model={"kind": "adaptive", "adaptive": adaptive})


def test_paper_region_gives_the_coupled_model(x64):
    """With the paper's region (PD at x >= 46 mm) in one window, the adaptive model's force, masses,
    region ids and the damage of PD nodes are exactly the static coupled model's."""
    problem, adaptive = _problem("float64", window=1000, windows=1)
    coupled = jaxpd.discretise(problem)
    sim = jaxpd.discretise(adaptive)
    x, _ = sim.lattice.coordinates()
    model, _ = sim.adapt._assemble(x >= 46e-3, sim.adapt.paths(), sim.model.critical_dt)
    assert np.array_equal(model.region(), coupled.model.region())
    u = np.random.default_rng(1).standard_normal((2,) + sim.lattice.shape) * 1e-6
    f_coupled, _ = coupled.model.internal_force(coupled.model.grid_dofs(jnp.asarray(u)), coupled.state.bonds)
    f_adaptive, _ = model.internal_force(model.grid_dofs(jnp.asarray(u)), sim.state.bonds)
    np.testing.assert_array_equal(np.concatenate([f_coupled[0], f_coupled[1]], axis=-1), f_adaptive[0])
    np.testing.assert_array_equal(np.concatenate([coupled.model.mass[0], coupled.model.mass[1]], axis=-1),
                                  model.mass[0])
    pd = x >= 46e-3  # XFE nodes keep their damage in the adaptive model (0 in the coupled one)
    np.testing.assert_array_equal(np.asarray(coupled.model.damage(coupled.state.bonds))[pd],
                                  np.asarray(model.damage(sim.state.bonds))[pd])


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


def test_jump_dofs_keep_a_linear_field_with_a_jump():
    """A field linear on each side of a straight crack with a jump J: the enriched dofs are J/2."""
    lattice = Lattice(nx=20, ny=12, dx=1.0, thickness=1.0)
    x, y = lattice.coordinates()
    above = y > 4.3 + 0.2 * x  # the line misses every node
    jump = np.array([2e-3, 5e-3])
    grid = np.stack([1e-4 * x + 2e-4 * y, -3e-4 * x + 1e-4 * y]) + jump[:, None, None] * above
    path = rasterise([(0.0, 4.3), (20.0, 8.3)], lattice)
    layout = path_layout(lattice, np.ones((11, 19), bool), [path])
    dofs = jump_dofs(layout, grid, range(layout.n_rows))
    np.testing.assert_allclose(dofs, np.broadcast_to(jump / 2, dofs.shape), rtol=1e-9)


def test_path_ending_inside_xfe_is_refused():
    lattice = Lattice(nx=10, ny=10, dx=1.0, thickness=1.0)
    with pytest.raises(ValueError, match="inside an XFE element"):
        path_layout(lattice, np.ones((9, 9), bool), [rasterise([(0.0, 4.3), (5.2, 4.3)], lattice)])


def test_windows_hold_their_nodes_and_refuse_too_many():
    pd = np.zeros((60, 100), bool)
    pd[5:15, 5:15] = pd[40:50, 80:90] = True
    placed = pack_windows(pd, (20, 20), 2, 3)
    assert len(placed) == 2
    for (r0, c0), own in placed:
        rows, cols = np.nonzero(own)
        assert r0 <= rows.min() - 3 and rows.max() + 3 < r0 + 20 and c0 <= cols.min() - 3 and cols.max() + 3 < c0 + 20
    assert np.array_equal(placed[0][1] | placed[1][1], pd)
    with pytest.raises(ValueError, match="raise windows"):
        pack_windows(pd, (20, 20), 1, 3)


def test_options_are_checked():
    with pytest.raises(ValueError, match="margin"):
        AdaptiveOptions(margin=-1.0)
    with pytest.raises(ValueError, match="windows"):
        AdaptiveOptions(windows=0)
    _, adaptive = _problem()
    with pytest.raises(ValueError, match="model.adaptive.speed"):
        adaptive.replace(model={"adaptive": {"speed": 1}})


def test_switching_run_keeps_one_program_and_never_restores_a_bond():
    """Case 1 (float32) for 30 µs: the region moves, the stepping program compiles once for the
    whole run, broken bonds never come back, and the tip stays inside PD."""
    problem, adaptive = _problem()
    sim = jaxpd.discretise(adaptive.replace(time={"t_end": 30e-6}))
    before = simulate._cache_size()
    result = jaxpd.run(sim, progress=False)
    assert simulate._cache_size() - before <= 2
    events = sim.adapt.events
    assert events and sum(e["to_xfe"] for e in events) > 0 and sum(e["to_pd"] for e in events) > 0
    assert np.all(np.diff(result.n_broken) >= 0)
    assert min(e["tip_clearance_m"] for e in events) > 0
    assert result.cracks[0].tips[-1][0][0] > 55e-3  # the crack ran past the pre-crack tip
