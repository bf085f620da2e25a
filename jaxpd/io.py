"""HDF5 output: one file per run, appended dump by dump so an interrupted run keeps every
completed dump, and a reader.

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
"""

from __future__ import annotations

import dataclasses
import json

import h5py
import numpy as np

from jaxpd._version import __version__
from jaxpd.geometry import Lattice, Segment

FORMAT = "jaxpd"
#: Region ids written per node.
REGIONS = {"pd": 0, "xfe": 1, "coupling_pd": 2, "coupling_xfe": 3}


class DumpWriter:
    """Append dumps to a new HDF5 file; every dump is flushed to disk before the next."""

    def __init__(self, path, lattice: Lattice, *, case: str, config: dict, region=None, displacement=False):
        self.path = str(path)
        self.file = h5py.File(self.path, "w")
        f = self.file
        f.attrs.update(format=FORMAT, version=__version__, case=case, config=json.dumps(config))
        g = f.create_group("lattice")
        g.attrs.update(nx=lattice.nx, ny=lattice.ny, dx=lattice.dx, thickness=lattice.thickness,
                       origin=np.asarray(lattice.origin))
        pts = lattice.points()
        f["nodes/x"] = pts[:, 0]
        f["nodes/y"] = pts[:, 1]
        f["nodes/region"] = np.zeros(lattice.n_nodes, np.int8) if region is None else np.asarray(region, np.int8).ravel()
        d = f.create_group("dumps")
        ny, nx = lattice.shape
        for name, dtype in (("time", "f8"), ("step", "i8"), ("n_broken", "i8")):
            d.create_dataset(name, shape=(0,), maxshape=(None,), dtype=dtype)
        d.create_dataset("damage", shape=(0, ny, nx), maxshape=(None, ny, nx), dtype="f4", chunks=(1, ny, nx))
        if displacement:
            d.create_dataset("displacement", shape=(0, 2, ny, nx), maxshape=(None, 2, ny, nx), dtype="f8",
                             chunks=(1, 2, ny, nx))
        f.flush()

    def append(self, time: float, step: int, n_broken: int, damage: np.ndarray, displacement=None) -> None:
        """Append one dump and flush it."""
        d = self.file["dumps"]
        values = {"time": time, "step": step, "n_broken": n_broken, "damage": damage}
        if "displacement" in d:
            values["displacement"] = displacement
        for name, value in values.items():
            ds = d[name]
            ds.resize(ds.shape[0] + 1, axis=0)
            ds[-1] = value
        self.file.flush()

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


def read(path) -> RunData:
    """Read a jaxpd HDF5 file. Raises ValueError if it is unreadable or not written by jaxpd."""
    try:
        f = h5py.File(str(path), "r")
    except (OSError, FileNotFoundError) as err:
        raise ValueError(f"file {path!s} is not a readable HDF5 file ({err.__class__.__name__})") from None
    with f:
        if f.attrs.get("format") != FORMAT or "dumps" not in f or "lattice" not in f:
            raise ValueError(f"file {path!s} is not a jaxpd output file (no jaxpd format attribute)")
        la = f["lattice"].attrs
        lattice = Lattice(nx=int(la["nx"]), ny=int(la["ny"]), dx=float(la["dx"]), thickness=float(la["thickness"]),
                          origin=tuple(float(v) for v in la["origin"]))
        d = f["dumps"]
        return RunData(
            path=str(path),
            case=str(f.attrs.get("case", "")),
            version=str(f.attrs.get("version", "")),
            config=json.loads(f.attrs.get("config", "{}")),
            summary=json.loads(f.attrs.get("summary", "{}")),
            lattice=lattice,
            region=f["nodes/region"][()].reshape(lattice.shape),
            times=d["time"][()],
            steps=d["step"][()],
            n_broken=d["n_broken"][()],
            damage=d["damage"][()],
            displacement=d["displacement"][()] if "displacement" in d else None,
        )
