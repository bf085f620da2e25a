"""HDF5 output of a sweep: one file, one group per member, each written dump by dump.

Layout::

    /                      attrs: format="jaxpd-sweep", version, study (JSON: what was swept),
                           table (JSON: one row per member, written at the end)
    /members/000, /001, …  one run each, laid out as a single-run file's root (see :mod:`jaxpd.io.hdf5`;
                           no /checkpoint: sweeps do not checkpoint),
                           attrs also: label, status ("running", then "ok" or "failed"; "interrupted"
                           when the sweep stopped before it ended), summary

Every dump is flushed before the next, so an interrupted sweep keeps every completed dump of
every member.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np

from jaxpd._version import __version__
from jaxpd.checks import require
from jaxpd.io.hdf5 import SWEEP_FORMAT, RunData, append_dump, create_run, read_file, read_run
from jaxpd.io.output import create_hdf5


def _member_name(index: int) -> str:
    return f"members/{index:03d}"


class SweepWriter:
    """Write the members of a sweep into one new HDF5 file.

    ``members``: one ``(label, lattice, case, config, region, moving_region)`` per member (the
    last: the member stores its region per dump, an adaptive run); ``study``: a
    JSON-serialisable description of the sweep. An existing ``path`` is refused unless
    ``overwrite`` (:func:`jaxpd.io.output.create_hdf5`).
    """

    def __init__(self, path, members, *, study: dict, overwrite=False):
        self.path = str(path)
        self.file = create_hdf5(path, overwrite=overwrite)
        self.file.attrs.update(format=SWEEP_FORMAT, version=__version__, study=json.dumps(study))
        for k, (label, lattice, case, config, region, moving_region) in enumerate(members):
            g = self.file.create_group(_member_name(k))
            create_run(g, lattice, case=case, config=config, region=region, moving_region=moving_region)
            g.attrs.update(label=label, status="running")
        self.file.flush()

    def append(self, index: int, time: float, step: int, n_broken: int, damage: np.ndarray, region=None) -> None:
        """Append one dump to member ``index`` and flush it; ``region`` ``(ny, nx)``: the dump's
        region ids, for a member that stores them per dump."""
        append_dump(self.file[_member_name(index)], time, step, n_broken, damage, region)
        self.file.flush()

    def finish_member(self, index: int, summary: dict) -> None:
        """Write member ``index``'s summary and final status."""
        g = self.file[_member_name(index)]
        g.attrs.update(summary=json.dumps(summary), status=summary["status"])
        self.file.flush()

    def finish(self, table: list[dict]) -> None:
        """Write the sweep's table and close the file."""
        self.file.attrs["table"] = json.dumps(table)
        self.file.close()

    def close(self) -> None:
        """Close the file; members still ``"running"`` (the sweep stopped before them) are marked
        ``"interrupted"``."""
        if self.file.id.valid:
            for g in self.file["members"].values():
                if g.attrs["status"] == "running":
                    g.attrs["status"] = "interrupted"
            self.file.close()


@dataclasses.dataclass
class SweepData:
    """The contents of a sweep file (see :func:`read_sweep`): ``labels``, ``status`` and ``runs``
    per member, the ``study`` description and the ``table`` (empty if the sweep did not finish)."""

    path: str
    version: str
    study: dict
    table: list[dict]
    labels: list[str]
    status: list[str]
    runs: list[RunData]


def is_sweep_file(path) -> bool:
    """Whether ``path`` is a jaxpd sweep file (ValueError if it is not a readable HDF5 file)."""
    return read_file(path, lambda f: f.attrs.get("format") == SWEEP_FORMAT)


def read_sweep(path) -> SweepData:
    """Read a sweep file (also an unfinished one); ValueError if it is not one."""

    def sweep(f):
        require(f.attrs.get("format") == SWEEP_FORMAT and "members" in f,
                f"file {path!s} is not a jaxpd sweep file (no jaxpd-sweep format attribute)")
        groups = [f["members"][name] for name in sorted(f["members"])]
        return SweepData(
            path=str(path), version=str(f.attrs.get("version", "")), study=json.loads(f.attrs.get("study", "{}")),
            table=json.loads(f.attrs.get("table", "[]")), labels=[str(g.attrs["label"]) for g in groups],
            status=[str(g.attrs["status"]) for g in groups], runs=[read_run(g, path) for g in groups],
        )

    return read_file(path, sweep)
