"""The host loop: advance a :class:`~jaxpd.simulation.Simulation` one dump at a time, write
each dump, watch for instability, report progress, summarise."""

from __future__ import annotations

import dataclasses
import sys
import time

import equinox as eqx
import jax
import numpy as np

from jaxpd.implicit import ImplicitNewmark, advance_implicit
from jaxpd.integrate import State, advance
from jaxpd.io import DumpWriter
from jaxpd.observe import CrackHistory, crack_history
from jaxpd.simulation import Simulation


class SolverError(RuntimeError):
    """The implicit scheme's Krylov solve did not converge."""


class InstabilityError(RuntimeError):
    """The state became NaN or infinite; ``step`` is the first bad step."""

    def __init__(self, step: int, dt: float):
        self.step = step
        super().__init__(
            f"run became unstable (non-finite state) at step {step} (t = {step * dt:.4g} s); "
            "reduce dt below the stable step"
        )


@eqx.filter_jit
def _observe(model, state: State):
    return model.damage(state.bonds), model.n_broken(state.bonds)


@dataclasses.dataclass
class Result:
    """What :func:`run` returns.

    - ``times``: ``(n_dumps,)`` (s); ``damage``: ``(n_dumps, ny, nx)``; ``n_broken``: ``(n_dumps,)``.
    - ``cracks``: one :class:`~jaxpd.observe.CrackHistory` per tracked pre-crack.
    - ``state``: the final :class:`~jaxpd.integrate.State`; ``summary``: the JSON summary.
    """

    simulation: Simulation
    times: np.ndarray
    damage: np.ndarray
    n_broken: np.ndarray
    cracks: list[CrackHistory]
    state: State
    summary: dict


#: Growth (m) that counts as crack initiation, in lattice spacings.
INITIATION_GROWTH_DX = 2
#: Length of crack growth (m) over which the crack angle is measured.
ANGLE_LENGTH = 20e-3


def _finite_or_none(value: float):
    return float(value) if np.isfinite(value) else None


def summarize(times, damage, lattice, cracks, **extra) -> tuple[dict, list[CrackHistory]]:
    """The run summary (JSON-ready) and crack histories from dumped damage fields.

    Per tracked crack: branch point, tips at the last dump and at every dump, speeds (Eq. 40), the
    initiation time (first dump with the tip more than 2Δx from the pre-crack's end) and the angle
    of its first 20 mm of growth to the +x axis.
    """
    histories = [crack_history(times, damage, lattice, c) for c in cracks]
    summary = dict(n_nodes=lattice.n_nodes, n_dumps=len(times), t_last_s=float(times[-1]) if len(times) else 0.0)
    summary.update(extra)
    per_crack = []
    for h in histories:
        per_crack.append(dict(
            branch_x_m=None if h.branch_point is None else float(h.branch_point[0]),
            tip_x_m=[float(v) for v in h.tips[-1][:, 0]],
            tip_y_m=[float(v) for v in h.tips[-1][:, 1]],
            max_speed_m_s=h.max_speed,
            speeds_m_s=[None if not np.isfinite(v) else float(v) for v in h.speeds],
            tips_m=[tips.tolist() for tips in h.tips],
            initiation_time_s=_finite_or_none(h.growth_time(INITIATION_GROWTH_DX * lattice.dx)),
            crack_angle_deg=_finite_or_none(h.angle_deg(ANGLE_LENGTH)),
        ))
    if per_crack:
        summary.update({k: per_crack[0][k] for k in ("branch_x_m", "tip_x_m", "max_speed_m_s")})
        summary.update({k: [c[k] for c in per_crack] for k in ("initiation_time_s", "crack_angle_deg")})
    summary["cracks"] = per_crack
    return summary, histories


def _krylov_summary(iterations) -> dict:
    if not iterations:
        return {}
    its = np.concatenate(iterations)
    return dict(krylov_iterations_mean=float(its.mean()), krylov_iterations_max=int(its.max()))


def _progress(total, enabled):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="step", file=sys.stderr, leave=False)


def run(sim: Simulation, out=None, *, save_displacement: bool = False, progress: bool | None = None) -> Result:
    """Run ``sim``; dump every ``sim.dump_every`` steps (and at t = 0) to ``out`` (HDF5) if given.

    ``progress``: show a progress bar (default: when stderr is a terminal). Raises
    :class:`InstabilityError` if the state stops being finite; the file keeps every dump
    before that.
    """
    model, state = sim.model, sim.state
    lattice = model.lattice
    if progress is None:
        progress = sys.stderr.isatty()
    writer = (DumpWriter(out, lattice, case=sim.name, config=sim.config, region=model.region(),
                         displacement=save_displacement)
              if out is not None else None)
    times, damages, broken = [], [], []

    def dump(s: State):
        damage, n_broken = _observe(model, s)
        damage = np.asarray(damage)
        t = int(s.step) * sim.dt
        times.append(t)
        damages.append(damage)
        broken.append(int(round(float(n_broken))))
        if writer is not None:
            writer.append(t, int(s.step), broken[-1], damage, np.asarray(model.grid_displacement(s.u)) if save_displacement else None)

    bar = _progress(sim.n_steps, progress)
    implicit = ImplicitNewmark()
    iterations = []
    start = time.perf_counter()
    try:
        dump(state)
        done = 0
        while done < sim.n_steps:
            chunk = min(sim.dump_every, sim.n_steps - done)
            if sim.scheme == "implicit":
                state, its, _ = advance_implicit(model, state, sim.dt, chunk, implicit)
                iterations.append(np.asarray(its))
            else:
                state = advance(model, state, sim.dt, chunk)
            failed = int(state.failed_step)
            if failed >= 0:
                raise InstabilityError(failed, sim.dt)
            if iterations and iterations[-1].max() >= implicit.maxiter:
                bad = done + 1 + int(np.argmax(iterations[-1] >= implicit.maxiter))
                raise SolverError(f"BiCGSTAB did not converge in {implicit.maxiter} iterations at step {bad}")
            done += chunk
            dump(state)
            if bar is not None:
                bar.update(chunk)
        jax.block_until_ready(state)
        wall = time.perf_counter() - start
        summary, histories = summarize(
            np.asarray(times), np.stack(damages), lattice, sim.cracks, case=sim.name, dtype=sim.dtype,
            n_steps=sim.n_steps, n_bonds=model.n_bonds, n_pd_nodes=model.n_pd_nodes, n_xfe_nodes=model.n_xfe_nodes,
            n_cut_elements=model.n_cut_elements, scheme=sim.scheme, wall_s=wall,
            **_krylov_summary(iterations),
            dt_s=sim.dt, status="ok",
        )
        if writer is not None:
            writer.finish(summary)
    finally:
        if bar is not None:
            bar.close()
        if writer is not None:
            writer.close()
    return Result(simulation=sim, times=np.asarray(times), damage=np.stack(damages), n_broken=np.asarray(broken),
                  cracks=histories, state=state, summary=summary)
