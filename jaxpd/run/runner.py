"""The host loop: advance a :class:`~jaxpd.run.Simulation` one dump at a time with
:func:`~jaxpd.solve.simulate`, write each dump and restart checkpoints, stop on a failed result,
report progress, summarise; and restart an interrupted run from its file (:func:`resume`)."""

from __future__ import annotations

import dataclasses
import itertools
import sys
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from jaxpd.checks import require, warn
from jaxpd.io.hdf5 import DAMAGE_DTYPE, DumpWriter, read, read_checkpoint, require_idle
from jaxpd.observe import CrackHistory
from jaxpd.run.simulation import Simulation
from jaxpd.run.summary import summarize_simulation
from jaxpd.solve import RESULTS, DirectAdjoint, State, simulate

#: Largest ``checkpoint_every`` (the HDF5 attribute is an int32).
MAX_CHECKPOINT_EVERY = 2**31 - 1


class RunError(RuntimeError):
    """A run stopped because its state stopped being healthy (:class:`~jaxpd.solve.RESULTS`).

    ``result``: the RESULTS item; ``step``: the first bad step; ``t``: its time (s).
    """

    def __init__(self, result: RESULTS, step: int, dt: float):
        self.result, self.step, self.t = result, step, step * dt
        super().__init__(f"run stopped at step {step} (t = {self.t:.4g} s): {RESULTS[result]}")


class InstabilityError(RunError):
    """The run became unstable or non-finite (see :func:`jaxpd.solve.state.step_outcome`)."""

    def __init__(self, result: RESULTS, step: int, dt: float, stable_dt: float):
        super().__init__(result, step, dt)
        hint = (f"dt = {dt:.4g} s is above the stable step {stable_dt:.4g} s: reduce it" if dt > stable_dt else
                f"dt = {dt:.4g} s is below the stable step {stable_dt:.4g} s, so look at the load, "
                "the material and the boundary conditions (a load in the wrong unit?)")
        self.args = (f"{self.args[0]}; {hint}",)


class SolverError(RunError):
    """The implicit scheme's Krylov solve did not converge."""


class CapacityError(RunError):
    """A fixed-capacity table of the model was too small."""


def raise_for(result: RESULTS, failed_step: int, sim: Simulation) -> None:
    """Raise the :class:`RunError` that ``result`` (a scalar RESULTS item) names, if any."""
    if bool(result == RESULTS.successful):
        return
    if bool((result == RESULTS.unstable) | (result == RESULTS.non_finite)):
        raise InstabilityError(result, failed_step, sim.dt, sim.model.stable_dt())
    raise (SolverError if bool(result == RESULTS.solver_failed) else CapacityError)(result, failed_step, sim.dt)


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
    - ``state``: the final :class:`~jaxpd.solve.State`; ``summary``: the JSON summary.
    """

    simulation: Simulation
    times: np.ndarray
    damage: np.ndarray
    n_broken: np.ndarray
    cracks: list[CrackHistory]
    state: State
    summary: dict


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
        checkpoint_every: int = 1, overwrite: bool = False) -> Result:
    """Run ``sim``; dump every ``sim.dump_every`` steps (and at t = 0) to ``out`` (HDF5) if given.

    An existing ``out`` is refused (ValueError) unless ``overwrite``, and always while another
    process has it open: a second run never empties the first one's file.

    ``progress``: show a progress bar (default: when stderr is a terminal). ``checkpoint_every``:
    save the full integrator state to ``out`` after every that many dumps (and after the first
    and last), so that :func:`resume` can finish an interrupted run; 0: never. The default, every
    dump, costs one write of the state (u, v, a and the bond history: ~30 MB at 400,000 nodes in
    float64; ~20 ms) per dump interval, small next to the interval's steps. Raises a
    :class:`RunError` (:class:`InstabilityError`, :class:`SolverError`, :class:`CapacityError`)
    when the state stops being healthy; the file keeps every dump before that. Warnings of the
    summary (damage away from the tracked cracks) are also issued as :class:`~jaxpd.checks.JaxpdWarning`.
    """
    require(isinstance(checkpoint_every, int) and 0 <= checkpoint_every <= MAX_CHECKPOINT_EVERY,
            f"checkpoint_every must be an integer in [0, {MAX_CHECKPOINT_EVERY}], got {checkpoint_every!r}")
    writer = (DumpWriter(out, sim.lattice, case=sim.name, config=_file_config(sim), region=sim.model.region(),
                         displacement=save_displacement, overwrite=overwrite)
              if out is not None else None)
    return _loop(sim, sim.state, writer, ([], [], []), checkpoint_every=checkpoint_every, wall=0.0,
                 krylov=np.zeros(3, np.int64), save_displacement=save_displacement, progress=progress)


def _file_config(sim: Simulation) -> dict:
    """The configuration written to the output: ``sim.config`` and, if any, its ``recipe``."""
    return dict(sim.config, recipe=sim.recipe) if sim.recipe is not None else dict(sim.config)


def _leaf_paths(tree) -> list[str]:
    """The key path of each leaf of ``tree``, in ``jax.tree.leaves`` order."""
    return [jax.tree_util.keystr(p) for p, _ in jax.tree_util.tree_flatten_with_path(tree)[0]]


def resume(path, sim: Simulation, *, progress: bool | None = None) -> Result:
    """Finish the interrupted run of ``sim`` in the jaxpd file ``path`` from its latest checkpoint.

    ``sim`` must be the simulation that wrote the file (same state layout; for the built-in cases
    :func:`jaxpd.cases.resume` rebuilds it from the recipe stored in the file). Dumps written
    after the checkpoint are dropped, the run goes on to its end appending to ``path`` (with the
    file's checkpoint interval and displacement setting), and the summary is written as by
    :func:`run`, from all dumps. A float64 run needs ``jax_enable_x64``. Resuming a finished file
    rewrites its summary. Raises ValueError if ``path`` is not a jaxpd file with a checkpoint or
    its state does not fit ``sim``, or another process is still writing it.
    """
    require_idle(path)
    ckpt = read_checkpoint(path)
    data = read(path)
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
    """Advance ``state`` (taken after ``len(dumps[0])`` dumps) to the end of ``sim``, one
    :func:`~jaxpd.solve.simulate` call per dump interval.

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
    try:
        raise_for(state.result, int(state.failed_step), sim)
        if not times:
            dump(state)
        while done < sim.n_steps:
            chunk = min(sim.dump_every, sim.n_steps - done)
            solution = simulate(model, state, sim.scheme, sim.dt, n_steps=chunk, adjoint=DirectAdjoint())
            state = solution.state
            if "krylov_iterations" in solution.stats:
                its = np.asarray(solution.stats["krylov_iterations"])
                krylov[:2] += (int(its.sum()), its.size)
                krylov[2] = max(krylov[2], int(its.max()))
            raise_for(solution.result, int(state.failed_step), sim)
            done += chunk
            dump(state)
            if bar is not None:
                bar.update(chunk)
        jax.block_until_ready(state)
        summary, histories = summarize_simulation(sim, np.asarray(times), np.stack(damages),
                                                  wall_s=wall + time.perf_counter() - start, **_krylov_summary(krylov))
        if writer is not None:
            writer.finish(summary)
        for message in summary.get("warnings", []):
            warn(message)
    finally:
        if bar is not None:
            bar.close()
        if writer is not None:
            writer.close()
    return Result(simulation=sim, times=np.asarray(times), damage=np.stack(damages), n_broken=np.asarray(broken),
                  cracks=histories, state=state, summary=summary)
