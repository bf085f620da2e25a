"""Wave speed and energy conservation of the PD engine (no breaking)."""

import jax.numpy as jnp
import numpy as np
import pytest
from runs import advance, energy_drift

import jaxpd

C11_RATIO_FULL_VOLUME = 0.9743  # REFERENCE.md §1: discrete C11_PD / C11 at m = 4, full volumes


def _strip(nx, ny, dx=1e-3, **kw):
    lattice = jaxpd.Lattice(nx=nx, ny=ny, dx=dx, thickness=1e-3)
    return lattice, *jaxpd.build_model(lattice, jaxpd.duran50(), 4 * dx, s_c=1.0, dtype=jnp.float64, **kw)


def _peak(x_row, u_row, after, dx):
    """Sub-node position of the largest displacement to the right of ``after`` (parabolic fit)."""
    i = int(np.argmax(np.where(x_row > after, u_row, -np.inf)))
    a, b, c = u_row[i - 1], u_row[i], u_row[i + 1]
    return x_row[i] + 0.5 * dx * (a - c) / (a - 2 * b + c)


def test_longitudinal_pulse_travels_at_pd_p_wave_speed(x64):
    dx, dt = 1e-3, 25e-9
    lattice, model, history = _strip(500, 8, dx, periodic_y=True)
    x, _ = lattice.coordinates()
    x0, width = 150e-3, 10 * dx
    u0 = np.zeros((2,) + lattice.shape)
    u0[0] = 1e-6 * np.exp(-(((x - x0) / width) ** 2))
    state = advance(model, jaxpd.initial_state(model, history, u0), dt, 400)
    p1 = _peak(x[4], np.asarray(state.u[0, 4]), x0, dx)
    state = advance(model, state, dt, 1600)
    p2 = _peak(x[4], np.asarray(state.u[0, 4]), x0, dx)
    speed = (p2 - p1) / (1600 * dt)
    expected = float(jaxpd.longitudinal_speed(model.material)) * np.sqrt(C11_RATIO_FULL_VOLUME)
    assert speed == pytest.approx(expected, rel=0.02)
    assert np.max(np.abs(np.asarray(state.u[1]))) < 1e-12 * np.max(np.abs(u0))  # plane wave stays plane


def test_energy_is_conserved_without_breaking(x64):
    dx, dt = 1e-3, 25e-9
    lattice, model, history = _strip(60, 40, dx)
    x, y = lattice.coordinates()
    bump = 1e-6 * np.exp(-(((x - 30e-3) ** 2 + (y - 20e-3) ** 2) / (5e-3) ** 2))
    state = jaxpd.initial_state(model, history, np.stack([bump, 0.5 * bump]))

    drift, moved, _ = energy_drift(model, state, lambda s: advance(model, s, dt, 100), 20)  # 2000 steps
    assert moved > 0.3  # the energy really moves between strain and motion
    assert drift < 5e-3
