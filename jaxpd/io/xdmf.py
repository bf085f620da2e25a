"""XDMF 3 sidecar for a jaxpd HDF5 output, so ParaView (or meshio) opens a run as a time series.

The results file is only read (without locking: it may be read-only, or still being written).
XDMF readers such as meshio's read each DataItem as one whole HDF5 dataset (no HyperSlab, no
Function), so :func:`write_xdmf` writes, next to the XDMF file, a small HDF5 file of *virtual
datasets* (HDF5 VDS: views into the results file, named by its path relative to the sidecar,
no copied data) and the quad connectivity; the XDMF file names only that file::

    FILE.xdmf.h5:/points            (n_nodes, 3) view of /nodes/x, /nodes/y; z = 0 (fill value)
    FILE.xdmf.h5:/quads             ((ny-1)(nx-1), 4) int64 node ids of the quads between nodes (stored)
    FILE.xdmf.h5:/region            (n_nodes,) view of /nodes/region, or /region/K of /dumps/region[K]
                                    in a run whose region moves (adaptive)
    FILE.xdmf.h5:/damage/K          (n_nodes,) view of /dumps/damage[K] (NaN where the results are unreadable)
    FILE.xdmf.h5:/displacement/K    (n_nodes, 3) view of /dumps/displacement[K]; z = 0 (if dumped)
    FILE.xdmf.h5:/velocity/K        (n_nodes, 3) view of /dumps/velocity[K]; z = 0 (if dumped)

Each time step is a quad mesh with node attributes ``damage``, ``displacement`` (vector, m) and
``velocity`` (vector, m/s) if the run saved its fields, and ``region`` (:data:`jaxpd.model.REGIONS`); times in s. A reader of the views opens the
results file itself, with HDF5's file locking unless ``HDF5_USE_FILE_LOCKING=FALSE``: while a
run still writes the file, set that to view it.
"""

from __future__ import annotations

import os
from pathlib import Path
from xml.etree import ElementTree as ET

import h5py
import numpy as np

from jaxpd.io.hdf5 import read_file, require_run_file
from jaxpd.io.output import check_output, write_replacing

_TYPES = {"f": "Float", "i": "Int", "u": "UInt"}
#: The per-dump vector fields shown when the run saved them (:data:`jaxpd.io.hdf5.FIELDS`).
VECTORS = ("displacement", "velocity")


def _quads(nx: int, ny: int) -> np.ndarray:
    """Counter-clockwise node ids ``((ny-1)(nx-1), 4)`` of the cells between the nodes."""
    j, i = np.meshgrid(np.arange(ny - 1), np.arange(nx - 1), indexing="ij")
    first = (j * nx + i).ravel()
    return np.stack([first, first + 1, first + nx + 1, first + nx], axis=1).astype(np.int64)


def data_path(xdmf_path) -> Path:
    """The HDF5 file of views that the XDMF file ``xdmf_path`` names: its name + ``.h5``."""
    xdmf_path = Path(xdmf_path)
    return xdmf_path.with_name(xdmf_path.name + ".h5")


def _layout(f: h5py.File, path) -> dict:
    """What the views need of the results file ``f``: sizes, dataset shapes and dtypes, dump times."""
    require_run_file(f, path)
    d = f["dumps"]
    names = [n for n in ("time", "damage", "region") + VECTORS if n in d]
    n_dumps = min(d[n].shape[0] for n in names)
    return dict(case=str(f.attrs.get("case", "jaxpd")), nx=int(f["lattice"].attrs["nx"]),
                ny=int(f["lattice"].attrs["ny"]), times=d["time"][:n_dumps],
                datasets={name: (ds.shape, ds.dtype) for name, ds in
                          [(n, f[n]) for n in ("nodes/x", "nodes/y", "nodes/region")]
                          + [(f"dumps/{n}", d[n]) for n in names if n != "time"]})


def _source(source: str, layout: dict, name: str) -> h5py.VirtualSource:
    shape, dtype = layout["datasets"][name]
    return h5py.VirtualSource(source, "/" + name, shape=shape, dtype=dtype)


def _scalar_view(g: h5py.File, name: str, source: str, layout: dict, dataset: str, dump, fill) -> None:
    """The ``(n_nodes,)`` view ``name`` of the results' ``dataset`` (of its dump ``dump``, or whole
    when None), ``fill`` where the results are unreadable."""
    shape, dtype = layout["datasets"][dataset]
    view = h5py.VirtualLayout(shape=(int(np.prod(shape[1:] if dump is not None else shape)),), dtype=dtype)
    src = _source(source, layout, dataset)
    view[:] = src if dump is None else src[dump]
    g.create_virtual_dataset(name, view, fillvalue=fill)


def _write_views(path: Path, source: str, layout: dict) -> None:
    """The HDF5 file of views (see the module docstring) on the results file ``source`` (relative path)."""
    n = layout["nx"] * layout["ny"]
    with h5py.File(path, "w") as g:
        points = h5py.VirtualLayout(shape=(n, 3), dtype=layout["datasets"]["nodes/x"][1])
        for c, name in enumerate(("nodes/x", "nodes/y")):
            points[:, c] = _source(source, layout, name)
        g.create_virtual_dataset("points", points, fillvalue=0)
        g.create_dataset("quads", data=_quads(layout["nx"], layout["ny"]), compression="gzip")
        moving = "dumps/region" in layout["datasets"]
        if not moving:
            _scalar_view(g, "region", source, layout, "nodes/region", None, -1)
        for k in range(len(layout["times"])):
            if moving:
                _scalar_view(g, f"region/{k}", source, layout, "dumps/region", k, -1)
            _scalar_view(g, f"damage/{k}", source, layout, "dumps/damage", k, np.nan)
            for name in VECTORS:
                if f"dumps/{name}" in layout["datasets"]:
                    src = _source(source, layout, f"dumps/{name}")
                    vector = h5py.VirtualLayout(shape=(n, 3), dtype=layout["datasets"][f"dumps/{name}"][1])
                    for c in range(2):
                        vector[:, c] = src[k, c]
                    g.create_virtual_dataset(f"{name}/{k}", vector, fillvalue=0)


def _item(parent: ET.Element, ref: str, shape, dtype) -> None:
    dtype = np.dtype(dtype)
    ET.SubElement(parent, "DataItem", Dimensions=" ".join(map(str, shape)), DataType=_TYPES[dtype.kind],
                  Precision=str(dtype.itemsize), Format="HDF").text = ref


def _xdmf(layout: dict, ref: str) -> ET.ElementTree:
    """The XDMF document of the views in the file ``ref`` (relative path)."""
    n = layout["nx"] * layout["ny"]
    n_quads = (layout["nx"] - 1) * (layout["ny"] - 1)
    shapes = layout["datasets"]
    root = ET.Element("Xdmf", Version="3.0")
    series = ET.SubElement(ET.SubElement(root, "Domain"), "Grid", Name=layout["case"], GridType="Collection",
                           CollectionType="Temporal")
    for k, t in enumerate(layout["times"]):
        grid = ET.SubElement(series, "Grid", Name=f"dump_{k}", GridType="Uniform")
        ET.SubElement(grid, "Time", Value=repr(float(t)))
        _item(ET.SubElement(grid, "Topology", TopologyType="Quadrilateral", NumberOfElements=str(n_quads),
                            NodesPerElement="4"), f"{ref}:/quads", (n_quads, 4), np.int64)
        _item(ET.SubElement(grid, "Geometry", GeometryType="XYZ"), f"{ref}:/points", (n, 3), shapes["nodes/x"][1])
        fields = [("damage", "Scalar", f"/damage/{k}", (n,), shapes["dumps/damage"][1])]
        fields += [(name, "Vector", f"/{name}/{k}", (n, 3), shapes[f"dumps/{name}"][1]) for name in VECTORS
                   if f"dumps/{name}" in shapes]
        moving = "dumps/region" in shapes
        fields.append(("region", "Scalar", f"/region/{k}" if moving else "/region", (n,),
                       shapes["dumps/region" if moving else "nodes/region"][1]))
        for name, kind, dataset, shape, dtype in fields:
            _item(ET.SubElement(grid, "Attribute", Name=name, AttributeType=kind, Center="Node"), f"{ref}:{dataset}",
                  shape, dtype)
    ET.indent(root)
    return ET.ElementTree(root)


def write_xdmf(h5_path, xdmf_path=None, *, overwrite: bool = False) -> Path:
    """Write the XDMF 3 file of the jaxpd HDF5 output ``h5_path`` and its file of views; returns its path.

    **Arguments**

    - ``h5_path``: a jaxpd HDF5 file, complete or still being appended to (by this process or
      another), read-only or not: it is only read.
    - ``xdmf_path``: where to write; default ``h5_path`` with suffix ``.xdmf``. The views go to
      :func:`data_path` (``xdmf_path`` + ``.h5``).
    - ``overwrite``: replace existing output files (both are refused otherwise).

    **Returns** the XDMF path. Both files are written anew (each in one step) on every call, one
    time step per dump so far: call it again, with ``overwrite=True``, after more dumps.

    Raises ValueError if ``h5_path`` is not a jaxpd HDF5 file, or an output file exists (without
    ``overwrite``), is an input or cannot be written.

    >>> write_xdmf("jaxpd_branching.h5")  # doctest: +SKIP
    PosixPath('jaxpd_branching.xdmf')
    """
    h5_path = Path(h5_path)
    xdmf_path = h5_path.with_suffix(".xdmf") if xdmf_path is None else Path(xdmf_path)
    views = data_path(xdmf_path)
    for path in (xdmf_path, views):
        check_output(path, overwrite=overwrite, inputs=[h5_path], what="XDMF output file")
    layout = read_file(h5_path, lambda f: _layout(f, h5_path))
    source = os.path.relpath(h5_path.resolve(), views.resolve().parent)
    write_replacing(views, lambda tmp: _write_views(tmp, source, layout))
    document = _xdmf(layout, views.name)
    write_replacing(xdmf_path, lambda tmp: document.write(tmp, encoding="utf-8", xml_declaration=True))
    return xdmf_path
