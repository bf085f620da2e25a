"""Figures: drawn from real runs and synthetic files (a coupled strip, a Kalthoff–Winkler-shaped and a
branching-shaped plate with zones and references), saved as PNG; text placement, layout and captions
measured on an Agg canvas."""

import subprocess
import sys

import matplotlib
import numpy as np
import pytest

import jaxpd
from jaxpd import plot
from jaxpd.cases.references import references
from jaxpd.geometry import Lattice
from jaxpd.io.hdf5 import DumpWriter
from jaxpd.model import REGIONS

matplotlib.use("Agg")
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.collections import PathCollection, QuadMesh  # noqa: E402
from matplotlib.contour import ContourSet  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.image import imread  # noqa: E402
from matplotlib.text import Annotation  # noqa: E402

GLASS_SPEEDS = {1736.0, 1681.0, 1580.0}  # the soda-lime plate's published speeds (paper §6.1.2)


@pytest.fixture(scope="module")
def run_file(tmp_path_factory):
    out = tmp_path_factory.mktemp("plot") / "run.h5"
    jaxpd.run(jaxpd.branching(1, t_end=4e-6), out, progress=False)
    return out


@pytest.fixture
def coupled_file(tmp_path):
    """Zones Ω3 | Ω2 | Ω1 along x and a damage band along the notch; no references."""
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


def _plate_file(out, nx, ny, notches, angles_deg, xfe_x, config, dx=2e-3):
    """A coupled plate of ``nx`` × ``ny`` nodes: XFE at x < ``xfe_x``, a two-column coupling strip
    (one coupling-XFE, one coupling-PD column), PD beyond; three dumps 20 µs apart of a crack
    growing 0, 30, 60 mm from each notch tip at its angle (degrees)."""
    lattice = Lattice(nx=nx, ny=ny, dx=dx, thickness=1e-3)
    x, y = lattice.coordinates()
    region = np.select([x < xfe_x, x < xfe_x + dx, x < xfe_x + 2 * dx],
                       [REGIONS["xfe"], REGIONS["coupling_xfe"], REGIONS["coupling_pd"]], REGIONS["pd"])
    config = dict(notches=[[list(a), list(b)] for a, b in notches], model="coupled", dx_m=dx, dtype="float32",
                  **config)
    writer = DumpWriter(out, lattice, case=config["case"], config=config, region=region)
    for k, grown in enumerate((0.0, 30e-3, 60e-3)):
        damage = np.zeros(lattice.shape)
        for (_, tip), angle in zip(notches, np.radians(angles_deg)):
            d = np.array([np.cos(angle), np.sin(angle)])
            t = np.clip((x - tip[0]) * d[0] + (y - tip[1]) * d[1], 0, grown)
            near = np.hypot(x - tip[0] - t * d[0], y - tip[1] - t * d[1]) < 1.1 * dx
            damage = np.maximum(damage, 0.8 * near * (grown > 0))
        writer.append(k * 20e-6, k, 0, damage)
    writer.finish({})
    return out


@pytest.fixture(scope="module")
def kw_like(tmp_path_factory):
    """Kalthoff–Winkler-shaped: 100 × 200 mm (50 × 100 nodes), notches at y = 75 and 125 mm, XFE at
    x < 42 mm, cracks at ∓70°, the case's references at the paper's configuration."""
    return _plate_file(tmp_path_factory.mktemp("kw_like") / "kw.h5", 50, 100,
                       [((0, 75e-3), (50e-3, 75e-3)), ((0, 125e-3), (50e-3, 125e-3))], (-70, 70), 42e-3,
                       dict(case="kalthoff_winkler", horizon_m=8e-3,
                            references=references("kalthoff_winkler", jaxpd.maraging_steel(),
                                                  paper_configuration=True)))


def _branching_like(out, case="branching", horizon=8e-3, paper=True, dx=2e-3):
    """Branching-shaped: 100 × 40 mm, notch along y = 20 mm to x = 50 mm, XFE at x < 44 mm; the
    references of ``case`` (Duran 50 or soda-lime), with the published numbers if ``paper``."""
    material = jaxpd.soda_lime() if case == "crack_speed" else jaxpd.duran50()
    return _plate_file(out, round(0.1 / dx), round(0.04 / dx), [((0, 20e-3), (50e-3, 20e-3))], (0,), 44e-3,
                       dict(case=case, horizon_m=horizon, references=references(case, material,
                                                                                paper_configuration=paper)),
                       dx=dx)


@pytest.fixture(scope="module")
def branching_like(tmp_path_factory):
    return _branching_like(tmp_path_factory.mktemp("branching_like") / "b.h5")


def _png(path):
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert imread(path).ndim == 3


def _artists(fig, kind):
    return [a for ax in fig.axes for a in ax.get_children() if isinstance(a, kind)]


def _main_axes(fig):
    return [ax for ax in fig.axes if ax.get_label() != "<colorbar>"]


def _drawn(fig):
    """``fig`` drawn on an Agg canvas (the layout and aspect applied); its renderer."""
    if not isinstance(fig.canvas, FigureCanvasAgg):
        FigureCanvasAgg(fig)
    fig.canvas.draw()
    return fig.canvas.get_renderer()


def _text_overlaps(fig):
    """Pairs of texts of one axes (its texts, annotations and title) whose drawn boxes overlap."""
    renderer = _drawn(fig)
    pairs = []
    for ax in fig.axes:
        texts = [t for t in [*ax.texts, ax.title] if t.get_text()]
        boxes = [t.get_window_extent(renderer) for t in texts]
        pairs += [(texts[i].get_text(), texts[j].get_text()) for i in range(len(texts)) for j in range(i)
                  if boxes[i].overlaps(boxes[j])]
    return pairs


def _caption_text(text):
    """A drawn caption (wrapped at " · ") as one line."""
    return text.replace("\n", " · ")


def test_damage_map(run_file, tmp_path):
    data = jaxpd.read(run_file)
    fig = plot.damage_map(run_file, dump=1, out=tmp_path / "d.png")
    _png(tmp_path / "d.png")
    (mesh,) = _artists(fig, QuadMesh)
    np.testing.assert_array_equal(np.asarray(mesh.get_array()).reshape(40, 100), data.damage[1])
    assert mesh.get_clim() == (0, 1)
    assert fig.axes[0].get_title() == "damage, t = 2.0 µs"
    assert _caption_text(fig.get_suptitle()) == plot.caption(data) == (
        f"branching · pd · δ = 4 mm · Δx = 1 mm · float32 · jaxpd {jaxpd.__version__}")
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
    assert not _text_overlaps(fig)


def _zone_labels(ax):
    return {t.get_text(): t for t in ax.texts if t.get_text() in plot.ZONES}


@pytest.mark.parametrize("name", ["kw_like", "branching_like"])
def test_zone_labels_apart(name, request):
    """The labels of Ω3, Ω2 and Ω1 overlap nothing, lie on the plate, clear of the notch lines; the
    narrow coupling strip's label sits beside it with an arrow into the strip."""
    data = jaxpd.read(request.getfixturevalue(name))
    notch_y = sorted({c.end[1] * 1e3 for c in data.cracks})
    x, _ = data.lattice.coordinates()
    strip = np.isin(data.region, plot.ZONES["Ω2 (coupling)"])
    strip_x = (x[strip].min() * 1e3, x[strip].max() * 1e3)
    figures = [plot.damage_map(data, dump=0), plot.damage_map(data), plot.summary_figure(data)]
    fig = Figure(figsize=(11, 8.5) if name == "kw_like" else (12, 3.8), layout="constrained")
    ax_d, ax_p = fig.subplots(1, 2)
    plot.damage_map(data, ax=ax_d)  # the notebooks' layouts: panels of the user's figure
    plot.crack_path(data, ax=ax_p)
    for fig in [*figures, fig]:
        assert _text_overlaps(fig) == []
        ax = _main_axes(fig)[0]
        labels = _zone_labels(ax)
        assert sorted(labels) == sorted(plot.ZONES)
        renderer = _drawn(fig)
        plate = ax.get_window_extent(renderer)
        for label, text in labels.items():
            box = text.get_window_extent(renderer)
            assert plate.x0 <= box.x0 and box.x1 <= plate.x1 and plate.y0 <= box.y0 and box.y1 <= plate.y1, label
            for y in ax.transData.transform([(0, y) for y in notch_y])[:, 1]:
                assert not box.y0 <= y <= box.y1, (label, "on a notch line")
        arrow = labels["Ω2 (coupling)"]
        assert isinstance(arrow, Annotation) and arrow.arrow_patch is not None
        assert strip_x[0] <= arrow.xy[0] <= strip_x[1]


def test_zone_labels_avoid_damage(kw_like):
    """A label moves off a grown crack: none of them covers a damaged node of the drawn dump."""
    data = jaxpd.read(kw_like)
    x, y = data.lattice.coordinates()
    fig = plot.damage_map(data)
    renderer = _drawn(fig)
    ax = fig.axes[0]
    cracked = ax.transData.transform(np.stack([x[data.damage[-1] > 0], y[data.damage[-1] > 0]], axis=1) * 1e3)
    assert len(cracked) > 50
    for label, text in _zone_labels(ax).items():
        box = text.get_window_extent(renderer)
        inside = ((cracked[:, 0] >= box.x0) & (cracked[:, 0] <= box.x1) & (cracked[:, 1] >= box.y0)
                  & (cracked[:, 1] <= box.y1))
        assert not inside.any(), label
    # at the first dump (no damage) the PD label takes its preferred height, near the top (85 %)
    ax0 = plot.damage_map(data, dump=0).axes[0]
    assert _zone_labels(ax0)["Ω1 (PD)"].get_position()[1] > 0.8 * 200
    assert _zone_labels(ax)["Ω1 (PD)"].get_position()[1] < 0.8 * 200


def _speed_lines(ax):
    return {ln.get_label(): float(ln.get_ydata()[0]) for ln in ax.lines if not ln.get_label().startswith("jaxpd")}


def test_speed_references_per_case(kw_like, branching_like, coupled_file, tmp_path):
    """Each run draws its own references: c_R of its material, published speeds only where its case has them."""
    kw = jaxpd.read(kw_like)
    c_r = jaxpd.rayleigh_speed(jaxpd.maraging_steel())
    assert _speed_lines(plot.crack_speed(kw).axes[0]) == {f"$c_R$ = {c_r:.0f} m/s": pytest.approx(c_r)}
    summary = _main_axes(plot.summary_figure(kw))[2]
    assert _speed_lines(summary) == {f"$c_R$ = {c_r:.0f} m/s": pytest.approx(c_r)}
    duran = jaxpd.rayleigh_speed(jaxpd.duran50())
    assert list(_speed_lines(plot.crack_speed(branching_like).axes[0]).values()) == [pytest.approx(duran)]
    soda = jaxpd.read(_branching_like(tmp_path / "soda.h5", case="crack_speed"))
    lines = _speed_lines(plot.crack_speed(soda).axes[0])
    assert sorted(lines.values()) == sorted(GLASS_SPEEDS) + [pytest.approx(jaxpd.rayleigh_speed(jaxpd.soda_lime()))]
    assert "experiment (Bowden et al. 1967): 1580 m/s" in lines
    away = jaxpd.read(_branching_like(tmp_path / "away.h5", case="crack_speed", paper=False))
    assert list(_speed_lines(plot.crack_speed(away).axes[0]).values()) == [
        pytest.approx(jaxpd.rayleigh_speed(jaxpd.soda_lime()))]
    # a run set up by hand: none; an explicit c_R is drawn, also without the run's references
    bare = jaxpd.read(coupled_file)
    assert [ln.get_label() for ln in plot.crack_speed(bare).axes[0].lines] == ["jaxpd"]
    assert _speed_lines(plot.crack_speed(bare, rayleigh=3000.0).axes[0]) == {"$c_R$ = 3000 m/s": 3000.0}
    assert _speed_lines(plot.crack_speed(soda, rayleigh=3000.0).axes[0])["$c_R$ = 3000 m/s"] == 3000.0
    assert _speed_lines(plot.crack_speed(soda, references=False).axes[0]) == {}
    assert _speed_lines(plot.crack_speed(kw, rayleigh=3000.0, references=False).axes[0]) == {
        "$c_R$ = 3000 m/s": 3000.0}
    assert not hasattr(plot, "REFERENCE_SPEEDS")


def _dashed(ax):
    return [ln.get_xydata() for ln in ax.lines if ln.get_linestyle() == "--"]


def test_reference_angle(kw_like, coupled_file, tmp_path):
    """The experiment's 70° comes from the run's references, from each notch tip away from the strip."""
    data = jaxpd.read(kw_like)
    for ax in (plot.kalthoff_winkler_paths(data).axes[0], _main_axes(plot.summary_figure(data))[1]):
        ref = _dashed(ax)
        assert len(ref) == 2
        for seg, y0, sign in zip(ref, (75, 125), (-1, 1)):
            np.testing.assert_allclose(seg[0], [50, y0])
            d = seg[1] - seg[0]
            np.testing.assert_allclose(np.degrees(np.arctan2(sign * d[1], d[0])), 70.0)
        assert "experiment (Kalthoff & Winkler) ≈ 70°" in [t.get_text() for t in ax.get_legend().get_texts()]
    bare = _main_axes(plot.summary_figure(data, references=False))
    assert _dashed(bare[1]) == [] and _speed_lines(bare[2]) == {}
    data.config["references"]["crack_angle_deg"][0]["value"] = 65.0
    d = _dashed(plot.kalthoff_winkler_paths(data).axes[0])[0]
    np.testing.assert_allclose(np.degrees(np.arctan2(d[0, 1] - d[1, 1], d[1, 0] - d[0, 0])), 65.0)
    del data.config["references"]["crack_angle_deg"]
    assert _dashed(plot.kalthoff_winkler_paths(data).axes[0]) == []
    assert _dashed(plot.kalthoff_winkler_paths(coupled_file).axes[0]) == []
    assert _dashed(_main_axes(plot.summary_figure(coupled_file))[1]) == []
    assert not hasattr(plot, "KALTHOFF_WINKLER_ANGLE_DEG")


def test_caption(kw_like, branching_like, coupled_file, tmp_path):
    version = jaxpd.__version__
    assert plot.caption(kw_like) == (
        f"kalthoff_winkler · coupled · δ = 8 mm · Δx = 2 mm · float32 · jaxpd {version}")
    # set up by hand: what the file records (no model, δ or dtype here), Δx from the lattice
    assert plot.caption(coupled_file) == f"coupled · Δx = 1 mm · jaxpd {version}"
    fine = _branching_like(tmp_path / "fine.h5", horizon=4e-3, dx=1e-3)
    assert plot.caption([branching_like, fine]) == (
        f"branching · coupled · float32 · jaxpd {version} · per run: δ = 8, 4 mm · Δx = 2, 1 mm")
    assert plot.caption([kw_like, coupled_file]) == (
        f"jaxpd {version} · per run: case: kalthoff_winkler, coupled · model: coupled, ? · δ = 8, ? mm · "
        "Δx = 2, 1 mm · dtype: float32, ?")
    # on every figure: the suptitle of a figure made here, the title's last line(s) in a given ax
    data = jaxpd.read(kw_like)
    for fig in (plot.damage_map(data), plot.crack_path(data), plot.crack_speed(data), plot.summary_figure(data),
                plot.kalthoff_winkler_paths(data)):
        assert _caption_text(fig.get_suptitle()) == plot.caption(data)
        _drawn(fig)
        box = fig._suptitle.get_window_extent()
        assert 0 <= box.x0 and box.x1 <= fig.bbox.x1  # wrapped to the figure's width
    fig = Figure(figsize=(9, 6))
    ax_d, ax_v = fig.subplots(1, 2)
    plot.damage_map(data, ax=ax_d)
    plot.crack_speed(data, ax=ax_v)
    assert fig.get_suptitle() == ""
    for ax, title in ((ax_d, "damage, t = 40.0 µs"), (ax_v, "crack speed")):
        first, *rest = ax.get_title().split("\n")
        assert first == title and " · ".join(rest) == plot.caption(data)


@pytest.mark.parametrize("name", ["kw_like", "branching_like"])
def test_layout_follows_aspect(name, request):
    """Plate panels are shaped like the plate and fill the canvas: a tall specimen gets a tall
    figure with narrow plate panels, a wide one a wide figure with wide panels."""
    data = jaxpd.read(request.getfixturevalue(name))
    tall = name == "kw_like"
    fig = plot.summary_figure(data)
    _drawn(fig)
    damage, path, speed = _main_axes(fig)
    for ax in (damage, path):
        box, cell = ax.get_position(), ax.get_position(original=True)
        assert box.width * box.height > 0.85 * cell.width * cell.height  # the plate fills its cell
        assert box.height > (0.75 if tall else 0.6)
    assert sum(ax.get_position().width for ax in (damage, path, speed)) > 0.65  # little empty canvas across
    width, height = fig.get_size_inches()
    assert (height > 5.5) if tall else (height < 4.0)
    fig = plot.damage_map(data)
    _drawn(fig)
    width, height = fig.get_size_inches()
    assert (height > width) if tall else (width > 2 * height)
    box = fig.axes[0].get_position()
    assert box.height > 0.6 and box.width > 0.55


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
    assert _speed_lines(fig.axes[0]) == {"$c_R$ = 3036 m/s": 3036.0}


def test_summary_figure(run_file, tmp_path):
    fig = plot.summary_figure(run_file, out=tmp_path / "summary.png")
    _png(tmp_path / "summary.png")
    assert [ax.get_xlabel() for ax in _main_axes(fig)] == ["x (mm)", "x (mm)", "t (µs)"]
    assert [ax.get_title() for ax in _main_axes(fig)] == ["damage, t = 4.0 µs", "crack path", "crack speed"]
    assert fig.get_suptitle() == plot.caption(run_file)
    c_r = jaxpd.rayleigh_speed(jaxpd.duran50())  # the branching plate's own reference, no glass speeds
    assert list(_speed_lines(_main_axes(fig)[2]).values()) == [pytest.approx(c_r)]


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
    # the real specimen: zone labels apart, the case's own references only
    assert _text_overlaps(fig) == []
    summary = plot.summary_figure(data)
    assert _text_overlaps(summary) == []
    assert sorted(_zone_labels(_main_axes(summary)[0])) == sorted(plot.ZONES)
    c_r = jaxpd.rayleigh_speed(jaxpd.maraging_steel())
    assert list(_speed_lines(_main_axes(summary)[2]).values()) == [pytest.approx(c_r)]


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
    assert float(lines["paper: branching ≈ 71 mm"].get_ydata()[0]) == 71.0  # the runs' references
    assert float(lines["paper: branch tips at 46 µs ≈ 94 mm"].get_ydata()[0]) == 94.0
    assert fig.get_suptitle() == (f"branching · pd · float32 · jaxpd {jaxpd.__version__} · "
                                  "per run: δ = 4, 2 mm · Δx = 1, 0.5 mm")
    speeds = {ln.get_label(): ln for ln in ax_v.lines}
    assert list(speeds) == ["δ = 4 mm", "δ = 2 mm"]
    for h, ln in zip(histories, speeds.values()):
        np.testing.assert_allclose(ln.get_xdata(), h.times * 1e6)
        np.testing.assert_allclose(ln.get_ydata(), h.speeds)
    fig = plot.convergence(datas, labels=["coarse", "fine"])
    assert [ln.get_label() for ln in fig.axes[1].lines] == ["coarse", "fine"]
    with pytest.raises(ValueError, match="labels"):
        plot.convergence(datas, labels=["one"])


def test_convergence_references(branching_like, coupled_file, tmp_path):
    """Published positions come from the runs' references: drawn once for runs that share them, none without."""
    fine = _branching_like(tmp_path / "fine.h5", horizon=4e-3, dx=1e-3)
    fig = plot.convergence([branching_like, fine])
    ax_x = _main_axes(fig)[0]
    refs = {ln.get_label(): float(ln.get_ydata()[0]) for ln in ax_x.lines if ln.get_linestyle() == "--"}
    assert refs == {"paper: branching ≈ 71 mm": 71.0, "paper: branch tips at 46 µs ≈ 94 mm": 94.0}
    assert _caption_text(fig.get_suptitle()) == plot.caption([branching_like, fine])
    away = _branching_like(tmp_path / "away.h5", paper=False)
    fig = plot.convergence([away, fine])
    assert [ln.get_label() for ln in _main_axes(fig)[0].lines if ln.get_linestyle() == "--"] == [
        "paper: branching ≈ 71 mm", "paper: branch tips at 46 µs ≈ 94 mm"]  # from the run at the paper's set-up
    fig = plot.convergence([away])
    assert [ln.get_label() for ln in _main_axes(fig)[0].lines] == ["branch x", "final tip x (mean)"]
    axes = Figure().subplots(1, 2)
    plot.convergence([branching_like, fine], ax=axes)
    assert axes[0].get_title().split("\n")[0] == "convergence in δ" and "per run: δ = 8, 4 mm" in axes[0].get_title()
    with pytest.raises(ValueError, match="horizon"):
        plot.convergence([coupled_file])


def test_run_without_pre_crack_shows_its_hole_and_cracked_nodes(tmp_path):
    """A hole (region "outside") is left blank; with no tracked crack the path panel shows the cracked
    nodes and the speed panel says there is no speed, instead of empty axes."""
    lattice = Lattice(nx=20, ny=20, dx=1e-3, thickness=1e-3)
    x, y = lattice.coordinates()
    hole = np.hypot(x - 10e-3, y - 10e-3) < 4e-3
    region = np.where(hole, REGIONS["outside"], REGIONS["pd"])
    writer = DumpWriter(tmp_path / "h.h5", lattice, case="holes", config={}, region=region)
    for k in range(3):
        writer.append(k * 1e-6, k, 0, ((np.abs(y - 10e-3) < 1e-3) & ~hole & (np.abs(x - 10e-3) < (4 + k) * 1e-3)) * 0.6)
    writer.finish({})
    fig = plot.summary_figure(tmp_path / "h.h5")
    ax_path = next(a for a in fig.axes if a.get_title().startswith("crack path"))
    (mesh,) = _artists(fig, QuadMesh)
    assert np.ma.getmaskarray(mesh.get_array()).reshape(20, 20)[hole].all()
    assert "no tracked pre-crack" in ax_path.get_title()
    cracked = [c for c in ax_path.collections if isinstance(c, PathCollection)]
    assert len(cracked) == 1 and len(cracked[0].get_offsets()) == int(((np.abs(y - 10e-3) < 1e-3) & ~hole
                                                                       & (np.abs(x - 10e-3) < 6e-3)).sum())
    assert any("no crack speed" in t.get_text() for a in fig.axes for t in a.texts)
