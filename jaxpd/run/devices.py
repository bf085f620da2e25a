"""Where a run's arrays live: one plate split into column slabs over the devices of one or more
processes (:mod:`jaxpd.pd.slabs`, and :mod:`jaxpd.xfem.slabs` for a coupled model's XFE
elements), and its states moved between that layout and one device's.

The bond arrays, the memory of a PD run, are split, and so are the coupled model's XFE elements.
The dof fields (``(2, ny, columns)`` grid blocks) are split in columns when the devices divide
their columns, else replicated, as is the enriched-dof table (docs/scaling.md).
"""

from __future__ import annotations

import dataclasses
import os

import equinox as eqx
import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from jaxpd.arrays import put
from jaxpd.checks import require
from jaxpd.coupling import CoupledModel
from jaxpd.column_slabs import AXIS
from jaxpd.pd.slabs import SlabbedPDForce, slab_force
from jaxpd.run.simulation import Simulation, require_simulation
from jaxpd.solve import State


def spatial_mesh(devices=None) -> Mesh:
    """A 1-D mesh named ``"x"``: ``devices`` a list of devices, a count (the first that many of
    ``jax.devices()``, every process's), or None (all of them)."""
    available = jax.devices()
    require(devices is None or isinstance(devices, (int, list, tuple)) and not isinstance(devices, bool),
            f"devices must be None (all), a count or a list of devices, got {devices!r} ({type(devices).__name__})")
    if devices is None:
        devices = available
    elif isinstance(devices, int):
        require(1 <= devices <= len(available), f"devices must be in [1, {len(available)}] (the devices JAX sees; "
                "on a CPU, more need XLA_FLAGS=--xla_force_host_platform_device_count=N before JAX starts, "
                f"as `jaxpd run --devices N` sets), got {devices}")
        devices = available[:devices]
    return Mesh(np.asarray(devices), (AXIS,))


def _dof_sharding(mesh: Mesh, model):
    """The placement of a model or state leaf: fields shaped like a grid block of the dofs
    (``(2, ny, columns)``, as in ``model.mass``) split in columns when the devices divide their
    columns, everything else replicated."""
    n = mesh.shape[AXIS]
    ny = model.region().shape[0]
    grid_blocks = {leaf.shape for leaf in jax.tree.leaves(model.mass) if leaf.ndim == 3 and leaf.shape[1] == ny}

    def sharding(leaf):
        split = leaf.shape in grid_blocks and leaf.shape[-1] % n == 0
        return NamedSharding(mesh, P(None, None, AXIS) if split else P())

    return sharding


def shard(sim: Simulation, devices=None) -> Simulation:
    """``sim`` with its plate split over ``devices`` (see :func:`spatial_mesh`), for :func:`jaxpd.run`.

    Damage, broken bonds and the saved fields are bitwise those of one device. The model needs PD
    bonds (``pd_window()``); a coupled model's XFE elements are split too. One device gives
    ``sim`` back. ValueError when a slab would be
    narrower than two horizons. Works the same across processes started with
    :func:`start_processes`, each building the same ``sim``.
    """
    require_simulation("sim", sim)
    mesh = spatial_mesh(devices)
    if mesh.size == 1 or sim.mesh is not None:
        require(sim.mesh is None or sim.mesh == mesh, "sim is already sharded over other devices")
        return sim
    require(sim.adapt is None, "an adaptive run cannot be sharded: its PD nodes move on the host")
    require(sim.model.pd_window() is not None, f"only models with PD bonds can be sharded, not {type(sim.model).__name__}")
    sharding = _dof_sharding(mesh, sim.model)
    force, history = slab_force(sim.model.pd, sim.state.bonds, mesh)
    rest = eqx.tree_at(lambda m: m.pd, sim.model, None)
    model = eqx.tree_at(lambda m: m.pd, jax.tree.map(lambda a: put(a, sharding(a)), rest), force,
                        is_leaf=lambda x: x is None)
    if isinstance(model, CoupledModel):
        model = model.split_xfe(mesh)
    return dataclasses.replace(sim, model=model, state=_place(sim.state, sharding, history), mesh=mesh)


def _place(state: State, sharding, bonds) -> State:
    """``state`` with every leaf placed by ``sharding(leaf)`` and its bond history replaced by ``bonds``."""
    placed = jax.tree.map(lambda a: put(a, sharding(a)), eqx.tree_at(lambda s: s.bonds, state, None))
    return eqx.tree_at(lambda s: s.bonds, placed, bonds, is_leaf=lambda x: x is None)


def whole_state(sim: Simulation, state: State) -> State:
    """``state`` with a whole-grid bond history (as one device holds it), readable on every process."""
    if sim.mesh is None:
        return state
    return eqx.tree_at(lambda s: s.bonds, state, _slabbed(sim).whole_history(state.bonds))


def placed_state(sim: Simulation, state: State) -> State:
    """Inverse of :func:`whole_state`: a one-device ``state`` placed as ``sim`` holds its states."""
    if sim.mesh is None:
        return state
    return _place(state, _dof_sharding(sim.mesh, sim.model), _slabbed(sim).history_slabs(state.bonds))


def _slabbed(sim: Simulation) -> SlabbedPDForce:
    return sim.model.pd_window()[0]


#: Environment variables read by :func:`start_processes` when its arguments are None.
PROCESS_ENV = dict(coordinator="JAXPD_COORDINATOR", num_processes="JAXPD_NUM_PROCESSES", process_id="JAXPD_PROCESS_ID")


def process_options(coordinator=None, num_processes=None, process_id=None) -> dict:
    """The options of :func:`start_processes`, each None falling back to its environment variable
    (:data:`PROCESS_ENV`), checked: ``coordinator`` HOST:PORT (port 1–65535), ``num_processes`` an
    integer ≥ 1, ``process_id`` in [0, num_processes − 1] (and only with ``num_processes``)."""
    given = dict(coordinator=coordinator, num_processes=num_processes, process_id=process_id)
    names = {}
    for key, name in PROCESS_ENV.items():
        names[key] = key
        if given[key] is None and os.environ.get(name):
            given[key], names[key] = os.environ[name], f"${name}"
    for key in ("num_processes", "process_id"):
        if given[key] is not None:
            try:
                given[key] = int(given[key])
            except ValueError:
                raise ValueError(f"{names[key]} must be an integer, got {given[key]!r}") from None
    address = given["coordinator"]
    if address is not None:
        host, _, port = str(address).rpartition(":")
        require(bool(host) and port.isdigit() and 1 <= int(port) <= 65535,
                f"{names['coordinator']} must be HOST:PORT with a port in [1, 65535], got {address!r}")
    n = given["num_processes"]
    if n is not None:
        require(n >= 1, f"{names['num_processes']} must be >= 1, got {n}")
    if given["process_id"] is not None:
        require(n is not None, f"{names['process_id']} needs num_processes (or ${PROCESS_ENV['num_processes']})")
        require(0 <= given["process_id"] < n,
                f"{names['process_id']} must be in [0, num_processes - 1], got {given['process_id']}")
    return given


def start_processes(coordinator: str | None = None, num_processes: int | None = None,
                    process_id: int | None = None) -> None:
    """Join the processes of one run (``jax.distributed.initialize``), before any JAX array exists.

    ``coordinator``: ``host:port`` of process 0; ``num_processes``, ``process_id`` (0-based).
    Each falls back to ``$JAXPD_COORDINATOR``, ``$JAXPD_NUM_PROCESSES``, ``$JAXPD_PROCESS_ID``;
    with none of them set, JAX reads its cluster's own variables (SLURM, Open MPI). On a CPU the
    processes talk through gloo.
    """
    given = process_options(coordinator, num_processes, process_id)
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    try:
        jax.distributed.initialize(coordinator_address=given["coordinator"], num_processes=given["num_processes"],
                                   process_id=given["process_id"])
    except ValueError as err:  # e.g. no coordinator given and no cluster variables to read it from
        raise ValueError(f"the processes cannot start: {err} (give coordinator HOST:PORT, num_processes and "
                         f"process_id, or set ${PROCESS_ENV['coordinator']} and the others)") from None
