"""XDMF 3 sidecar for a jaxpd HDF5 output, so ParaView (or meshio) opens a run as a time series.

The XDMF file holds no data: it names datasets of the HDF5 file by relative file name. XDMF
readers such as meshio's read each DataItem as one whole HDF5 dataset (no HyperSlab, no
Function), so :func:`write_xdmf` adds *virtual datasets* (HDF5 VDS: views, no copied data) and
the quad connectivity to the HDF5 file, under ``/xdmf``::

    /xdmf/points            (n_nodes, 3) view of /nodes/x, /nodes/y; z = 0 (fill value)
    /xdmf/quads             ((ny-1)(nx-1), 4) int64 node ids of the quads between nodes (stored)
    /xdmf/damage/K          (n_nodes,) view of /dumps/damage[K]
    /xdmf/displacement/K    (n_nodes, 3) view of /dumps/displacement[K]; z = 0 (if dumped)

Each time step is a quad mesh with node attributes ``damage``, ``displacement`` (vector, m, if
dumped) and ``region`` (:data:`jaxpd.io.REGIONS`); times in s.
"""

from __future__ import annotations

import os
from pathlib import Path
from xml.etree import ElementTree as ET

import h5py
import numpy as np

from jaxpd.io import FORMAT

_TYPES = {"f": "Float", "i": "Int", "u": "UInt"}


def _quads(nx: int, ny: int) -> np.ndarray:
    """Counter-clockwise node ids ``((ny-1)(nx-1), 4)`` of the cells between the nodes."""
    j, i = np.meshgrid(np.arange(ny - 1), np.arange(nx - 1), indexing="ij")
    first = (j * nx + i).ravel()
    return np.stack([first, first + 1, first + nx + 1, first + nx], axis=1).astype(np.int64)


def _view(group: h5py.Group, name: str, source: h5py.Dataset, k: int, n: int) -> None:
    """Create ``group[name]`` (unless present): a virtual dataset viewing ``source[k]``.

    A scalar dump ``source[k]`` of shape ``(ny, nx)`` gives ``(n,)``; a vector dump ``(2, ny, nx)``
    gives ``(n, 3)`` with component c in column c and 0 in the rest.
    """
    if name in group:
        return
    src = h5py.VirtualSource(".", source.name, shape=source.shape, dtype=source.dtype)
    if source.ndim == 3:
        layout = h5py.VirtualLayout(shape=(n,), dtype=source.dtype)
        layout[:] = src[k]
    else:
        layout = h5py.VirtualLayout(shape=(n, 3), dtype=source.dtype)
        for c in range(source.shape[1]):
            layout[:, c] = src[k, c]
    group.create_virtual_dataset(name, layout, fillvalue=0)


def _views(f: h5py.File) -> None:
    """Add the missing ``/xdmf`` datasets, views for every dump."""
    nx, ny = int(f["lattice"].attrs["nx"]), int(f["lattice"].attrs["ny"])
    n = nx * ny
    g = f.require_group("xdmf")
    if "points" not in g:
        layout = h5py.VirtualLayout(shape=(n, 3), dtype=f["nodes/x"].dtype)
        for c, name in enumerate(("nodes/x", "nodes/y")):
            layout[:, c] = h5py.VirtualSource(".", "/" + name, shape=(n,), dtype=f[name].dtype)
        g.create_virtual_dataset("points", layout, fillvalue=0)
    if "quads" not in g:
        g.create_dataset("quads", data=_quads(nx, ny), compression="gzip")
    dumps = f["dumps"]
    for k in range(dumps["time"].shape[0]):
        _view(g.require_group("damage"), str(k), dumps["damage"], k, n)
        if "displacement" in dumps:
            _view(g.require_group("displacement"), str(k), dumps["displacement"], k, n)


def _item(parent: ET.Element, ref: str, ds: h5py.Dataset) -> None:
    ET.SubElement(parent, "DataItem", Dimensions=" ".join(map(str, ds.shape)), DataType=_TYPES[ds.dtype.kind],
                  Precision=str(ds.dtype.itemsize), Format="HDF").text = f"{ref}:{ds.name}"


def write_xdmf(h5_path, xdmf_path=None) -> Path:
    """Write the XDMF 3 file of the jaxpd HDF5 output ``h5_path``; returns its path.

    **Arguments**

    - ``h5_path``: a jaxpd HDF5 file, complete or still being appended to (it may be open in
      this process, e.g. by the running :class:`~jaxpd.io.DumpWriter`). Its ``/xdmf`` group
      (see the module docstring) is brought up to date: this function writes to the file.
    - ``xdmf_path``: where to write; default ``h5_path`` with suffix ``.xdmf``.

    **Returns** the XDMF path. The whole XDMF file is rewritten (atomically) on each call, one
    time step per dump, so call it after each dump or at the end.

    Raises ValueError if ``h5_path`` is not a writable jaxpd HDF5 file.

    >>> write_xdmf("jaxpd_branching.h5")  # doctest: +SKIP
    PosixPath('jaxpd_branching.xdmf')
    """
    h5_path = Path(h5_path)
    xdmf_path = h5_path.with_suffix(".xdmf") if xdmf_path is None else Path(xdmf_path)
    ref = os.path.relpath(h5_path.resolve(), xdmf_path.resolve().parent)
    try:
        f = h5py.File(h5_path, "r+")
    except OSError as err:
        raise ValueError(f"file {h5_path!s} is not a writable HDF5 file ({err.__class__.__name__})") from None
    with f:
        if f.attrs.get("format") != FORMAT or "dumps" not in f or "lattice" not in f:
            raise ValueError(f"file {h5_path!s} is not a jaxpd output file (no jaxpd format attribute)")
        _views(f)
        g, dumps = f["xdmf"], f["dumps"]
        n_quads = g["quads"].shape[0]
        root = ET.Element("Xdmf", Version="3.0")
        series = ET.SubElement(ET.SubElement(root, "Domain"), "Grid", Name=str(f.attrs.get("case", "jaxpd")),
                               GridType="Collection", CollectionType="Temporal")
        for k, t in enumerate(dumps["time"][()]):
            grid = ET.SubElement(series, "Grid", Name=f"dump_{k}", GridType="Uniform")
            ET.SubElement(grid, "Time", Value=repr(float(t)))
            _item(ET.SubElement(grid, "Topology", TopologyType="Quadrilateral", NumberOfElements=str(n_quads),
                                NodesPerElement="4"), ref, g["quads"])
            _item(ET.SubElement(grid, "Geometry", GeometryType="XYZ"), ref, g["points"])
            fields = [("damage", "Scalar", g[f"damage/{k}"])]
            if "displacement" in g:
                fields.append(("displacement", "Vector", g[f"displacement/{k}"]))
            fields.append(("region", "Scalar", f["nodes/region"]))
            for name, kind, ds in fields:
                _item(ET.SubElement(grid, "Attribute", Name=name, AttributeType=kind, Center="Node"), ref, ds)
    ET.indent(root)
    tmp = xdmf_path.with_name(xdmf_path.name + ".tmp")
    ET.ElementTree(root).write(tmp, encoding="utf-8", xml_declaration=True)
    os.replace(tmp, xdmf_path)
    return xdmf_path
