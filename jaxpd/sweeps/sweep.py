"""Sweeps: many simulations run as a few vmapped programs, with per-member status.

:func:`sweep` groups the members into *buckets* of one padded shape (:func:`plan_buckets`), runs
each bucket as one batched program (:mod:`jaxpd.sweeps.batch`) sharded over the available devices, and
returns one unpadded result per member. A member whose state stops being finite is marked failed
and frozen; the others go on. Pure-PD members of different lattice size or horizon share a bucket
when padding them to a common capacity (:mod:`jaxpd.sweeps.padding`) wastes at most ``max_waste`` of the
bucket's work; other models (coupled, XFEM) share a bucket only with members of identical shapes.
An adaptive member (its PD region moves on the host between chunks) runs on its own, after the
buckets, in a bucket of one.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
import warnings
from typing import Sequence

import jax
import numpy as np

from jaxpd.arrays import to_host
from jaxpd.checks import JaxpdWarning, require, warn
from jaxpd.io.hdf5 import DAMAGE_DTYPE
from jaxpd.observe import CrackHistory
from jaxpd.run import Simulation, summarize_simulation
from jaxpd.run.simulation import require_simulation
from jaxpd.solve import RESULTS
from jaxpd.sweeps import batch, padding


@dataclasses.dataclass
class MemberResult:
    """One member of a sweep.

    - ``label``; ``simulation`` (unpadded); ``status``: ``"ok"`` or ``"failed"``; ``result``: the
      member's :class:`~jaxpd.solve.RESULTS` message (empty when ok); ``failed_step``: the first
      bad step of a failed member, else None.
    - ``times`` ``(n_dumps,)`` (s), ``damage`` ``(n_dumps, ny, nx)`` float32, ``n_broken``: the
      dumps (a failed member keeps those before its failure); ``cracks``, ``summary``: as
      :class:`jaxpd.run.Result`.
    - ``state``: the final state (the unpadded model's layout; an adaptive member's is on its
      final region's model, ``simulation.adapt.model``, and None when it failed);
      ``bucket``: the index of its bucket;
      ``wall_s``: the bucket's wall time divided among its members (s).
    """

    label: str
    simulation: Simulation
    status: str
    result: str
    failed_step: int | None
    times: np.ndarray
    damage: np.ndarray
    n_broken: np.ndarray
    cracks: list[CrackHistory]
    summary: dict
    state: object
    bucket: int
    wall_s: float


@dataclasses.dataclass
class SweepResult:
    """What :func:`sweep` returns: ``members`` in input order, ``buckets`` (member indices, capacity,
    group size, wall time (s) each) and the total ``wall_s``."""

    members: list[MemberResult]
    buckets: list[dict]
    wall_s: float

    def table(self) -> list[dict]:
        """One row per member: label, status, branch x, largest tip x at the end (m), maximum
        speed (m/s), wall time (s) and bucket."""
        rows = []
        for m in self.members:
            s = m.summary
            tips = s.get("tip_x_m") or []
            rows.append(dict(label=m.label, status=m.status, branch_x_m=s.get("branch_x_m"),
                             tip_x_m=max(tips) if tips else None, max_speed_m_s=s.get("max_speed_m_s"),
                             wall_s=m.wall_s, bucket=m.bucket))
        return rows


def format_table(rows: list[dict]) -> str:
    """A sweep table as aligned text (mm, m/s, s)."""

    def mm(v):
        return "-" if v is None else f"{1e3 * v:.1f}"

    lines = [f"{'member':<28} {'status':<7} {'branch x mm':>11} {'tip x mm':>9} {'max v m/s':>9} {'wall s':>7}"]
    for r in rows:
        speed = "-" if r["max_speed_m_s"] is None else f"{r['max_speed_m_s']:.0f}"
        lines.append(f"{r['label']:<28} {r['status']:<7} {mm(r['branch_x_m']):>11} {mm(r['tip_x_m']):>9} "
                     f"{speed:>9} {r['wall_s']:>7.1f}")
    return "\n".join(lines)


def _kind(sim: Simulation):
    """Members of one kind may share a bucket: paddable ones by dtype and breaking rule, others by
    their exact structure."""
    model = sim.model
    if padding.paddable(model):
        return ("pd", str(model.dtype), model.pd.rule, sim.scheme)
    return ("exact", batch.structure((model, sim.state)), sim.scheme)


def _work(capacity: padding.Capacity, n_steps: int) -> int:
    return capacity.work * n_steps


def plan_buckets(sims: Sequence[Simulation], max_waste: float = 0.25) -> list[list[int]]:
    """Group member indices into buckets of one padded shape.

    Paddable members are taken largest first (work = bond slots × steps); each joins the first
    bucket of its kind where the bucket's padded work stays within ``(1 + max_waste)`` × the sum of
    its members' own work, else it starts a bucket. Others share a bucket only with members of the
    same structure. Buckets are ordered by their first member.
    """
    require(max_waste >= 0, f"max_waste must be >= 0, got {max_waste}")
    kinds = [_kind(s) for s in sims]
    own = {k: _work(padding.capacity_of(s.model), s.n_steps) if kinds[k][0] == "pd" else 0
           for k, s in enumerate(sims)}
    buckets: list[tuple[object, list[int]]] = []
    for k in sorted(range(len(sims)), key=lambda k: -own[k]):
        for kind, members in buckets:
            if kind != kinds[k]:
                continue
            if kind[0] == "exact":
                members.append(k)
                break
            trial = members + [k]
            cap = padding.union(padding.capacity_of(sims[i].model) for i in trial)
            padded = _work(cap, max(sims[i].n_steps for i in trial)) * len(trial)
            if padded <= (1 + max_waste) * sum(own[i] for i in trial):
                members.append(k)
                break
        else:
            buckets.append((kinds[k], [k]))
    return sorted((sorted(m) for _, m in buckets), key=lambda m: m[0])


def _group_size(n_members: int, devices, batch_size: int | None) -> int:
    """Members per vmapped group, a multiple of the number of devices.

    ``batch_size`` if given; by default the whole bucket on accelerators, and one member per
    device on the CPU: there a vmapped group of 8 members measured 1.5× slower per member than
    lone runs (XLA moves the member axis of the carried state and transposes it every step),
    while members mapped one at a time inside the one program run as fast as lone runs.
    """
    n_devices = len(devices)
    if batch_size is None:
        batch_size = n_devices if all(d.platform == "cpu" for d in devices) else n_members
    return n_devices * math.ceil(min(batch_size, n_members) / n_devices)


class _Bucket:
    """One bucket's batched arrays and per-member bookkeeping, advanced dump by dump."""

    def __init__(self, sims: list[Simulation], group_size: int, mesh):
        self.sims = sims
        self.capacity = None
        if padding.paddable(sims[0].model):
            self.capacity = padding.union(padding.capacity_of(s.model) for s in sims)
            models = [padding.pad_model(s.model, self.capacity, s.lattice.dx) for s in sims]
            states = [padding.pad_state(s.state, s.model, self.capacity) for s in sims]
        else:
            models, states = [s.model for s in sims], [s.state for s in sims]
        n_slots = group_size * math.ceil(len(sims) / group_size)
        spare = n_slots - len(sims)  # copies of the first member fill the last group; never reported
        self.group_size = group_size
        self.models = batch.shard(batch.stack(models + models[:1] * spare, group_size), mesh)
        self.states = batch.shard(batch.stack(states + states[:1] * spare, group_size), mesh)
        self.dts = batch.shard(batch.stack([np.asarray(s.dt, sims[0].model.dtype) for s in sims]
                                           + [np.asarray(sims[0].dt, sims[0].model.dtype)] * spare, group_size), mesh)
        self.spare = spare
        self.mesh = mesh
        self.scheme = sims[0].scheme
        self.done = [0] * len(sims)
        self.failed: list[int | None] = [None] * len(sims)

    def quotas(self) -> list[int]:
        """Steps each member takes in the next chunk: up to its next dump, 0 once finished or failed."""
        return [0 if f is not None else min(s.dump_every, s.n_steps - d)
                for s, d, f in zip(self.sims, self.done, self.failed)]

    def advance(self, quotas: list[int]) -> None:
        n_steps = max(quotas)
        slots = quotas + [quotas[0]] * self.spare
        masked = any(q != n_steps for q in slots)
        q = batch.shard(batch.stack([np.int32(v) for v in slots], self.group_size), self.mesh)
        self.states = batch.advance_batch(self.models, self.states, self.scheme, self.dts, q, n_steps=n_steps,
                                          masked=masked)
        failed = to_host(self.states.failed_step).reshape(-1)
        for k, quota in enumerate(quotas):
            if quota:
                self.done[k] += quota
                if failed[k] >= 0:
                    self.failed[k] = int(failed[k])

    def result(self, k: int) -> str:
        """Member ``k``'s :class:`~jaxpd.solve.RESULTS` message (empty when it is healthy)."""
        return RESULTS[batch.member(self.states.result, k, self.group_size)]

    def observe(self) -> list[tuple[np.ndarray, int]]:
        """``(damage (ny, nx), n_broken)`` of every member, unpadded."""
        damage, broken = batch.observe_batch(self.models, self.states)
        damage = to_host(damage).reshape((-1,) + damage.shape[2:])
        broken = to_host(broken).reshape(-1)
        return [(self._crop(damage[k], s), int(round(float(broken[k])))) for k, s in enumerate(self.sims)]

    def _crop(self, field, sim):
        return field if self.capacity is None else padding.crop(field, sim.lattice.shape)

    def final_state(self, k: int):
        state = batch.member(self.states, k, self.group_size)
        if self.capacity is None:
            return state
        return padding.unpad_state(state, self.sims[k].model, self.capacity)


def sweep(sims: Sequence[Simulation], out=None, *, labels: Sequence[str] | None = None, batch_size: int | None = None,
          max_waste: float = 0.25, devices=None, progress: bool | None = None,
          study: dict | None = None, overwrite: bool = False) -> SweepResult:
    """Run ``sims`` as batched programs; one result per member, in order.

    **Arguments**

    - ``sims``: the members, e.g. from :mod:`jaxpd.cases.studies` or the case functions; members
      share a bucket only when they use the same scheme.
    - ``out``: HDF5 file (one group per member, see :mod:`jaxpd.io.sweep_file`), or None; an
      existing file is refused unless ``overwrite`` (never one another process has open).
    - ``labels``: a name per member (default ``"<case>[k]"``).
    - ``batch_size``: members vmapped together (bounds the working memory; default: a whole
      bucket on accelerators, one member per device on the CPU, where that is fastest); the
      groups of a bucket run one after another inside its program (``lax.map``).
    - ``max_waste``: padding allowed per bucket, as a fraction of its members' own work (≥ 0).
    - ``devices``: devices to shard the members over (default: all; a bucket uses at most one
      per member); works unchanged on one.
    - ``progress``: progress bar (default: when stderr is a terminal); ``study``: description
      written to ``out``.

    Every member keeps its own time step, step count and dump interval. A member whose state
    stops being healthy (:class:`~jaxpd.solve.RESULTS`) is reported ``"failed"`` (with its first
    bad step) and the others finish. Warnings of a member's summary are issued as
    :class:`~jaxpd.checks.JaxpdWarning` naming its label.
    """
    sims = list(sims)
    require(len(sims) > 0, "sweep needs at least one member")
    for k, s in enumerate(sims):
        require_simulation(f"sims[{k}]", s)
    require(all(s.mesh is None for s in sims), "sweep members must be on one device each (not jaxpd.shard()ed): "
            "a sweep spreads its members over the devices itself")
    labels = [f"{s.name}[{k}]" for k, s in enumerate(sims)] if labels is None else list(labels)
    require(len(labels) == len(sims), f"labels must have one entry per member ({len(sims)}), got {len(labels)}")
    require(batch_size is None or (isinstance(batch_size, int) and batch_size >= 1),
            f"batch_size must be an integer >= 1, got {batch_size!r}")
    devices = list(jax.devices() if devices is None else devices)
    writer = _writer(out, sims, labels, study, overwrite)
    for s in sims:
        if s.adapt is not None:  # refuses a model it cannot restart from before any bucket runs
            s.adapt.reset(s.model)
    static = [k for k, s in enumerate(sims) if s.adapt is None]
    plan = [[static[j] for j in members] for members in plan_buckets([sims[k] for k in static], max_waste)]
    results: list[MemberResult | None] = [None] * len(sims)
    bar = _progress(sum(s.n_steps for s in sims), progress)
    buckets = []
    start = time.perf_counter()
    try:
        for b, members in enumerate(plan):
            t0 = time.perf_counter()
            # a lone member is not copied onto idle devices, except across processes, which all take part
            used = devices if jax.process_count() > 1 else devices[: min(len(devices), len(members))]
            mesh = batch.mesh(used)
            group = _group_size(len(members), used, batch_size)
            bucket = _Bucket([sims[k] for k in members], group, mesh)
            records = _run_bucket(bucket, members, writer, bar)
            wall = time.perf_counter() - t0
            cap = bucket.capacity
            capacity = None if cap is None else dict(shape=list(cap.shape), n_offsets=len(cap.offsets))
            buckets.append(dict(members=members, group_size=group, devices=len(used), wall_s=wall, capacity=capacity))
            for j, k in enumerate(members):
                results[k] = _member_result(sims[k], labels[k], bucket, j, records[j], b, wall / len(members))
                _finish_member(results[k], k, writer)
        for k in (k for k, s in enumerate(sims) if s.adapt is not None):
            results[k] = _run_adaptive(sims[k], labels[k], k, writer, len(buckets))
            buckets.append(dict(members=[k], group_size=1, devices=1, wall_s=results[k].wall_s, capacity=None,
                                adaptive=True))
            _finish_member(results[k], k, writer)
            if bar is not None:
                bar.update(sims[k].n_steps)
        result = SweepResult(members=results, buckets=buckets, wall_s=time.perf_counter() - start)
        if writer is not None:
            writer.finish(result.table())
    finally:
        if bar is not None:
            bar.close()
        if writer is not None:
            writer.close()
    return result


class _MemberDumps:
    """The dump sink of the run loop for one member of the sweep file (no checkpoints)."""

    def __init__(self, writer, index: int):
        self.writer, self.index = writer, index

    def append(self, time, step, n_broken, damage, region=None, **fields):
        self.writer.append(self.index, time, step, n_broken, damage, region)

    def finish(self, summary: dict) -> None:
        """Nothing: the sweep writes the member's summary, with its label."""

    def close(self) -> None:
        """Nothing: the sweep file stays open for the other members."""


def _finish_member(member: MemberResult, k: int, writer) -> None:
    """Write member ``k``'s summary to the sweep file and issue its warnings, naming it."""
    if writer is not None:
        writer.finish_member(k, member.summary)
    for message in member.summary.get("warnings", []):
        warn(f"{member.label}: {message}")


def _run_adaptive(sim: Simulation, label: str, k: int, writer, b: int) -> MemberResult:
    """Member ``k``, an adaptive run, on its own: its region switches on the host between chunks,
    so it cannot share a vmapped program. Dumps (with their regions) go to the sweep file as they
    come. A member whose state stops being healthy, or whose region or wake outgrows the model's
    capacities, keeps the dumps before it and is reported failed; its ``state`` is then None."""
    from jaxpd.run.runner import RunError, _loop

    start = time.perf_counter()
    sim.adapt.reset(sim.model)
    dumps = dict(times=[], damage=[], n_broken=[])
    sink = None if writer is None else _MemberDumps(writer, k)
    try:
        with warnings.catch_warnings():  # the sweep issues the summary's warnings, naming the member
            warnings.simplefilter("ignore", JaxpdWarning)
            run = _loop(sim, sim.state, sink, dumps, None, checkpoint_every=0, wall=0.0, krylov=np.zeros(3, np.int64),
                        save_fields=False, progress=False)
        wall = time.perf_counter() - start
        summary = dict(run.summary, label=label, wall_s=wall)
        return MemberResult(label=label, simulation=sim, status="ok", result="", failed_step=None, times=run.times,
                            damage=run.damage, n_broken=run.n_broken, cracks=run.cracks, summary=summary,
                            state=run.state, bucket=b, wall_s=wall)
    except (RunError, ValueError) as error:  # ValueError: the division's capacities (a one-line reason)
        failed = error.step if isinstance(error, RunError) else sim.adapt.last_switch_step
        result = RESULTS[error.result] if isinstance(error, RunError) else str(error)
    wall = time.perf_counter() - start
    times, broken = np.asarray(dumps["times"]), np.asarray(dumps["n_broken"], int)
    damage = np.stack(dumps["damage"]) if dumps["damage"] else np.zeros((0,) + sim.lattice.shape, DAMAGE_DTYPE)
    extra = dict(failed_step=failed, failed_time_s=failed * sim.dt, result=result)
    summary, histories = summarize_simulation(sim, times, damage, wall_s=wall, status="failed", label=label, **extra)
    summary["adaptive"] = sim.adapt.report()
    return MemberResult(label=label, simulation=sim, status="failed", result=result, failed_step=failed, times=times,
                        damage=damage, n_broken=broken, cracks=histories, summary=summary, state=None, bucket=b,
                        wall_s=wall)


def _writer(out, sims, labels, study, overwrite):
    if out is None or jax.process_index() != 0:  # across processes, process 0 writes
        return None
    from jaxpd.io.sweep_file import SweepWriter

    members = [(label, s.lattice, s.name, s.config, s.model.region(), s.adapt is not None)
               for label, s in zip(labels, sims)]
    return SweepWriter(out, members, study=dict(study or {}, labels=list(labels)), overwrite=overwrite)


def _progress(total: int, enabled: bool | None):
    if enabled is None:
        enabled = sys.stderr.isatty()
    if not enabled or jax.process_index() != 0:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="step", file=sys.stderr, leave=False)


def _run_bucket(bucket: _Bucket, members: list[int], writer, bar) -> list[list]:
    """Advance ``bucket`` to its end, dumping each member at its dump steps (and at t = 0)."""
    records: list[list] = [[] for _ in members]

    def dump(active):
        for j, (damage, n_broken) in enumerate(bucket.observe()):
            if not active[j]:
                continue
            sim = bucket.sims[j]
            t = bucket.done[j] * sim.dt
            damage = np.asarray(damage, DAMAGE_DTYPE)
            records[j].append((t, damage, n_broken))
            if writer is not None:
                writer.append(members[j], t, bucket.done[j], n_broken, damage)

    dump([True] * len(members))
    while True:
        quotas = bucket.quotas()
        if not any(quotas):
            break
        bucket.advance(quotas)
        dump([q > 0 and bucket.failed[j] is None for j, q in enumerate(quotas)])
        if bar is not None:
            bar.update(sum(quotas))
    return records


def _member_result(sim: Simulation, label: str, bucket: _Bucket, j: int, records, b: int, wall: float) -> MemberResult:
    times = np.asarray([r[0] for r in records])
    damage = np.stack([r[1] for r in records])
    broken = np.asarray([r[2] for r in records])
    failed = bucket.failed[j]
    status = "ok" if failed is None else "failed"
    result = bucket.result(j)
    extra = {} if failed is None else dict(failed_step=failed, failed_time_s=failed * sim.dt, result=result)
    summary, histories = summarize_simulation(sim, times, damage, wall_s=wall, status=status, label=label, **extra)
    return MemberResult(label=label, simulation=sim, status=status, result=result, failed_step=failed, times=times, damage=damage,
                        n_broken=broken, cracks=histories, summary=summary, state=bucket.final_state(j), bucket=b,
                        wall_s=wall)
