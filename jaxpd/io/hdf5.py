"""HDF5 output: one file per run, appended dump by dump so an interrupted run keeps every
completed dump, with a restart checkpoint of the integrator state, and readers.

Layout::

    /                    attrs: format="jaxpd", version, case, config (JSON), summary (JSON, at the end:
                         per tracked crack the tips of every dump, speeds per Eq. 40, branch point)
    /lattice             attrs: nx, ny, dx, thickness, origin
    /nodes/x, /nodes/y   (n_nodes,) node coordinates (m), row-major (x fastest)
    /nodes/region        (n_nodes,) int8 region id (see :data:`jaxpd.model.REGIONS`)
    /dumps/time          (n_dumps,) float64 (s)
    /dumps/step          (n_dumps,) int64
    /dumps/n_broken      (n_dumps,) int64 broken bonds
    /dumps/damage        (n_dumps, ny, nx) float32 in every run, float64 ones too (φ in [0, 1]: 7
                         digits; the exact state of a bond is /dumps/bond_intact)
    /dumps/region        (n_dumps, ny, nx) int8 region ids of each dump, in runs whose region moves
                         (adaptive; /nodes/region is then the first dump's)
    /dumps/displacement  (n_dumps, 2, ny, nx) nodal displacement (m), in the run's dtype  } with
    /dumps/velocity      (n_dumps, 2, ny, nx) nodal velocity (m/s), in the run's dtype    } save_fields
    /dumps/bond_intact   (n_dumps, n_bonds) bool, intact flags in /bonds order (gzip)     } (models
    /bonds/pairs         (n_bonds, 2) int64 node indices of the two ends (as /nodes)      }  with PD
    /bonds/precracked    (n_bonds,) bool, broken at t = 0; /bonds/breakable: may break    }  bonds)
    /checkpoint          attrs: every (dumps between checkpoints), paths (JSON: the key path of each
                         State leaf, ``jax.tree_util.keystr``), only when checkpointing is on
    /checkpoint/slot0, /checkpoint/slot1
                         one saved state each: datasets 000, 001, ... (the leaves of the
                         :class:`~jaxpd.solve.State` in ``jax.tree.leaves`` order, dtypes kept),
                         n_dumps (() int64: dumps in the file when it was saved; the state is that of
                         the last of them), wall_s (() float64: run time so far), krylov ((3,) int64:
                         BiCGSTAB iterations summed, steps counted, largest)
    /checkpoint/current  () int8: the slot holding the latest complete checkpoint

Dumped grid fields are chunked in rows of at most 1 MB (:data:`CHUNK_BYTES`), ``bond_intact`` in
chunks of at most 8 Mi flags, all gzip-compressed (:data:`COMPRESSION`); the checkpoint is stored plain.

Crash safety. Every dump and every checkpoint is followed by a flush, so a killed run leaves a
file that ends at its last flush. A checkpoint never allocates: both slots are created (with
the first state) once, then each new state overwrites the *other* slot in place (raw data only,
no HDF5 metadata changes), is flushed, and only then does ``current`` (one byte) switch to it
and get flushed; a kill at any point leaves ``current`` naming a complete state. Dumps written
after the latest checkpoint are dropped on restart (:meth:`DumpWriter.reopen`). HDF5 has no
journal: a kill inside the flush of a dump (metadata of the grown datasets, milliseconds per
dump) is the one window this layout cannot protect.

Creating a file never truncates an existing one (:func:`jaxpd.io.output.create_hdf5`): an
existing file is refused unless ``overwrite``, and even then one another process has open.

Reading a file that is being written. HDF5 locks files it opens (a writer excludes readers and
the reader's open fails with "unable to lock file"); the readers here open with
``locking=False`` (h5py >= 3.5), so ``jaxpd info`` works on a running file. Without SWMR the
reader may catch the writer mid-flush: a failed open or read is then tried again
(:data:`READ_ATTEMPTS` times), and the dump arrays are cut to their common length. SWMR is not
used: it forbids creating objects and attributes while writing (the checkpoint slots, the
summary) and leaves the superblock marked open after a kill, which blocks reopening the file
for a restart.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time

import h5py
import numpy as np

from jaxpd._version import __version__
from jaxpd.checks import require, require_shape
from jaxpd.geometry import Lattice, Segment
from jaxpd.io.output import being_written, create_hdf5
from jaxpd.pd.table import BondTable

FORMAT = "jaxpd"
#: Format attribute of a sweep file (:mod:`jaxpd.io.sweep_file`).
SWEEP_FORMAT = "jaxpd-sweep"
#: Precision of the dumped damage fields (φ in [0, 1]).
DAMAGE_DTYPE = np.float32
#: The per-dump fields written with ``save_fields`` (see the module docstring).
FIELDS = ("displacement", "velocity", "bond_intact")
_DUMPS = ("time", "step", "n_broken", "damage", "region") + FIELDS
#: What a run group must hold (the optional fields aside).
_LAYOUT = ("lattice", "nodes/region", "dumps/time", "dumps/step", "dumps/n_broken", "dumps/damage")
_LATTICE_ATTRS = ("nx", "ny", "dx", "thickness", "origin")
#: Tries of a read that fails as one that catches a writer mid-flush does, and the pause between them (s).
READ_ATTEMPTS, READ_PAUSE = 3, 0.1


#: Largest chunk of a dumped field (bytes): a chunk is a few rows of one dump, so a 4M-node field
#: is written and read in pieces, each compressed on its own.
CHUNK_BYTES = 2**20
#: How dumps are compressed: gzip (readable everywhere HDF5 is) at its fastest level, after the
#: byte shuffle that groups the similar high bytes of neighbouring floats. Checkpoints are not
#: compressed: a compressed chunk rewritten in place may change size, which moves it in the file
#: and breaks the crash safety below.
COMPRESSION = dict(compression="gzip", compression_opts=1, shuffle=True)


def _field_dataset(d: h5py.Group, name: str, shape: tuple[int, ...], dtype) -> None:
    """A resizable dataset of per-dump fields ``(n_dumps, *shape)``, ``shape[-2:]`` = ``(ny, nx)``,
    chunked by rows of at most :data:`CHUNK_BYTES` and compressed."""
    dtype = np.dtype(dtype)
    rows = max(1, min(shape[-2], CHUNK_BYTES // (dtype.itemsize * int(np.prod(shape[:-2], dtype=int)) * shape[-1])))
    d.create_dataset(name, shape=(0, *shape), maxshape=(None, *shape), dtype=dtype,
                     chunks=(1, *shape[:-2], rows, shape[-1]), **COMPRESSION)


def create_run(g: h5py.Group, lattice: Lattice, *, case: str, config: dict, region=None, fields=None,
               bonds: BondTable | None = None, moving_region: bool = False) -> None:
    """Write the layout of one run (see the module docstring) into the group ``g``.

    ``region``: ``(ny, nx)`` region ids (default all PD); ``moving_region``: each dump stores its
    own region (an adaptive run). ``fields``: the dtype of the per-dump
    displacement and velocity (None: not saved); ``bonds``: with ``fields``, the model's bonds,
    whose intact flags are saved too.
    """
    if region is not None:
        require_shape("region", region, lattice.shape)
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
    _field_dataset(d, "damage", (ny, nx), DAMAGE_DTYPE)
    if moving_region:
        _field_dataset(d, "region", (ny, nx), np.int8)
    if fields is None:
        return
    for name in ("displacement", "velocity"):
        _field_dataset(d, name, (2, ny, nx), fields)
    if bonds is not None:
        g["bonds/pairs"], g["bonds/precracked"], g["bonds/breakable"] = bonds.pairs, bonds.precracked, bonds.breakable
        d.create_dataset("bond_intact", shape=(0, bonds.n_bonds), maxshape=(None, bonds.n_bonds), dtype=bool,
                         chunks=(1, max(1, min(bonds.n_bonds, 8 * CHUNK_BYTES))), **COMPRESSION)


def append_dump(g: h5py.Group, time: float, step: int, n_broken: int, damage: np.ndarray, region=None,
                **fields) -> None:
    """Append one dump to the run in group ``g`` (not flushed); ``damage``: ``(ny, nx)``;
    ``region``: ``(ny, nx)`` region ids, required when the run stores one per dump; ``fields``: the
    arrays of :data:`FIELDS` the run saves (all of them are required then)."""
    d = g["dumps"]
    require_shape("damage", damage, d["damage"].shape[1:])
    values = {"time": time, "step": step, "n_broken": n_broken, "damage": damage}
    if "region" in d:
        require_shape("region", region, d["region"].shape[1:])
        values["region"] = region
    values.update({name: fields[name] for name in FIELDS if name in d})
    for name, value in values.items():
        ds = d[name]
        ds.resize(ds.shape[0] + 1, axis=0)
        ds[-1] = value


def require_idle(path) -> None:
    """ValueError if an HDF5 writer has ``path`` open (its run is still going)."""
    require(not being_written(path), f"file {path!s} is being written by another process (its run is still going): "
            "wait for it to end, or stop it first")


class DumpWriter:
    """Append dumps to a new HDF5 file; every dump is flushed to disk before the next.

    An existing ``path`` is refused unless ``overwrite``, and always while another process has
    it open (:func:`jaxpd.io.output.create_hdf5`): ValueError.
    """

    def __init__(self, path, lattice: Lattice, *, case: str, config: dict, region=None, fields=None,
                 bonds: BondTable | None = None, overwrite=False, moving_region: bool = False):
        self.path = str(path)
        self.file = create_hdf5(path, overwrite=overwrite)
        create_run(self.file, lattice, case=case, config=config, region=region, fields=fields, bonds=bonds,
                   moving_region=moving_region)
        self.file.flush()

    def append(self, time: float, step: int, n_broken: int, damage: np.ndarray, region=None, **fields) -> None:
        """Append one dump (:func:`append_dump`) and flush it."""
        append_dump(self.file, time, step, n_broken, damage, region, **fields)
        self.file.flush()

    @classmethod
    def reopen(cls, path, n_dumps: int) -> DumpWriter:
        """Reopen the jaxpd file ``path`` to append to it, keeping only its first ``n_dumps`` dumps.

        Raises ValueError if it cannot be opened for writing (e.g. its run is still going: locked).
        """
        require_idle(path)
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
    """The contents of a jaxpd HDF5 file (see :func:`read` and the layout in the module docstring).

    ``times`` (s), ``steps``, ``n_broken``: ``(n_dumps,)``; ``damage``: ``(n_dumps, ny, nx)``
    float32; ``displacement`` (m), ``velocity`` (m/s): ``(n_dumps, 2, ny, nx)``, ``bonds`` (a
    :class:`~jaxpd.pd.table.BondTable`) and ``bond_intact`` ``(n_dumps, n_bonds)`` bool: None
    unless the run saved its fields (``save_fields``). ``region``: ``(ny, nx)`` region ids;
    ``regions``: ``(n_dumps, ny, nx)`` int8, those of each dump in a run whose region moves, else None.
    """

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
    velocity: np.ndarray | None
    bonds: BondTable | None
    bond_intact: np.ndarray | None
    regions: np.ndarray | None = None

    def region_at(self, dump: int) -> np.ndarray:
        """``(ny, nx)`` region ids of dump ``dump``: its own in a run whose region moves, else the run's."""
        return self.region if self.regions is None else self.regions[dump]

    @property
    def cracks(self) -> tuple[Segment, ...]:
        """The tracked pre-cracks of the run's configuration."""
        notches = self.config.get("notches") or ([self.config["notch"]] if "notch" in self.config else [])
        return tuple(Segment(tuple(a), tuple(b)) for a, b in notches)

    @property
    def crack_lines(self) -> list[np.ndarray]:
        """Every pre-crack as its polyline ``(n_points, 2)`` (m): the problem's cracks when the run
        stores its problem, else the tracked segments."""
        problem = self.config.get("problem")
        if problem is not None:
            return [np.asarray(c["points"], float) for c in problem.get("cracks", [])]
        return [np.asarray([c.start, c.end], float) for c in self.cracks]


def _hdf5_signature(path) -> bool:
    try:
        return bool(h5py.is_hdf5(str(path)))
    except OSError:
        return False


def _open_here(path) -> bool:
    """Whether this process has the HDF5 file ``path`` open (e.g. its :class:`DumpWriter`)."""
    st = os.stat(path)
    for fid in h5py.h5f.get_obj_ids(types=h5py.h5f.OBJ_FILE):
        other = os.fstat(fid.get_vfd_handle())
        if (other.st_dev, other.st_ino) == (st.st_dev, st.st_ino):
            return True
    return False


def _open_readonly(path) -> h5py.File:
    """``path`` opened read-only without file locking, or with HDF5's default locking when this
    process has it open already (HDF5 requires the same locking flag then)."""
    try:
        return h5py.File(str(path), "r", locking=False)
    except OSError:
        if not _open_here(path):
            raise
        return h5py.File(str(path), "r")


def read_file(path, read):
    """``read(f)`` of the HDF5 file ``path`` opened read-only without locking.

    An open or a read that fails as one that catches a writer mid-flush does (OSError, KeyError)
    is tried again, :data:`READ_ATTEMPTS` times in all; then, or if ``path`` is not an HDF5 file,
    ValueError naming the file. ``read`` raises ValueError itself for a file of the wrong kind.
    """
    for attempt in range(READ_ATTEMPTS):
        if attempt:
            time.sleep(READ_PAUSE)
        try:
            f = _open_readonly(path)
        except OSError as err:
            if not _hdf5_signature(path):
                raise ValueError(f"file {path!s} is not a readable HDF5 file ({err.__class__.__name__})") from None
            error = err
        else:
            with f:
                try:
                    return read(f)
                except (OSError, KeyError) as err:
                    error = err
    raise ValueError(f"file {path!s} could not be read ({error.__class__.__name__}: {error}): it is damaged, or "
                     "a writer was caught mid-flush each time (retry)")


def require_run(g: h5py.Group, path) -> None:
    """ValueError unless group ``g`` (a file's root or a sweep member) holds a complete jaxpd run layout."""
    missing = [name for name in _LAYOUT if name not in g]
    if not missing:
        missing = [f"lattice attribute {a}" for a in _LATTICE_ATTRS if a not in g["lattice"].attrs]
    require(not missing, f"file {path!s} is not a complete jaxpd run file: no {', '.join(missing)}")


def require_run_file(f: h5py.File, path) -> None:
    """ValueError unless ``f`` (open) is a jaxpd run file."""
    if f.attrs.get("format") != FORMAT:
        hint = " (a sweep file: read it with jaxpd.read_sweep)" if f.attrs.get("format") == SWEEP_FORMAT else ""
        raise ValueError(f"file {path!s} is not a jaxpd output file (no jaxpd format attribute){hint}")
    require_run(f, path)


def read_config(path) -> tuple[str, dict]:
    """The case name and configuration (JSON-decoded) of a jaxpd file; ValueError as :func:`read`."""

    def config(f):
        require_run_file(f, path)
        return str(f.attrs.get("case", "")), json.loads(f.attrs.get("config", "{}"))

    return read_file(path, config)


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


def _require_checkpoint(f: h5py.File, path) -> None:
    """ValueError unless ``f`` (open) is a jaxpd run file with a checkpoint."""
    require_run_file(f, path)
    require("checkpoint/current" in f, f"file {path!s} has no checkpoint (it was run with checkpointing off, "
            "--checkpoint-every 0, or stopped before its first dump)")


def ended_status(path) -> str | None:
    """The summary's status of the run in a jaxpd file with a checkpoint if the run has ended
    (``"ok"``, ``"failed"``), None if it has not (killed or interrupted); ValueError as
    :func:`read_checkpoint`. Reads attributes only."""

    def status(f):
        _require_checkpoint(f, path)
        summary = json.loads(f.attrs.get("summary", "{}"))
        return str(summary.get("status", "ended")) if summary else None

    return read_file(path, status)


def read_checkpoint(path) -> Checkpoint:
    """The latest complete checkpoint of a jaxpd file; ValueError if it has none."""

    def checkpoint(f):
        _require_checkpoint(f, path)
        g = f["checkpoint"]
        paths = json.loads(g.attrs["paths"])
        slot = g[f"slot{int(g['current'][()])}"]
        return Checkpoint(leaves=[slot[f"{i:03d}"][()] for i in range(len(paths))], paths=paths,
                          n_dumps=int(slot["n_dumps"][()]), every=int(g.attrs["every"]),
                          wall_s=float(slot["wall_s"][()]), krylov=slot["krylov"][()])

    return read_file(path, checkpoint)


def read(path) -> RunData:
    """Read a jaxpd HDF5 file (also one still being written: see the module docstring).

    Raises ValueError if it is unreadable, incomplete or not written by jaxpd.
    """

    def run(f):
        require_run_file(f, path)
        return read_run(f, path)

    return read_file(path, run)


def read_run(g: h5py.Group, path) -> RunData:
    """The run stored in group ``g`` (a file's root, or a sweep member's group) of the file ``path``."""
    require_run(g, path)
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
        velocity=d["velocity"][:n] if "velocity" in d else None,
        bonds=_read_bonds(g, lattice) if "bonds" in g else None,
        bond_intact=d["bond_intact"][:n] if "bond_intact" in d else None,
        regions=d["region"][:n] if "region" in d else None,
    )


def _read_bonds(g: h5py.Group, lattice: Lattice) -> BondTable:
    pairs = g["bonds/pairs"][()]
    return BondTable(pairs=pairs, points=lattice.points()[pairs], precracked=g["bonds/precracked"][()],
                     breakable=g["bonds/breakable"][()])
