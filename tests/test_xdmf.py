"""The XDMF sidecar, read back with meshio's XDMF time-series reader."""

import h5py
import meshio
import numpy as np
import pytest

import jaxpd
from jaxpd.geometry import Lattice
from jaxpd.io.hdf5 import DumpWriter
from jaxpd.model import REGIONS
from jaxpd.io.xdmf import data_path, write_xdmf


def _read_back(xdmf):
    with meshio.xdmf.TimeSeriesReader(xdmf) as reader:
        points, cells = reader.read_points_cells()
        steps = [reader.read_data(k) for k in range(reader.num_steps)]
    return points, cells, steps


def _check(xdmf, h5):
    points, cells, steps = _read_back(xdmf)
    with h5py.File(h5, "r") as f:
        d = f["dumps"]
        assert [t for t, _, _ in steps] == list(d["time"][()])
        np.testing.assert_array_equal(points, np.stack([f["nodes/x"], f["nodes/y"], np.zeros(len(points))], axis=1))
        nx, ny = f["lattice"].attrs["nx"], f["lattice"].attrs["ny"]
        assert [c.type for c in cells] == ["quad"] and cells[0].data.shape == ((nx - 1) * (ny - 1), 4)
        for k, (_, fields, _) in enumerate(steps):
            np.testing.assert_array_equal(fields["damage"], d["damage"][k].ravel())
            np.testing.assert_array_equal(fields["region"], d["region"][k].ravel() if "region" in d
                                          else f["nodes/region"][()])
            for name in ("displacement", "velocity"):
                if name in d:
                    ux, uy = d[name][k].reshape(2, -1)
                    np.testing.assert_array_equal(fields[name], np.stack([ux, uy, 0 * ux], axis=1))
                else:
                    assert name not in fields
    return steps


def test_run_round_trip(tmp_path):
    out = tmp_path / "run.h5"
    jaxpd.run(jaxpd.branching(1, t_end=4e-6), out, save_fields=True, progress=False)
    xdmf = write_xdmf(out)
    assert xdmf == tmp_path / "run.xdmf" and '"HDF">run.xdmf.h5:/' in xdmf.read_text()
    steps = _check(xdmf, out)
    np.testing.assert_allclose([t for t, _, _ in steps], [0.0, 2e-6, 4e-6], rtol=1e-12)
    assert np.abs(steps[-1][1]["displacement"]).max() > 0 and np.abs(steps[-1][1]["velocity"]).max() > 0
    assert jaxpd.read(out).damage.shape == (3, 40, 100)  # the reader ignores /xdmf


def test_file_being_appended(tmp_path):
    """Written after every dump while the writer holds the file open; quads are node-ordered."""
    lattice = Lattice(nx=5, ny=3, dx=1e-3, thickness=1e-3)
    region = np.full(lattice.shape, REGIONS["pd"])
    region[:, 3:] = REGIONS["xfe"]
    h5, xdmf = tmp_path / "a.h5", tmp_path / "sub" / "a.xdmf"
    xdmf.parent.mkdir()
    writer = DumpWriter(h5, lattice, case="synthetic", config={}, region=region)
    rng = np.random.default_rng(0)
    for k in range(3):
        writer.append(k * 1e-6, k, k, rng.random(lattice.shape, np.float32))
        assert write_xdmf(h5, xdmf, overwrite=True) == xdmf
        assert len(_check(xdmf, h5)) == k + 1
    writer.finish({})
    assert "a.xdmf.h5:/damage/2" in xdmf.read_text()
    with h5py.File(data_path(xdmf), "r") as views:
        assert views["damage/2"].virtual_sources()[0].file_name == "../a.h5"
    points, cells, _ = _read_back(xdmf)
    np.testing.assert_array_equal(points[cells[0].data[0], :2] / 1e-3, [[0.5, 0.5], [1.5, 0.5], [1.5, 1.5], [0.5, 1.5]])


def test_moving_region(tmp_path):
    """A run whose region moves (adaptive) shows each dump's own region."""
    lattice = Lattice(nx=6, ny=4, dx=1e-3, thickness=1e-3)
    h5 = tmp_path / "moving.h5"
    writer = DumpWriter(h5, lattice, case="synthetic", config={}, moving_region=True)
    for k in range(3):
        region = np.full(lattice.shape, REGIONS["xfe"], np.int8)
        region[:, k:k + 2] = REGIONS["pd"]
        writer.append(k * 1e-6, k, 0, np.zeros(lattice.shape, np.float32), region)
    with pytest.raises(ValueError, match="region"):
        writer.append(3e-6, 3, 0, np.zeros(lattice.shape, np.float32))
    writer.finish({})
    steps = _check(write_xdmf(h5), h5)
    assert [int(np.sum(fields["region"] == REGIONS["pd"])) for _, fields, _ in steps] == [8, 8, 8]
    assert not np.array_equal(steps[0][1]["region"], steps[2][1]["region"])
    np.testing.assert_array_equal(jaxpd.read(h5).region_at(1), jaxpd.read(h5).regions[1])


def test_not_jaxpd(tmp_path):
    bad = tmp_path / "bad.h5"
    h5py.File(bad, "w").close()
    with pytest.raises(ValueError, match="not a jaxpd output file"):
        write_xdmf(bad)
    with pytest.raises(ValueError, match="not a readable HDF5 file"):
        write_xdmf(tmp_path / "missing.h5")
