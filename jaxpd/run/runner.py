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

from jaxpd.checks import require, require_flag, warn
from jaxpd.io.hdf5 import DAMAGE_DTYPE, FIELDS, DumpWriter, read, read_checkpoint, require_idle
from jaxpd.observe import CrackHistory
from jaxpd.pd.table import BondTable, bond_table, intact_flags
from jaxpd.arrays import to_host
from jaxpd.run.devices import placed_state, whole_state
from jaxpd.run.simulation import Simulation, require_simulation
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
    - ``displacement`` (m) and ``velocity`` (m/s): ``(n_dumps, 2, ny, nx)`` nodal fields of every
      dump in the run's dtype (``[dump, (x, y), row, column]``); ``bonds``: the model's
      :class:`~jaxpd.pd.table.BondTable` (None without PD bonds); ``bond_intact``:
      ``(n_dumps, n_bonds)`` bool, which of them are intact at each dump. All None when the run
      was made with ``keep_fields=False``, or resumed from a file that did not save its fields.
    """

    simulation: Simulation
    times: np.ndarray
    damage: np.ndarray
    n_broken: np.ndarray
    cracks: list[CrackHistory]
    state: State
    summary: dict
    displacement: np.ndarray | None = None
    velocity: np.ndarray | None = None
    bonds: BondTable | None = None
    bond_intact: np.ndarray | None = None


def _bonds(sim: Simulation) -> BondTable | None:
    """The bond table of ``sim``'s model (None without bonds), pre-cracks from its initial state."""
    return None if sim.model.pd_window() is None else bond_table(sim.model, sim.lattice, sim.state.bonds)


def _fields(model, state: State, bonds: BondTable | None) -> dict:
    """The arrays of :data:`~jaxpd.io.hdf5.FIELDS` at ``state`` (host numpy, the run's dtype)."""
    out = dict(displacement=to_host(model.grid_displacement(state.u)),
               velocity=to_host(model.grid_displacement(state.v)))
    if bonds is not None:
        out["bond_intact"] = intact_flags(model, state.bonds)
    return out


def _krylov_summary(krylov) -> dict:
    """Summary entries from BiCGSTAB totals ``(sum, steps, max)`` (none for the explicit scheme)."""
    total, count, largest = (int(k) for k in krylov)
    if not count:
        return {}
    return dict(krylov_iterations_mean=total / count, krylov_iterations_max=largest)


class _Progress:
    """The progress bar of a run (process 0's): steps, their rate and the time left (tqdm's), and
    the throughput in directed bond updates per second (two per bond and step) of the last chunk."""

    def __init__(self, sim: Simulation, done: int, updates_per_step: int):
        from tqdm import tqdm

        self.updates_per_step = updates_per_step
        self.bar = tqdm(total=sim.n_steps, initial=done, unit="step", file=sys.stderr, leave=False)

    def update(self, steps: int, wall_s: float) -> None:
        if self.updates_per_step and wall_s > 0:
            self.bar.set_postfix_str(f"{self.updates_per_step * steps / wall_s / 1e9:.2f}e9 bond updates/s",
                                     refresh=False)
        self.bar.update(steps)

    def close(self) -> None:
        self.bar.close()


def run(sim: Simulation, out=None, *, save_fields: bool = False, keep_fields: bool = True,
        progress: bool | None = None, checkpoint_every: int = 1, overwrite: bool = False) -> Result:
    """Run ``sim``; dump every ``sim.dump_every`` steps (and at t = 0) to ``out`` (HDF5) if given.

    An existing ``out`` is refused (ValueError) unless ``overwrite``, and always while another
    process has it open: a second run never empties the first one's file. A run split over
    several processes (:func:`jaxpd.shard`) is run by each of them; process 0 writes ``out``.

    Fields: the nodal displacement and velocity and the bonds' intact flags of every dump are
    kept in the :class:`Result` (``keep_fields``; about (32 + n_bonds/n_nodes) bytes per node and
    dump in float64) and written to ``out`` with ``save_fields`` (see :mod:`jaxpd.io.hdf5`).
    ``progress``: show a progress bar (default: when stderr is a terminal). ``checkpoint_every``:
    save the full integrator state to ``out`` after every that many dumps (and after the first
    and last), so that :func:`resume` can finish an interrupted run; 0: never. The default, every
    dump, costs one write of the state (u, v, a and the bond history: ~30 MB at 400,000 nodes in
    float64; ~20 ms) per dump interval, small next to the interval's steps. Raises a
    :class:`RunError` (:class:`InstabilityError`, :class:`SolverError`, :class:`CapacityError`)
    when the state stops being healthy; the file keeps every dump before that. Warnings of the
    summary (damage away from the tracked cracks) are also issued as :class:`~jaxpd.checks.JaxpdWarning`.
    """
    require_simulation("sim", sim)
    for name, flag in dict(save_fields=save_fields, keep_fields=keep_fields, overwrite=overwrite).items():
        require_flag(name, flag)
    require(isinstance(checkpoint_every, int) and 0 <= checkpoint_every <= MAX_CHECKPOINT_EVERY,
            f"checkpoint_every must be an integer in [0, {MAX_CHECKPOINT_EVERY}], got {checkpoint_every!r}")
    if sim.adapt is not None:
        sim.adapt.reset(sim.model)  # a second run of the same simulation starts from the first region
    bonds = _bonds(sim) if (save_fields or keep_fields) else None
    region = sim.model.region()  # on every process: it reads bond arrays split over them
    writer = (DumpWriter(out, sim.lattice, case=sim.name, config=sim.config, region=region,
                         fields=sim.model.dtype if save_fields else None, bonds=bonds, overwrite=overwrite,
                         moving_region=sim.adapt is not None)
              if out is not None and jax.process_index() == 0 else _OtherProcess() if out is not None else None)
    dumps = dict(times=[], damage=[], n_broken=[], **({name: [] for name in FIELDS} if keep_fields else {}))
    return _loop(sim, sim.state, writer, dumps, bonds, checkpoint_every=checkpoint_every, wall=0.0,
                 krylov=np.zeros(3, np.int64), save_fields=save_fields, progress=progress)


def _pieces(chunk: int, every: int | None) -> list[int]:
    """A chunk of steps cut into runs of ``every`` steps (the last one shorter), or whole."""
    if every is None:
        return [chunk]
    return [every] * (chunk // every) + ([chunk % every] if chunk % every else [])


class _OtherProcess:
    """The writer of a process other than 0 in a run split over processes: it gathers what
    process 0 writes (the gathers are collective) and writes nothing."""

    def append(self, *args, **kwargs):
        pass

    checkpoint = finish = close = append


def _leaf_paths(tree) -> list[str]:
    """The key path of each leaf of ``tree``, in ``jax.tree.leaves`` order."""
    return [jax.tree_util.keystr(p) for p, _ in jax.tree_util.tree_flatten_with_path(tree)[0]]


def resume(path, sim: Simulation, *, progress: bool | None = None) -> Result:
    """Finish the interrupted run of ``sim`` in the jaxpd file ``path`` from its latest checkpoint.

    ``sim`` must be the simulation that wrote the file (same state layout; :func:`jaxpd.resume`
    rebuilds it from the problem stored in the file). Dumps written
    after the checkpoint are dropped, the run goes on to its end appending to ``path`` (with the
    file's checkpoint interval and displacement setting), and the summary is written as by
    :func:`run`, from all dumps. A float64 run needs ``jax_enable_x64``. Resuming a finished file
    rewrites its summary. Raises ValueError if ``path`` is not a jaxpd file with a checkpoint or
    its state does not fit ``sim``, or another process is still writing it. The result has the
    fields (:class:`Result`) when the file saved them, else None.
    """
    require_simulation("sim", sim)
    require(sim.adapt is None, "resuming an adaptive run is not supported: the checkpoint keeps the state, not "
            "the region and crack tracks it was switched with; run it again")
    require_idle(path)
    ckpt = read_checkpoint(path)
    data = read(path)
    whole = whole_state(sim, sim.state)
    template, treedef = jax.tree.flatten(whole)
    stored = [(p, a.shape, a.dtype) for p, a in zip(ckpt.paths, ckpt.leaves)]
    expected = [(p, a.shape, a.dtype) for p, a in zip(_leaf_paths(whole), template)]
    if stored != expected:
        bad = next((s, e) for s, e in itertools.zip_longest(stored, expected) if s != e)
        raise ValueError(f"the checkpoint of {path!s} does not fit the rebuilt simulation: stored leaf {bad[0]}, "
                         f"expected {bad[1]} (a float64 run needs jax_enable_x64)")
    state = placed_state(sim, jax.tree.unflatten(treedef, [jnp.asarray(leaf) for leaf in ckpt.leaves]))
    n = ckpt.n_dumps
    saved = data.displacement is not None
    dumps = dict(times=list(data.times[:n]), damage=list(data.damage[:n]), n_broken=[int(b) for b in data.n_broken[:n]])
    dumps.update({name: list(getattr(data, name)[:n]) for name in FIELDS if getattr(data, name) is not None})
    writer = DumpWriter.reopen(path, n) if jax.process_index() == 0 else _OtherProcess()
    return _loop(sim, state, writer, dumps, data.bonds, checkpoint_every=ckpt.every,
                 wall=ckpt.wall_s, krylov=ckpt.krylov, save_fields=saved, progress=progress)


def _loop(sim: Simulation, state: State, writer, dumps: dict, bonds: BondTable | None, *, checkpoint_every, wall,
          krylov, save_fields, progress) -> Result:
    """Advance ``state`` (taken after ``len(dumps["times"])`` dumps) to the end of ``sim``, one
    :func:`~jaxpd.solve.simulate` call per dump interval.

    ``dumps``: lists of the dumps so far, ``times``, ``damage``, ``n_broken`` and the
    :data:`~jaxpd.io.hdf5.FIELDS` the result keeps (empty: a new run, and ``state`` is dumped
    first); ``bonds``: the model's bond table, for the bond fields; ``wall`` (s) and ``krylov``
    (BiCGSTAB sum, steps, max): totals so far.
    """
    model = sim.model
    krylov = np.array(krylov, np.int64)
    if progress is None:
        progress = sys.stderr.isatty()
    paths = _leaf_paths(state)  # the same key paths as the whole state's
    start = time.perf_counter()
    kept = [name for name in FIELDS if name in dumps]

    def dump(s: State):
        damage, n_broken = _observe(model, s)
        damage, n_broken = to_host(damage).astype(DAMAGE_DTYPE), to_host(n_broken)
        t = int(s.step) * sim.dt
        dumps["times"].append(t)
        dumps["damage"].append(damage)
        dumps["n_broken"].append(int(round(float(n_broken))))
        fields = _fields(model, s, bonds) if (kept or save_fields) else {}
        for name in kept:
            dumps[name].append(fields.get(name))
        if writer is None:
            return
        writer.append(t, int(s.step), dumps["n_broken"][-1], damage, model.region() if sim.adapt is not None else None, **fields)
        k = len(dumps["times"]) - 1
        if checkpoint_every and (k % checkpoint_every == 0 or int(s.step) == sim.n_steps):
            writer.checkpoint([to_host(leaf) for leaf in jax.tree.leaves(whole_state(sim, s))], paths, n_dumps=k + 1,
                              every=checkpoint_every, wall_s=wall + time.perf_counter() - start, krylov=krylov)

    done = int(state.step)
    bar = None
    if progress or jax.process_count() > 1:  # every process of several counts: it reads bond arrays split over them
        updates_per_step = 2 * sim.model.counts()["n_bonds"]
        bar = _Progress(sim, done, updates_per_step) if progress and jax.process_index() == 0 else None
    try:
        raise_for(state.result, int(state.failed_step), sim)
        if not dumps["times"]:
            dump(state)
        while done < sim.n_steps:
            chunk = min(sim.dump_every, sim.n_steps - done)
            chunk_start = time.perf_counter()
            for piece in _pieces(chunk, None if sim.adapt is None else sim.adapt.switch_every):
                if sim.adapt is not None:  # a switch before every chunk but the run's first
                    if int(state.step) > 0:
                        model, state = sim.adapt.switch(model, state)
                    sim.adapt.stepped(piece, model, state)
                solution = simulate(model, state, sim.scheme, sim.dt, n_steps=piece, adjoint=DirectAdjoint(),
                                    restart=sim.adapt is not None)
                state = solution.state
                if "krylov_iterations" in solution.stats:
                    its = to_host(solution.stats["krylov_iterations"])
                    krylov[:2] += (int(its.sum()), its.size)
                    krylov[2] = max(krylov[2], int(its.max()))
                raise_for(solution.result, int(state.failed_step), sim)
            done += chunk
            dump(state)
            if bar is not None:
                bar.update(chunk, time.perf_counter() - chunk_start)
        jax.block_until_ready(state)
        times, damage = np.asarray(dumps["times"]), np.stack(dumps["damage"])
        summary, histories = summarize_simulation(sim, times, damage,
                                                  wall_s=wall + time.perf_counter() - start, **_krylov_summary(krylov))
        if sim.adapt is not None:
            summary["adaptive"] = sim.adapt.report()
        if writer is not None:
            writer.finish(summary)
        for message in summary.get("warnings", []):
            warn(message)
    finally:
        if bar is not None:
            bar.close()
        if writer is not None:
            writer.close()
    fields = {name: None if dumps[name][0] is None else np.stack(dumps[name]) for name in kept}
    return Result(simulation=sim, times=times, damage=damage, n_broken=np.asarray(dumps["n_broken"]), cracks=histories,
                  state=state, summary=summary, bonds=bonds if kept else None, **fields)
