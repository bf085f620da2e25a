"""Crack observables (jaxpd.observe) on synthetic damage fields whose answers are known."""

import numpy as np
import pytest

import jaxpd
from jaxpd.observe import mirror_asymmetry

DX = 1e-3
LATTICE = jaxpd.Lattice(nx=100, ny=40, dx=DX, thickness=1e-3)
NOTCH = jaxpd.Segment((0.0, 20.5e-3), (50e-3, 20.5e-3))  # along a node row: tips move in x only
X, Y = LATTICE.coordinates()


def _line(field, start, end, value=1.0):
    """Damage ``value`` on the nodes within half a cell of the segment start–end (m)."""
    a, b = np.asarray(start), np.asarray(end)
    t = np.clip(((X - a[0]) * (b - a)[0] + (Y - a[1]) * (b - a)[1]) / np.sum((b - a) ** 2), 0, 1)
    near = np.hypot(X - (a[0] + t * (b - a)[0]), Y - (a[1] + t * (b - a)[1])) <= 0.5 * DX
    field[near] = value
    return field


def _straight(length):
    return _line(np.zeros(LATTICE.shape), (50.5e-3, 20.5e-3), (50.5e-3 + length, 20.5e-3))


def test_no_growth_keeps_the_tip_at_the_notch():
    state = jaxpd.crack_state(np.zeros(LATTICE.shape), LATTICE, NOTCH)
    np.testing.assert_allclose(state.tips, [NOTCH.end])
    assert state.branch_point is None


def test_straight_crack_tip_is_its_last_cracked_node():
    state = jaxpd.crack_state(_straight(20e-3), LATTICE, NOTCH)
    assert state.tips.shape == (1, 2) and state.branch_point is None
    assert state.tips[0, 0] == pytest.approx(70.5e-3, abs=1e-9)


def test_damage_below_the_threshold_and_detached_damage_are_not_the_crack():
    faint = _line(np.zeros(LATTICE.shape), (50.5e-3, 20.5e-3), (80.5e-3, 20.5e-3), value=0.3)  # < 0.35
    assert jaxpd.crack_state(faint, LATTICE, NOTCH).tips[0, 0] == pytest.approx(NOTCH.end[0])
    island = _line(_straight(10e-3), (75.5e-3, 5.5e-3), (95.5e-3, 5.5e-3))  # far from the crack
    assert jaxpd.crack_state(island, LATTICE, NOTCH).tips[0, 0] == pytest.approx(60.5e-3, abs=1e-9)


def test_symmetric_branch_gives_its_point_and_two_tips():
    field = _straight(15e-3)  # stem to x = 65.5 mm, then two arms at ±30°
    for sign in (1, -1):
        end = (65.5e-3 + 20e-3 * np.cos(np.radians(30)), 20.5e-3 + sign * 20e-3 * np.sin(np.radians(30)))
        _line(field, (65.5e-3, 20.5e-3), end)
    state = jaxpd.crack_state(field, LATTICE, NOTCH)
    assert state.tips.shape == (2, 2) and state.tips[0, 1] > state.tips[1, 1]  # upper arm first
    # the set falls apart where the arms are two nodes apart, ~2 mm past the junction
    assert 65.5e-3 < state.branch_point[0] < 65.5e-3 + 3 * DX
    np.testing.assert_allclose(state.tips[:, 0], 65.5e-3 + 20e-3 * np.cos(np.radians(30)), atol=1.5 * DX)
    short = _line(_straight(15e-3), (65.5e-3, 20.5e-3), (67.5e-3, 22.5e-3))  # a 3 mm side crack
    assert jaxpd.crack_state(short, LATTICE, NOTCH).branch_point is None  # shorter than min_branch_length


def test_history_speed_is_paper_eq_40():
    """A tip moving 2 mm per 1 µs dump runs at 2000 m/s (Eq. 40), with growth time and angle."""
    times = np.arange(6) * 1e-6
    damages = np.stack([_straight(2e-3 * k) if k else np.zeros(LATTICE.shape) for k in range(6)])
    history = jaxpd.crack_history(times, damages, LATTICE, NOTCH)
    assert np.isnan(history.speeds[0])
    # dump 1 moves from the notch end (50 mm) to the node at 52.5 mm, later dumps by 2 mm each
    np.testing.assert_allclose(history.speeds[2:], 2000.0, rtol=1e-9)
    assert history.max_speed == pytest.approx(2500.0, rel=1e-9)
    assert history.growth_time(3 * DX) == pytest.approx(2e-6)  # first tip more than 3 mm out: 54.5 mm
    assert history.angle_deg(20e-3) == pytest.approx(0.0, abs=1e-9)


def test_mirror_asymmetry():
    field = _straight(10e-3)
    assert mirror_asymmetry(np.zeros(LATTICE.shape)) == 0.0
    sym = field + field[::-1]
    assert mirror_asymmetry(sym) == 0.0 and mirror_asymmetry(field) == 1.0


def _branch_point_by_labelling(damage, crack, threshold, min_branch_length):
    """The branch point (m) by the definition: the middle of the crack set's nodes at the first
    radius where the set beyond it falls into two pieces that each run on for
    ``min_branch_length``, found by labelling everything beyond every radius; None if none."""
    from scipy import ndimage

    from jaxpd.observe import _crack_set

    cset, dist, _ = _crack_set(damage, LATTICE, crack, threshold)
    if not cset.any():
        return None
    for r in np.arange(0.0, dist[cset].max() - min_branch_length + DX, DX):
        labels, n = ndimage.label(cset & (dist >= r), structure=np.ones((3, 3), bool))
        ids = np.arange(1, n + 1)
        if n >= 2 and np.sum(np.asarray(ndimage.maximum(dist, labels, ids)) - r >= min_branch_length) >= 2:
            ring = cset & (np.abs(dist - r) <= 0.75 * DX)
            return np.array([X[ring].mean(), Y[ring].mean()])
    return None


def test_branch_search_skips_only_cuts_in_one_piece():
    """The branch search skips the radii whose ring of nodes next to the part inside is in one
    piece (jaxpd.observe._Ring): on random branched, rough and broken cracks it finds the branch
    point that labelling every radius finds, or none where that finds none."""
    rng = np.random.default_rng(3)
    found = 0
    for _ in range(40):
        field = _straight(rng.uniform(5e-3, 25e-3))
        stem = 50.5e-3 + (field[20] >= 0.35).sum() * DX
        for sign in (1, -1)[: rng.integers(1, 3)]:
            angle = np.radians(rng.uniform(10, 60))
            end = (stem + 20e-3 * np.cos(angle), 20.5e-3 + sign * rng.uniform(5e-3, 19e-3) * np.sin(angle) / 0.5)
            _line(field, (stem, 20.5e-3), np.clip(end, 0, [99e-3, 39e-3]))
        field[rng.random(field.shape) < 0.02] = 1.0  # stray damage, some of it on the crack's edges
        field[rng.random(field.shape) < 0.01] = 0.0  # and gaps in it
        for length in (2e-3, 5e-3):
            expected = _branch_point_by_labelling(field, NOTCH, 0.35, length)
            state = jaxpd.crack_state(field, LATTICE, NOTCH, min_branch_length=length)
            assert (state.branch_point is None) == (expected is None)
            if expected is not None:
                np.testing.assert_array_equal(state.branch_point, expected)
                found += 1
    assert found >= 20
