"""Is an adaptive switch consistent? A pulse crossing a PD region that grows and shrinks, no fracture.

:func:`switch_consistency` sends a plane P pulse along a plate, moves a PD disc in its way every
few steps (:meth:`~jaxpd.adaptive.AdaptiveDivision.move`, the transfer of a real switch), and
measures how consistent a switch is (docs/adaptive.md):

* the jump of the total energy E = W(u) + ½ vᵀM v at each switch, relative to E just before, with W
  the model's elastic energy (:meth:`~jaxpd.adaptive.AdaptiveModel.elastic_energy`: the PD nodes'
  share of the bond energies plus the XFE nodes' share of the element energies). ½ uᵀK u is not
  used: the coupled K is not symmetric, so it changes under a rigid translation of the plate;
* the reflected amplitude: behind the pulse, the largest gap |u_x − u_x,ref| between the switching
  run and the same model without PD (pure XFE, no switch), relative to the pulse amplitude.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from jaxpd.adaptive.region import mark_disc
from jaxpd.problem import Problem, discretise
from jaxpd.solve import simulate
from jaxpd.solve.adjoint import DirectAdjoint


@jax.jit
def _energy(model, state) -> jnp.ndarray:
    """W(u) + ½ vᵀM v (J) of ``state`` on ``model`` (module docstring)."""
    return model.elastic_energy(state.u, state.bonds) + model.kinetic_energy(state.v)


def switch_consistency(*, dx: float = 0.5e-3, horizon: float = 2e-3, length: float = 80e-3,
                       height: float = 20e-3, width: float = 6e-3, radius: float = 8e-3, switches: int = 8,
                       dtype: str = "float64") -> dict:
    """Energy jumps and reflection of switches on a pulse (module docstring); lengths in m.

    A Gaussian pulse of half-width ``width`` runs in +x from a quarter of the plate's
    ``length``; a PD disc in the middle of the plate has radius ``radius`` and ``radius``/2 on
    alternate switches, ``switches`` of them while the pulse crosses it (Duran 50, bonds
    unbreakable). Returns ``energy_jumps`` (each switch's |ΔE|/E), ``max_energy_jump`` and
    ``reflection`` (dimensionless), with the run's numbers.
    """
    spec = dict(name="pulse", body=[{"add": {"rectangle": [0.0, 0.0, length, height]}}],
                material={"preset": "duran50", "s_c": 1.0}, discretisation=dict(dx=dx, horizon=horizon),
                time=dict(dt=25e-9 * dx / 0.5e-3, t_end=1e-6, dump_interval=1e-6),
                model={"kind": "adaptive", "dtype": dtype})
    sim = discretise(Problem.from_dict(spec))
    division, lattice, material = sim.adapt, sim.lattice, sim.model.material
    x, _ = lattice.coordinates()
    speed = math.sqrt(float(material.E) / (float(material.rho) * (1 - float(material.nu) ** 2)))
    x0, amplitude = length / 4, 1e-6
    shape = amplitude * np.exp(-(((x - x0) / width) ** 2))
    u = np.zeros((2,) + lattice.shape)
    v = np.zeros_like(u)
    u[0], v[0] = shape, speed * 2 * (x - x0) / width ** 2 * shape  # u(x − ct): v = −c u'
    crossing = (length / 2 + radius - x0 + 2 * width) / speed  # until the pulse is past the disc
    chunk = max(1, int(round(crossing / sim.dt / switches)))
    none = np.zeros(lattice.shape, bool)
    model, state = division.move(sim.model, sim.state, none)
    zeros = state.u[1]
    state = dataclasses.replace(state, u=(jnp.asarray(u, model.dtype), zeros), v=(jnp.asarray(v, model.dtype), zeros))
    reference = state  # every chunk below starts with a zero step: the acceleration of the pulse, of each switch
    jumps = []
    for k in range(switches):
        disc = np.zeros(lattice.shape, bool)
        mark_disc(disc, lattice, (length / 2, height / 2), radius if k % 2 == 0 else radius / 2)
        before = float(_energy(model, state))
        model, state = division.move(model, state, disc)
        jumps.append(abs(float(_energy(model, state)) - before) / before)
        state = simulate(model, state, sim.scheme, sim.dt, n_steps=chunk, adjoint=DirectAdjoint(), restart=True).state
    model, state = division.move(model, state, none)
    reference = simulate(model, reference, sim.scheme, sim.dt, n_steps=chunk * switches, adjoint=DirectAdjoint(),
                         restart=True).state
    behind = x < x0 + speed * float(state.t) - 3 * width
    gap = np.abs(np.asarray(state.u[0][0]) - np.asarray(reference.u[0][0]))[behind]
    return dict(energy_jumps=jumps, max_energy_jump=max(jumps), reflection=float(gap.max() / amplitude),
                steps=chunk * switches, pd_nodes=[e["n_pd_nodes"] for e in division.events], dtype=dtype)
