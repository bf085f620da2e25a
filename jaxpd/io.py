"""HDF5 output: one file per run, appended dump by dump so an interrupted run keeps every
completed dump, with a restart checkpoint of the integrator state, and readers.

Layout::

    /                    attrs: format="jaxpd", version, case, config (JSON), summary (JSON, at the end:
                         per tracked crack the tips of every dump, speeds per Eq. 40, branch point)
    /lattice             attrs: nx, ny, dx, thickness, origin
    /nodes/x, /nodes/y   (n_nodes,) node coordinates (m), row-major (x fastest)
    /nodes/region        (n_nodes,) int8 region id (see REGIONS)
    /dumps/time          (n_dumps,) float64 (s)
    /dumps/step          (n_dumps,) int64
    /dumps/n_broken      (n_dumps,) int64 broken bonds
    /dumps/damage        (n_dumps, ny, nx) float32
    /dumps/displacement  (n_dumps, 2, ny, nx), optional (m)
    /checkpoint          attrs: every (dumps between checkpoints), paths (JSON: the key path of each
                         State leaf, ``jax.tree_util.keystr``), only when checkpointing is on
    /checkpoint/slot0, /checkpoint/slot1
                         one saved state each: datasets 000, 001, ... (the leaves of the
                         :class:`~jaxpd.integrate.State` in ``jax.tree.leaves`` order, dtypes kept),
                         n_dumps (() int64: dumps in the file when it was saved; the state is that of
                         the last of them), wall_s (() float64: run time so far), krylov ((3,) int64:
                         BiCGSTAB iterations summed, steps counted, largest)
    /checkpoint/current  () int8: the slot holding the latest complete checkpoint

Crash safety. Every dump and every checkpoint is followed by a flush, so a killed run leaves a
file that ends at its last flush. A checkpoint never allocates: both slots are created (with
the first state) once, then each new state overwrites the *other* slot in place (raw data only,
no HDF5 metadata changes), is flushed, and only then does ``current`` (one byte) switch to it
and get flushed; a kill at any point leaves ``current`` naming a complete state. Dumps written
after the latest checkpoint are dropped on restart (:meth:`DumpWriter.reopen`). HDF5 has no
journal: a kill inside the flush of a dump (metadata of the grown datasets, milliseconds per
dump) is the one window this layout cannot protect.

Reading a file that is being written. HDF5 locks files it opens (a writer excludes readers and
the reader's open fails with "unable to lock file"); the readers here open with
``locking=False`` (h5py >= 3.5), so ``jaxpd info`` works on a running file. Without SWMR the
reader may catch the writer mid-flush: the open or a read may then fail (retry), and the dump
arrays are cut to their common length. SWMR is not used: it forbids creating objects and
attributes while writing (the checkpoint slots, the summary) and leaves the superblock marked
open after a kill, which blocks reopening the file for a restart.
"""

from __future__ import annotations

import dataclasses
import json

import h5py
import numpy as np

from jaxpd._version import __version__
from jaxpd.geometry import Lattice, Segment

FORMAT = "jaxpd"
#: Format attribute of a sweep file (:mod:`jaxpd.sweep_io`).
SWEEP_FORMAT = "jaxpd-sweep"
#: Region ids written per node.
REGIONS = {"pd": 0, "xfe": 1, "coupling_pd": 2, "coupling_xfe": 3}
#: Precision of the dumped damage fields (φ in [0, 1]).
DAMAGE_DTYPE = np.float32
_DUMPS = ("time", "step", "n_broken", "damage", "displacement")


def create_run(g: h5py.Group, lattice: Lattice, *, case: str, config: dict, region=None,
                displacement=False) -> None:
    """Write the layout of one run (see the module docstring) into the group ``g``."""
    g.attrs.update(format=FORMAT, version=__version__, case=case, config=json.dumps(config))
    la = g.create_group("lattice")
    la.attrs.update(nx=lattice.nx, ny=lattice.ny, dx=lattice.dx, thickness=lattice.thickness,
                    origin=np.asarray(lattice.origin))
    pts = lattice.points()
    g["nodes/x"] = pts[:, 0]
    g["nodes/y"] = pts[:, 1]
    g["nodes/region"] = np.zeros(lattice.n_nodes, np.int8) if region is None else np.asarray(region, np.int8).ravel()
    d = g.create_group("dumps")
    ny, nx = lattice.shape
    for name, dtype in (("time", "f8"), ("step", "i8"), ("n_broken", "i8")):
        d.create_dataset(name, shape=(0,), maxshape=(None,), dtype=dtype)
    d.create_dataset("damage", shape=(0, ny, nx), maxshape=(None, ny, nx), dtype=DAMAGE_DTYPE, chunks=(1, ny, nx))
    if displacement:
        d.create_dataset("displacement", shape=(0, 2, ny, nx), maxshape=(None, 2, ny, nx), dtype="f8",
                         chunks=(1, 2, ny, nx))


def append_dump(g: h5py.Group, time: float, step: int, n_broken: int, damage: np.ndarray, displacement=None) -> None:
    """Append one dump to the run in group ``g`` (not flushed)."""
    d = g["dumps"]
    values = {"time": time, "step": step, "n_broken": n_broken, "damage": damage}
    if "displacement" in d:
        values["displacement"] = displacement
    for name, value in values.items():
        ds = d[name]
        ds.resize(ds.shape[0] + 1, axis=0)
        ds[-1] = value


class DumpWriter:
    """Append dumps to a new HDF5 file; every dump is flushed to disk before the next."""

    def __init__(self, path, lattice: Lattice, *, case: str, config: dict, region=None, displacement=False):
        self.path = str(path)
        self.file = h5py.File(self.path, "w")
        create_run(self.file, lattice, case=case, config=config, region=region, displacement=displacement)
        self.file.flush()

    def append(self, time: float, step: int, n_broken: int, damage: np.ndarray, displacement=None) -> None:
        """Append one dump and flush it."""
        append_dump(self.file, time, step, n_broken, damage, displacement)
        self.file.flush()

    @classmethod
    def reopen(cls, path, n_dumps: int) -> DumpWriter:
        """Reopen the jaxpd file ``path`` to append to it, keeping only its first ``n_dumps`` dumps.

        Raises ValueError if it cannot be opened for writing (e.g. its run is still going: locked).
        """
        self = cls.__new__(cls)
        self.path = str(path)
        try:
            self.file = h5py.File(self.path, "r+")
        except OSError as err:
            raise ValueError(f"file {path!s} cannot be opened for writing (is its run still going?): {err}") from None
        d = self.file["dumps"]
        for name in _DUMPS:
            if name in d:
                d[name].resize(n_dumps, axis=0)
        self.file.attrs.pop("summary", None)
        self.file.flush()
        return self

    def checkpoint(self, leaves, paths, *, n_dumps: int, every: int, wall_s: float, krylov) -> None:
        """Save a restart state (crash-safe: see the module docstring).

        ``leaves``: the State's leaves (numpy arrays, ``jax.tree.leaves`` order); ``paths``: their
        key paths (str); ``n_dumps``: dumps written so far; ``every``: dumps between checkpoints;
        ``wall_s``: run time so far (s); ``krylov``: (3,) BiCGSTAB iteration sum, step count, max.
        """
        values = {f"{i:03d}": np.asarray(leaf) for i, leaf in enumerate(leaves)}
        values.update(n_dumps=np.int64(n_dumps), wall_s=np.float64(wall_s), krylov=np.asarray(krylov, np.int64))
        f = self.file
        if "checkpoint" not in f:
            g = f.create_group("checkpoint")
            g.attrs.update(every=every, paths=json.dumps(list(paths)))
            for slot in ("slot0", "slot1"):
                for name, value in values.items():
                    g.create_dataset(f"{slot}/{name}", data=value)
            f.flush()
            g.create_dataset("current", data=np.int8(0))
            f.flush()
            return
        g = f["checkpoint"]
        slot = 1 - int(g["current"][()])
        for name, value in values.items():
            g[f"slot{slot}/{name}"][...] = value
        f.flush()
        g["current"][...] = np.int8(slot)
        f.flush()

    def finish(self, summary: dict) -> None:
        """Write the run summary and close the file."""
        self.file.attrs["summary"] = json.dumps(summary)
        self.file.close()

    def close(self) -> None:
        if self.file.id.valid:
            self.file.close()


@dataclasses.dataclass
class RunData:
    """The contents of a jaxpd HDF5 file (see :func:`read`)."""

    path: str
    case: str
    version: str
    config: dict
    summary: dict
    lattice: Lattice
    region: np.ndarray
    times: np.ndarray
    steps: np.ndarray
    n_broken: np.ndarray
    damage: np.ndarray
    displacement: np.ndarray | None

    @property
    def cracks(self) -> tuple[Segment, ...]:
        """The tracked pre-cracks of the run's configuration."""
        notches = self.config.get("notches") or ([self.config["notch"]] if "notch" in self.config else [])
        return tuple(Segment(tuple(a), tuple(b)) for a, b in notches)


def open_readonly(path) -> h5py.File:
    """``path`` opened read-only without file locking; ValueError unless it is an HDF5 file."""
    try:
        return h5py.File(str(path), "r", locking=False)
    except (OSError, FileNotFoundError) as err:
        raise ValueError(f"file {path!s} is not a readable HDF5 file ({err.__class__.__name__})") from None


def _open(path) -> h5py.File:
    """``path`` opened read-only without file locking; ValueError unless it is a jaxpd run file."""
    f = open_readonly(path)
    if f.attrs.get("format") != FORMAT or "dumps" not in f or "lattice" not in f:
        hint = " (a sweep file: read it with jaxpd.read_sweep)" if f.attrs.get("format") == SWEEP_FORMAT else ""
        f.close()
        raise ValueError(f"file {path!s} is not a jaxpd output file (no jaxpd format attribute){hint}")
    return f


def read_config(path) -> tuple[str, dict]:
    """The case name and configuration (JSON-decoded) of a jaxpd file; ValueError as :func:`read`."""
    with _open(path) as f:
        return str(f.attrs.get("case", "")), json.loads(f.attrs.get("config", "{}"))


@dataclasses.dataclass
class Checkpoint:
    """The restart state of a jaxpd file (see :func:`read_checkpoint` and the module docstring).

    ``leaves``: State leaves (numpy, ``jax.tree.leaves`` order); ``paths``: their key paths;
    ``n_dumps``: dumps the state belongs after; ``every``: dumps between checkpoints;
    ``wall_s``: run time so far (s); ``krylov``: (3,) int64 BiCGSTAB iteration sum, steps, max.
    """

    leaves: list[np.ndarray]
    paths: list[str]
    n_dumps: int
    every: int
    wall_s: float
    krylov: np.ndarray


def read_checkpoint(path) -> Checkpoint:
    """The latest complete checkpoint of a jaxpd file; ValueError if it has none."""
    with _open(path) as f:
        if "checkpoint/current" not in f:
            raise ValueError(f"file {path!s} has no checkpoint (it was run with checkpointing off, "
                             "--checkpoint-every 0, or stopped before its first dump)")
        g = f["checkpoint"]
        paths = json.loads(g.attrs["paths"])
        slot = g[f"slot{int(g['current'][()])}"]
        return Checkpoint(leaves=[slot[f"{i:03d}"][()] for i in range(len(paths))], paths=paths,
                          n_dumps=int(slot["n_dumps"][()]), every=int(g.attrs["every"]),
                          wall_s=float(slot["wall_s"][()]), krylov=slot["krylov"][()])


def read(path) -> RunData:
    """Read a jaxpd HDF5 file (also one still being written: see the module docstring).

    Raises ValueError if it is unreadable or not written by jaxpd.
    """
    with _open(path) as f:
        return read_run(f, path)


def read_run(g: h5py.Group, path) -> RunData:
    """The run stored in group ``g`` (a file's root, or a sweep member's group) of the file ``path``."""
    la = g["lattice"].attrs
    lattice = Lattice(nx=int(la["nx"]), ny=int(la["ny"]), dx=float(la["dx"]), thickness=float(la["thickness"]),
                      origin=tuple(float(v) for v in la["origin"]))
    d = g["dumps"]
    n = min(d[name].shape[0] for name in _DUMPS if name in d)
    return RunData(
        path=str(path),
        case=str(g.attrs.get("case", "")),
        version=str(g.attrs.get("version", "")),
        config=json.loads(g.attrs.get("config", "{}")),
        summary=json.loads(g.attrs.get("summary", "{}")),
        lattice=lattice,
        region=g["nodes/region"][()].reshape(lattice.shape),
        times=d["time"][:n],
        steps=d["step"][:n],
        n_broken=d["n_broken"][:n],
        damage=d["damage"][:n],
        displacement=d["displacement"][:n] if "displacement" in d else None,
    )
