"""The host loop: advance a :class:`~jaxpd.simulation.Simulation` one dump at a time, write
each dump and restart checkpoints, watch for instability, report progress, summarise; and
restart an interrupted run from its file (:func:`resume`)."""

from __future__ import annotations

import dataclasses
import itertools
import sys
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxpd.checks import require
from jaxpd.implicit import ImplicitNewmark, advance_implicit
from jaxpd.integrate import State, advance
from jaxpd.io import DAMAGE_DTYPE, DumpWriter, read, read_checkpoint
from jaxpd.observe import CrackHistory, crack_history
from jaxpd.simulation import Simulation


class SolverError(RuntimeError):
    """The implicit scheme's Krylov solve did not converge."""


class InstabilityError(RuntimeError):
    """The run became unstable (see :func:`jaxpd.integrate.healthy`); ``step`` is the first bad step."""

    def __init__(self, step: int, dt: float):
        self.step = step
        super().__init__(
            f"run became unstable (a speed reached the bar wave speed sqrt(E/rho)) at step {step} "
            f"(t = {step * dt:.4g} s); "
            "reduce dt below the stable step"
        )


@eqx.filter_jit
def _observe(model, state: State):
    return model.damage(state.bonds), model.n_broken(state.bonds)


@dataclasses.dataclass
class Result:
    """What :func:`run` returns.

    - ``times``: ``(n_dumps,)`` (s); ``damage``: ``(n_dumps, ny, nx)``, float32 as dumped (the
      summary is computed from these, so a resumed run and ``jaxpd info`` agree with it);
      ``n_broken``: ``(n_dumps,)``.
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


def summarize_simulation(sim: Simulation, times, damage, *, wall_s: float, status: str = "ok",
                         **extra) -> tuple[dict, list[CrackHistory]]:
    """:func:`summarize` of a run of ``sim``, with the simulation's and its model's facts
    (case, dtype, steps, bond and node counts, scheme, Δt), ``wall_s`` (s), ``status`` and ``extra``."""
    model = sim.model
    return summarize(
        times, damage, model.lattice, sim.cracks, case=sim.name, dtype=sim.dtype, n_steps=sim.n_steps,
        n_bonds=model.n_bonds, n_pd_nodes=model.n_pd_nodes, n_xfe_nodes=model.n_xfe_nodes,
        n_cut_elements=model.n_cut_elements, scheme=sim.scheme, wall_s=wall_s, **extra, dt_s=sim.dt, status=status,
    )


def _krylov_summary(krylov) -> dict:
    """Summary entries from BiCGSTAB totals ``(sum, steps, max)`` (none for the explicit scheme)."""
    total, count, largest = (int(k) for k in krylov)
    if not count:
        return {}
    return dict(krylov_iterations_mean=total / count, krylov_iterations_max=largest)


def _progress(total, done, enabled):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=done, unit="step", file=sys.stderr, leave=False)


def run(sim: Simulation, out=None, *, save_displacement: bool = False, progress: bool | None = None,
        checkpoint_every: int = 1) -> Result:
    """Run ``sim``; dump every ``sim.dump_every`` steps (and at t = 0) to ``out`` (HDF5) if given.

    ``progress``: show a progress bar (default: when stderr is a terminal). ``checkpoint_every``:
    save the full integrator state to ``out`` after every that many dumps (and after the first
    and last), so that :func:`resume` can finish an interrupted run; 0: never. The default, every
    dump, costs one write of the state (u, v, a and the bond history: ~30 MB at 400,000 nodes in
    float64; ~20 ms) per dump interval, small next to the interval's steps. Raises
    :class:`InstabilityError` if the state stops being finite; the file keeps every dump before
    that.
    """
    require(isinstance(checkpoint_every, int) and checkpoint_every >= 0,
            f"checkpoint_every must be an integer >= 0, got {checkpoint_every!r}")
    model = sim.model
    writer = (DumpWriter(out, model.lattice, case=sim.name, config=sim.config, region=model.region(),
                         displacement=save_displacement)
              if out is not None else None)
    return _loop(sim, sim.state, writer, ([], [], []), checkpoint_every=checkpoint_every, wall=0.0,
                 krylov=np.zeros(3, np.int64), save_displacement=save_displacement, progress=progress)


def _leaf_paths(tree) -> list[str]:
    """The key path of each leaf of ``tree``, in ``jax.tree.leaves`` order."""
    return [jax.tree_util.keystr(p) for p, _ in jax.tree_util.tree_flatten_with_path(tree)[0]]


def _case_options(config: dict) -> dict:
    """Keyword arguments of the built-in case function that rebuild the run of ``config``."""
    dt = config["dt_s"]
    load = config["load_pa"] if "load_pa" in config else config["impact_velocity_m_s"]
    return dict(case=config["paper_case"], model=config["model"], dtype=config["dtype"], dx=config["dx_m"],
                horizon=config["horizon_m"], load=load, dt=dt, t_end=config["t_end_s"],
                dump_interval=config["dump_every"] * dt, partial_volume=config["partial_volume"],
                scheme=config["scheme"], allow_unstable=dt > config["stable_dt_s"], G_c=config.get("G_c_j_m2"),
                s_c=config.get("s_c"), material=config.get("material"))


def resume(path, sim: Simulation | None = None, *, progress: bool | None = None) -> Result:
    """Finish the interrupted run in the jaxpd file ``path`` from its latest checkpoint.

    The simulation is rebuilt from the file's case name and configuration (or given as ``sim``,
    for runs not made from a built-in case; it must have the same state layout); dumps written
    after the checkpoint are dropped, the run goes on to its end appending to ``path`` (with the
    file's checkpoint interval and displacement setting), and the summary is written as by
    :func:`run`, from all dumps. A float64 run needs ``jax_enable_x64``. Resuming a finished file
    rewrites its summary. Raises ValueError if ``path`` is not a jaxpd file with a checkpoint or
    its state does not fit ``sim``.
    """
    from jaxpd.cases import get_case

    ckpt = read_checkpoint(path)
    data = read(path)
    if sim is None:
        try:
            options = _case_options(data.config)
        except KeyError as err:
            raise ValueError(f"file {path!s} does not record the built-in case option {err}; "
                             "pass the simulation to resume()") from None
        sim = get_case(data.case, **options)
    template, treedef = jax.tree.flatten(sim.state)
    stored = [(p, a.shape, a.dtype) for p, a in zip(ckpt.paths, ckpt.leaves)]
    expected = [(p, a.shape, a.dtype) for p, a in zip(_leaf_paths(sim.state), template)]
    if stored != expected:
        bad = next((s, e) for s, e in itertools.zip_longest(stored, expected) if s != e)
        raise ValueError(f"the checkpoint of {path!s} does not fit the rebuilt simulation: stored leaf {bad[0]}, "
                         f"expected {bad[1]} (a float64 run needs jax_enable_x64)")
    state = jax.tree.unflatten(treedef, [jnp.asarray(leaf) for leaf in ckpt.leaves])
    n = ckpt.n_dumps
    dumps = (list(data.times[:n]), list(data.damage[:n]), [int(b) for b in data.n_broken[:n]])
    return _loop(sim, state, DumpWriter.reopen(path, n), dumps, checkpoint_every=ckpt.every, wall=ckpt.wall_s,
                 krylov=ckpt.krylov, save_displacement=data.displacement is not None, progress=progress)


def _loop(sim: Simulation, state: State, writer, dumps, *, checkpoint_every, wall, krylov, save_displacement,
          progress) -> Result:
    """Advance ``state`` (taken after ``len(dumps[0])`` dumps) to the end of ``sim``.

    ``dumps``: the lists ``(times, damages, n_broken)`` so far (empty: a new run, and ``state``
    is dumped first); ``wall`` (s) and ``krylov`` (BiCGSTAB sum, steps, max): totals so far.
    """
    model = sim.model
    times, damages, broken = dumps
    krylov = np.array(krylov, np.int64)
    if progress is None:
        progress = sys.stderr.isatty()
    paths = _leaf_paths(state)
    start = time.perf_counter()

    def dump(s: State):
        damage, n_broken = _observe(model, s)
        damage = np.asarray(damage, DAMAGE_DTYPE)
        t = int(s.step) * sim.dt
        times.append(t)
        damages.append(damage)
        broken.append(int(round(float(n_broken))))
        if writer is None:
            return
        displacement = np.asarray(model.grid_displacement(s.u)) if save_displacement else None
        writer.append(t, int(s.step), broken[-1], damage, displacement)
        k = len(times) - 1
        if checkpoint_every and (k % checkpoint_every == 0 or int(s.step) == sim.n_steps):
            writer.checkpoint([np.asarray(leaf) for leaf in jax.tree.leaves(s)], paths, n_dumps=len(times),
                              every=checkpoint_every, wall_s=wall + time.perf_counter() - start, krylov=krylov)

    done = int(state.step)
    bar = _progress(sim.n_steps, done, progress)
    implicit = ImplicitNewmark()
    try:
        if not times:
            dump(state)
        while done < sim.n_steps:
            chunk = min(sim.dump_every, sim.n_steps - done)
            if sim.scheme == "implicit":
                state, its, _ = advance_implicit(model, state, sim.dt, chunk, implicit)
                its = np.asarray(its)
                krylov[:2] += (int(its.sum()), its.size)
                krylov[2] = max(krylov[2], int(its.max()))
            else:
                state = advance(model, state, sim.dt, chunk)
                its = None
            failed = int(state.failed_step)
            if failed >= 0:
                raise InstabilityError(failed, sim.dt)
            if its is not None and its.max() >= implicit.maxiter:
                bad = done + 1 + int(np.argmax(its >= implicit.maxiter))
                raise SolverError(f"BiCGSTAB did not converge in {implicit.maxiter} iterations at step {bad}")
            done += chunk
            dump(state)
            if bar is not None:
                bar.update(chunk)
        jax.block_until_ready(state)
        summary, histories = summarize_simulation(sim, np.asarray(times), np.stack(damages),
                                                  wall_s=wall + time.perf_counter() - start, **_krylov_summary(krylov))
        if writer is not None:
            writer.finish(summary)
    finally:
        if bar is not None:
            bar.close()
        if writer is not None:
            writer.close()
    return Result(simulation=sim, times=np.asarray(times), damage=np.stack(damages), n_broken=np.asarray(broken),
                  cracks=histories, state=state, summary=summary)
