"""Figures: drawn from a real run and a synthetic coupled file, saved as PNG."""

import subprocess
import sys

import matplotlib
import numpy as np
import pytest

import jaxpd
from jaxpd import plot
from jaxpd.geometry import Lattice
from jaxpd.io import REGIONS, DumpWriter

matplotlib.use("Agg")
from matplotlib.collections import PathCollection, QuadMesh  # noqa: E402
from matplotlib.contour import ContourSet  # noqa: E402
from matplotlib.image import imread  # noqa: E402


@pytest.fixture(scope="module")
def run_file(tmp_path_factory):
    out = tmp_path_factory.mktemp("plot") / "run.h5"
    jaxpd.run(jaxpd.branching(1, t_end=4e-6), out, progress=False)
    return out


@pytest.fixture
def coupled_file(tmp_path):
    """Zones Ω3 | Ω2 | Ω1 along x and a damage band along the notch."""
    lattice = Lattice(nx=30, ny=12, dx=1e-3, thickness=1e-3)
    x, y = lattice.coordinates()
    region = np.select([x < 10e-3, x < 15e-3, x < 20e-3], [REGIONS["xfe"], REGIONS["coupling_xfe"],
                                                          REGIONS["coupling_pd"]], REGIONS["pd"])
    out = tmp_path / "coupled.h5"
    writer = DumpWriter(out, lattice, case="coupled", config={"notch": [[0.0, 6e-3], [12e-3, 6e-3]]}, region=region)
    for k in range(2):
        writer.append(k * 1e-6, k, 0, (np.abs(y - 6e-3) < 1e-3) * (x < (12 + 4 * k) * 1e-3) * 0.5)
    writer.finish({})
    return out


def _png(path):
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert imread(path).ndim == 3


def _artists(fig, kind):
    return [a for ax in fig.axes for a in ax.get_children() if isinstance(a, kind)]


def test_damage_map(run_file, tmp_path):
    data = jaxpd.read(run_file)
    fig = plot.damage_map(run_file, dump=1, out=tmp_path / "d.png")
    _png(tmp_path / "d.png")
    (mesh,) = _artists(fig, QuadMesh)
    np.testing.assert_array_equal(np.asarray(mesh.get_array()).reshape(40, 100), data.damage[1])
    assert mesh.get_clim() == (0, 1)
    assert fig.axes[0].get_title() == "branching, t = 2.0 µs"
    assert not _artists(fig, ContourSet) and not fig.axes[0].texts  # one region: no zones
    (crack,) = [ln for ln in fig.axes[0].lines if ln.get_label() == "pre-crack"]
    np.testing.assert_allclose(crack.get_xydata(), [[0, 20], [50, 20]])


def test_damage_map_zones(coupled_file, tmp_path):
    data = jaxpd.read(coupled_file)
    fig = plot.damage_map(data, out=tmp_path / "z.png")
    _png(tmp_path / "z.png")
    (mesh,) = _artists(fig, QuadMesh)
    np.testing.assert_array_equal(np.asarray(mesh.get_array()).reshape(12, 30), data.damage[-1])
    assert data.damage[-1].max() == 0.5
    assert sorted(t.get_text() for t in fig.axes[0].texts) == ["Ω1 (PD)", "Ω2 (coupling)", "Ω3 (XFE)"]
    (lines,) = _artists(fig, ContourSet)
    np.testing.assert_array_equal(lines.levels, [1.5, 2.5])
    boundaries = sorted({round(float(v), 6) for seg in lines.allsegs for s in seg for v in s[:, 0]})
    assert boundaries == [10.0, 20.0]


def test_crack_path_and_speed(coupled_file, tmp_path):
    data = jaxpd.read(coupled_file)
    history = jaxpd.crack_history(data.times, data.damage, data.lattice, data.cracks[0])
    fig = plot.crack_path(coupled_file, out=tmp_path / "p.png")
    _png(tmp_path / "p.png")
    (dots,) = _artists(fig, PathCollection)
    np.testing.assert_allclose(dots.get_offsets(), np.concatenate(history.tips) * 1e3)
    fig = plot.crack_speed(data, rayleigh=3036.0, out=tmp_path / "s.png")
    _png(tmp_path / "s.png")
    lines = {ln.get_label(): ln for ln in fig.axes[0].lines}
    np.testing.assert_allclose(lines["jaxpd"].get_ydata(), history.speeds)
    assert {float(ln.get_ydata()[0]) for label, ln in lines.items() if label != "jaxpd"} == {
        1736.0, 1681.0, 1580.0, 3036.0}
    bare = plot.crack_speed(data, references=False)
    assert [ln.get_label() for ln in bare.axes[0].lines] == ["jaxpd"]


def test_summary_figure(run_file, tmp_path):
    fig = plot.summary_figure(run_file, out=tmp_path / "summary.png")
    _png(tmp_path / "summary.png")
    assert [ax.get_xlabel() for ax in fig.axes if ax.get_label() != "<colorbar>"][:3] == [
        "x (mm)", "x (mm)", "t (µs)"]


def test_no_dumps(tmp_path):
    writer = DumpWriter(tmp_path / "e.h5", Lattice(nx=4, ny=3, dx=1e-3, thickness=1e-3), case="c", config={})
    writer.close()
    with pytest.raises(ValueError, match="no dumps"):
        plot.damage_map(tmp_path / "e.h5")


def test_lazy_matplotlib():
    code = "import sys, jaxpd, jaxpd.plot; assert 'matplotlib' not in sys.modules"
    assert subprocess.run([sys.executable, "-c", code]).returncode == 0
