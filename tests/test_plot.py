"""Figures: drawn from a real run and a synthetic coupled file, saved as PNG."""

import subprocess
import sys

import matplotlib
import numpy as np
import pytest

import jaxpd
from jaxpd import plot
from jaxpd.geometry import Lattice
from jaxpd.io.hdf5 import DumpWriter
from jaxpd.model import REGIONS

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


@pytest.fixture(scope="module")
def kw_file(tmp_path_factory):
    """A short Kalthoff–Winkler run (coupled): both cracks have just initiated at 30 µs."""
    out = tmp_path_factory.mktemp("kw") / "kw.h5"
    jaxpd.run(jaxpd.kalthoff_winkler(t_end=30e-6), out, progress=False)
    return out


@pytest.mark.slow
def test_kalthoff_winkler_paths(kw_file, tmp_path):
    data = jaxpd.read(kw_file)
    histories = [jaxpd.crack_history(data.times, data.damage, data.lattice, c) for c in data.cracks]
    fig = plot.kalthoff_winkler_paths(kw_file, out=tmp_path / "kw.png")
    _png(tmp_path / "kw.png")
    dots = _artists(fig, PathCollection)
    assert len(dots) == 2
    for d, h in zip(dots, histories):
        np.testing.assert_allclose(d.get_offsets(), np.concatenate(h.tips) * 1e3)
    notches = [ln.get_xydata() for ln in fig.axes[0].lines if ln.get_color() == "k" and ln.get_linewidth() == 2]
    np.testing.assert_allclose(notches, [[[0, 75], [50, 75]], [[0, 125], [50, 125]]])
    # experiment: 70° from each notch tip, away from the impacted strip (down from the lower notch, up from the upper)
    ref = [ln.get_xydata() for ln in fig.axes[0].lines if ln.get_linestyle() == "--"]
    assert len(ref) == 2
    for seg, y0, sign in zip(ref, (75, 125), (-1, 1)):
        np.testing.assert_allclose(seg[0], [50, y0])
        d = seg[1] - seg[0]
        np.testing.assert_allclose(np.degrees(np.arctan2(sign * d[1], d[0])), 70.0)
    # measured angles: the summary's (20 mm), drawn as lines at that angle and written as text
    angles = data.summary["crack_angle_deg"]
    assert all(a is not None and 0 < a < 90 for a in angles)
    texts = sorted(t.get_text() for t in fig.axes[0].texts)
    assert texts == [f"crack {k + 1}: {a:.1f}°" for k, a in enumerate(angles)]
    measured = [ln.get_xydata() for ln in fig.axes[0].lines if ln.get_color() == "tab:red"]
    for seg, a, sign in zip(measured, angles, (-1, 1)):
        d = seg[1] - seg[0]
        np.testing.assert_allclose(np.hypot(*d), 20.0)
        np.testing.assert_allclose(np.degrees(np.arctan2(sign * d[1], d[0])), a, rtol=1e-6)
    # another length: measured from the histories
    fig = plot.kalthoff_winkler_paths(data, angle_length=5e-3)
    texts = sorted(t.get_text() for t in fig.axes[0].texts)
    assert texts == [f"crack {k + 1}: {h.angle_deg(5e-3):.1f}°" for k, h in enumerate(histories)]


def test_kalthoff_winkler_paths_no_growth(coupled_file):
    """A crack that has not grown is marked as such, with no measured line."""
    data = jaxpd.read(coupled_file)
    data.damage[:] = 0.0
    fig = plot.kalthoff_winkler_paths(data)
    assert [t.get_text() for t in fig.axes[0].texts] == ["crack 1: no growth"]
    assert not [ln for ln in fig.axes[0].lines if ln.get_color() == "tab:red"]


@pytest.fixture(scope="module")
def convergence_files(tmp_path_factory):
    """Case 1 to 46 µs (branched) and case 2 to 20 µs (not yet branched)."""
    root = tmp_path_factory.mktemp("conv")
    jaxpd.run(jaxpd.branching(1), root / "b1.h5", progress=False)
    jaxpd.run(jaxpd.branching(2, t_end=20e-6), root / "b2.h5", progress=False)
    return root / "b1.h5", root / "b2.h5"


@pytest.mark.slow
def test_convergence(convergence_files, tmp_path):
    datas = [jaxpd.read(p) for p in convergence_files]
    histories = [jaxpd.crack_history(d.times, d.damage, d.lattice, d.cracks[0]) for d in datas]
    assert histories[0].branch_point is not None and histories[1].branch_point is None
    fig = plot.convergence(convergence_files, out=tmp_path / "c.png")
    _png(tmp_path / "c.png")
    ax_x, ax_v = [ax for ax in fig.axes if ax.get_label() != "<colorbar>"]
    lines = {ln.get_label(): ln for ln in ax_x.lines}
    np.testing.assert_allclose(lines["branch x"].get_xdata(), [2, 4])  # sorted by δ (mm)
    np.testing.assert_allclose(lines["branch x"].get_ydata(), [np.nan, histories[0].branch_point[0] * 1e3])
    np.testing.assert_allclose(lines["final tip x (mean)"].get_ydata(),
                               [histories[1].tips[-1][:, 0].mean() * 1e3, histories[0].tips[-1][:, 0].mean() * 1e3])
    assert float(lines["paper: branching ≈ 71 mm"].get_ydata()[0]) == 71.0
    assert float(lines["paper: tips ≈ 94 mm"].get_ydata()[0]) == 94.0
    speeds = {ln.get_label(): ln for ln in ax_v.lines}
    assert list(speeds) == ["δ = 4 mm", "δ = 2 mm"]
    for h, ln in zip(histories, speeds.values()):
        np.testing.assert_allclose(ln.get_xdata(), h.times * 1e6)
        np.testing.assert_allclose(ln.get_ydata(), h.speeds)
    fig = plot.convergence(datas, labels=["coarse", "fine"])
    assert [ln.get_label() for ln in fig.axes[1].lines] == ["coarse", "fine"]
    with pytest.raises(ValueError, match="labels"):
        plot.convergence(datas, labels=["one"])
