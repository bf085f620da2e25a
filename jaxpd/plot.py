"""Figures of a run: damage map, crack path, crack speed (matplotlib, imported on first use).

Each function takes a :class:`~jaxpd.io.RunData` or the path of a jaxpd HDF5 file, draws into
``ax`` (or a new figure), saves the figure to ``out`` if given (format from the suffix, PNG by
default; an existing image only with ``overwrite=True``, the run's own file never: ValueError) and returns the
:class:`matplotlib.figure.Figure`. Lengths are drawn in mm, times in µs.

- **Layout**: a new figure is sized for the plate's aspect ratio (length × height), so a tall
  specimen gets tall, narrow plate panels and a wide one wide panels.
- **Caption**: every figure states what it shows (:func:`caption`: case, model, δ, Δx, dtype,
  jaxpd version): as the figure's suptitle when jaxpd makes the figure; drawn into a given
  ``ax``, as the last line(s) of that axes' title.
- **References**: a figure draws only the run's own references, ``config["references"]``
  (:mod:`jaxpd.cases.references`: the Rayleigh speed of the case's material, and published
  numbers at the paper's configuration). A run set up by hand has none and gets none.
"""

from __future__ import annotations

import itertools
from typing import TYPE_CHECKING

import numpy as np

from jaxpd.checks import require
from jaxpd.io.hdf5 import RunData, read
from jaxpd.io.output import check_output
from jaxpd.model import REGIONS
from jaxpd.observe import TIP_THRESHOLD, CrackHistory, crack_history

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

#: Zones of a coupled model that :func:`damage_map` outlines: label -> region ids (:data:`REGIONS`).
ZONES = {
    "Ω1 (PD)": (REGIONS["pd"],),
    "Ω2 (coupling)": (REGIONS["coupling_pd"], REGIONS["coupling_xfe"]),
    "Ω3 (XFE)": (REGIONS["xfe"],),
}
_MM, _US = 1e3, 1e6
#: Area (in²) of a drawn plate, and the bounds (in) of each of its sides.
_PLATE_AREA, _PLATE_SIDE = 12.0, (1.5, 7.0)
#: Height (in) of a figure's caption line; room (in) around a plate panel: width (tick and axis
#: labels, colour bar), height (tick and axis labels, title, caption).
_CAPTION_IN = 0.25
_PLATE_MARGIN = (1.5, 0.8 + _CAPTION_IN)
_CAPTION_PT, _AX_CAPTION_PT, _ZONE_PT = 9.0, 10.0, 8.0
#: Heights (fractions of a zone's height) tried for its label, in order of preference.
_LABEL_HEIGHTS = (0.85, 0.15, 0.5, 0.7, 0.3)
#: A zone narrower than this fraction of the plate is labelled beside it, with an arrow.
_NARROW_ZONE = 0.2
_REFERENCE_COLORS = ("tab:green", "tab:purple", "tab:gray", "tab:brown", "tab:olive")


def _read(data) -> RunData:
    return data if isinstance(data, RunData) else read(data)


def _load(data) -> RunData:
    data = _read(data)
    require(len(data.times) > 0, f"file {data.path} has no dumps to plot")
    return data


def _references(data: RunData) -> dict:
    """The run's own references (:mod:`jaxpd.cases.references`); empty for a run without any."""
    return data.config.get("references") or {}


# --- caption ------------------------------------------------------------------------------


def _facts(data: RunData) -> dict[str, tuple[str, str, str]]:
    """What the file records of a run: name -> (prefix, value, suffix) of its caption entry."""
    cfg = data.config
    facts = {}
    if data.case:
        facts["case"] = ("", str(data.case), "")
    if cfg.get("model"):
        facts["model"] = ("", str(cfg["model"]), "")
    if cfg.get("horizon_m") is not None:
        facts["δ"] = ("δ = ", f"{float(cfg['horizon_m']) * _MM:.4g}", " mm")
    facts["Δx"] = ("Δx = ", f"{data.lattice.dx * _MM:.4g}", " mm")
    dtype = cfg.get("dtype") or data.summary.get("dtype")
    if dtype:
        facts["dtype"] = ("", str(dtype), "")
    if data.version:
        facts["version"] = ("jaxpd ", str(data.version), "")
    return facts


def _caption_parts(datas: list[RunData]) -> list[str]:
    """The entries of :func:`caption`: those the runs share, then the varying ones ("per run: ...")."""
    facts = [_facts(d) for d in datas]
    names = [n for n in ("case", "model", "δ", "Δx", "dtype", "version") if any(n in f for f in facts)]
    shared, varying = [], []
    for name in names:
        entries = [f.get(name) for f in facts]
        prefix, _, suffix = next(e for e in entries if e is not None)
        values = [e[1] if e is not None else "?" for e in entries]
        if len(set(values)) == 1:
            shared.append(f"{prefix}{values[0]}{suffix}")
        else:
            varying.append(f"{prefix or name + ': '}{', '.join(values)}{suffix}")
    if varying:
        varying[0] = "per run: " + varying[0]
    return shared + varying


def caption(data) -> str:
    """What a figure of ``data`` shows, as far as its file records it, e.g.
    ``"kalthoff_winkler · coupled · δ = 2 mm · Δx = 0.5 mm · float32 · jaxpd 0.1.0"``: case, model,
    horizon δ, lattice spacing Δx, dtype and the jaxpd version that wrote the file (a run set up
    by hand may lack the case name, model or δ; Δx is always known).

    ``data``: a RunData or HDF5 path, or a list of them: then what the runs share, followed by
    ``"per run: "`` and what varies, in the order of the runs (``"?"`` where a run lacks it).
    """
    datas = [_read(d) for d in data] if isinstance(data, (list, tuple)) else [_read(data)]
    require(len(datas) > 0, "caption needs at least one run")
    return " · ".join(_caption_parts(datas))


def _wrap(parts: list[str], width_in: float, size_pt: float) -> str:
    """``parts`` joined by " · " into lines that fit ``width_in`` (in) at ``size_pt``."""
    chars = max(20, int(width_in * 72 / (0.6 * size_pt)))  # DejaVu Sans: about 0.6 em per character
    lines = [parts[0]]
    for part in parts[1:]:
        if len(lines[-1]) + 3 + len(part) <= chars:
            lines[-1] += " · " + part
        else:
            lines.append(part)
    return "\n".join(lines)


def _figure(size: tuple[float, float]) -> Figure:
    from matplotlib.figure import Figure

    return Figure(figsize=size, layout="constrained")


def _captioned(fig: Figure, ax: Axes, created: bool, datas: list[RunData]) -> None:
    """The caption of ``datas``: ``fig``'s suptitle if jaxpd made ``fig``, else the last line(s) of ``ax``'s title."""
    parts = _caption_parts(datas)
    if created:
        text = _wrap(parts, fig.bbox.width / fig.dpi, _CAPTION_PT)
        fig.set_figheight(fig.get_figheight() + text.count("\n") * 1.2 * _CAPTION_PT / 72)
        fig.suptitle(text, fontsize=_CAPTION_PT)
    else:
        text = _wrap(parts, ax.bbox.width / fig.dpi, _AX_CAPTION_PT)
        ax.set_title(f"{ax.get_title()}\n{text}" if ax.get_title() else text, fontsize=_AX_CAPTION_PT)


# --- layout -------------------------------------------------------------------------------


def _plate_box(data: RunData) -> tuple[float, float]:
    """Width and height (in) of a drawn plate: area :data:`_PLATE_AREA`, the plate's aspect ratio."""
    aspect = data.lattice.length / data.lattice.height
    sides = np.clip([np.sqrt(_PLATE_AREA * aspect), np.sqrt(_PLATE_AREA / aspect)], *_PLATE_SIDE)
    return float(sides[0]), float(sides[1])


def _plate_axes(data: RunData, ax: Axes | None) -> tuple[Figure, Axes, bool]:
    """``ax`` and its figure, or a new figure sized for the plate; and whether it is new."""
    if ax is not None:
        return ax.figure, ax, False
    w, h = _plate_box(data)
    fig = _figure((w + _PLATE_MARGIN[0], h + _PLATE_MARGIN[1]))
    return fig, fig.add_subplot(), True


def _save(fig: Figure, out, overwrite: bool, *datas: RunData) -> Figure:
    """Save ``fig`` to ``out`` (if given), which must not be the file of any of ``datas``, nor an
    existing file unless ``overwrite``."""
    if out is None:
        return fig
    check_output(out, overwrite=overwrite, inputs=[d.path for d in datas], what="image file")
    try:
        fig.savefig(out, dpi=150)
    except OSError as err:
        raise ValueError(f"image file {out!s} cannot be written ({err.strerror or err})") from None
    return fig


def _colorbar(ax: Axes, mappable, label: str) -> None:
    """A colour bar as tall as the (equal-aspect) axes box, on its right."""
    ax.figure.colorbar(mappable, cax=ax.inset_axes((1.03, 0.0, 0.035, 1.0)), label=label)


def _histories(data: RunData) -> list[CrackHistory]:
    return [crack_history(data.times, data.damage, data.lattice, c) for c in data.cracks]


# --- plate panels -------------------------------------------------------------------------


def _plate(ax: Axes, data: RunData, crack_color: str) -> None:
    """Pre-cracks as lines (whole polylines), mm axes with equal aspect."""
    for k, line in enumerate(data.crack_lines):
        ax.plot(line[:, 0] * _MM, line[:, 1] * _MM, color=crack_color, lw=2, label="pre-crack" if k == 0 else None)
    ax.set(aspect="equal", xlabel="x (mm)", ylabel="y (mm)")


def _notch_lines(data: RunData) -> np.ndarray:
    """Points (m) along the line through each pre-crack, across the plate: where a crack may run on."""
    la = data.lattice
    t = np.linspace(-1.0, 1.0, 400)[:, None] * np.hypot(la.length, la.height)
    lines = []
    for c in data.cracks:
        start, end = np.asarray(c.start, float), np.asarray(c.end, float)
        if np.any(end != start):
            lines.append(start + t * (end - start) / np.hypot(*(end - start)))
    return np.concatenate(lines) if lines else np.zeros((0, 2))


def _label_spot(data: RunData, damage: np.ndarray, cx: float, heights: tuple[float, float], width: float,
                narrow: bool, placed: list) -> tuple[float, int, tuple]:
    """Height (m), side (+1 right, −1 left, 0 centred) and footprint ``(x0, x1, y0, y1)`` (m) of the
    label of a zone centred at ``cx`` (m), ``heights`` (its lowest and highest node, m) and ``width``
    (m): of the candidates (:data:`_LABEL_HEIGHTS`, in order; beside a ``narrow`` zone, right or
    left), the first whose footprint, a band of ± 10 % of the plate height, lies on the plate and
    meets none of the ``placed`` footprints, then crosses no pre-crack line, then covers the least
    damage."""
    la = data.lattice
    x, y = la.coordinates()
    notch = _notch_lines(data)
    best = None
    for rank, (f, side) in enumerate(itertools.product(_LABEL_HEIGHTS, (1, -1) if narrow else (0,))):
        cy = heights[0] + f * (heights[1] - heights[0])
        reach = 0.35 * la.length  # the label beside a narrow zone, and its arrow
        x0, x1 = (cx - width / 4, cx + width / 4) if not narrow else (cx, cx + reach) if side > 0 else (cx - reach, cx)
        box = (x0, x1, cy - 0.1 * la.height, cy + 0.1 * la.height)
        off = x0 < la.origin[0] or x1 > la.origin[0] + la.length
        meets = any(b[0] < box[1] and box[0] < b[1] and b[2] < box[3] and box[2] < b[3] for b in placed)
        crossed = ((notch[:, 0] >= x0) & (notch[:, 0] <= x1) & (notch[:, 1] >= box[2]) & (notch[:, 1] <= box[3])).any()
        under = (x >= x0) & (x <= x1) & (y >= box[2]) & (y <= box[3])
        score = 10 * (off or meets) + 2 * crossed + (damage[under].max() if under.any() else 0.0) + 1e-3 * rank
        if best is None or score < best[0]:
            best = (score, cy, side, box)
    return best[1:]


def _zones(ax: Axes, data: RunData, damage: np.ndarray, region: np.ndarray) -> None:
    """Lines between the zones Ω1, Ω2, Ω3 and their labels, if there is more than one.

    The labels are placed apart, clear of the pre-crack lines and of ``damage`` (the drawn dump)
    where they can be (:func:`_label_spot`): a zone inside, centred; one narrower than
    :data:`_NARROW_ZONE` of the plate (the coupling strip Ω2) beside it, with an arrow. ``region``:
    the drawn dump's region ids ``(ny, nx)``.
    """
    zone = np.zeros(region.shape)
    for z, ids in enumerate(ZONES.values(), 1):
        zone[np.isin(region, ids)] = z
    present = np.unique(zone[zone > 0])
    if len(present) < 2:
        return
    la = data.lattice
    x, y = la.coordinates()
    ax.contour(x * _MM, y * _MM, zone, levels=(present[1:] + present[:-1]) / 2, colors="w", linewidths=1)
    style = dict(color="w", fontsize=_ZONE_PT, va="center", bbox=dict(facecolor="k", alpha=0.5, lw=0))
    zones = [(label, zone == z, np.ptp(x[zone == z]) + la.dx) for z, label in enumerate(ZONES, 1) if (zone == z).any()]
    placed = []
    for label, inside, width in sorted(zones, key=lambda z: z[2] < _NARROW_ZONE * la.length):  # narrow ones last
        narrow = width < _NARROW_ZONE * la.length
        cx = x[inside].mean()
        cy, side, box = _label_spot(data, damage, cx, (y[inside].min(), y[inside].max()), width, narrow, placed)
        placed.append(box)
        if narrow:
            ax.annotate(label, (cx * _MM, cy * _MM), xytext=(16 * side, 0), textcoords="offset points",
                        ha="left" if side > 0 else "right", arrowprops=dict(arrowstyle="->", color="w", lw=1), **style)
        else:  # the node of the zone nearest the spot, for a zone that is not a rectangle
            i = np.unravel_index(np.argmin(np.where(inside, np.hypot(x - cx, y - cy), np.inf)), x.shape)
            ax.text(x[i] * _MM, y[i] * _MM, label, ha="center", **style)


def _draw_damage(ax: Axes, data: RunData, dump: int) -> None:
    la = data.lattice
    xe = (la.origin[0] + np.arange(la.nx + 1) * la.dx) * _MM
    ye = (la.origin[1] + np.arange(la.ny + 1) * la.dx) * _MM
    region = data.region_at(dump)  # an adaptive run's moves: the zones of the dump drawn
    field = np.ma.masked_where(region == REGIONS["outside"], data.damage[dump])  # holes left blank
    mesh = ax.pcolormesh(xe, ye, field, vmin=0, vmax=1, cmap="inferno", shading="flat")
    _colorbar(ax, mesh, "damage φ")
    _zones(ax, data, data.damage[dump], region)
    _plate(ax, data, "c")
    ax.set_title(f"damage, t = {data.times[dump] * _US:.1f} µs")


def damage_map(data, dump: int = -1, ax: Axes | None = None, out=None, *, overwrite: bool = False) -> Figure:
    """Damage φ (0..1) of dump ``dump`` on the plate (mm), pre-cracks and zone outlines.

    The field is a pcolormesh with one cell per node, ``(ny, nx)``, blank outside the body (a
    hole); the zones Ω1 (PD), Ω2 (coupling) and Ω3 (XFE) of a coupled model are outlined and labelled.
    """
    data = _load(data)
    n = len(data.times)
    require(isinstance(dump, (int, np.integer)) and -n <= dump < n,
            f"dump must be an integer in [{-n}, {n - 1}] (the file {data.path} has {n} dumps), got {dump!r}")
    fig, ax, created = _plate_axes(data, ax)
    _draw_damage(ax, data, dump)
    _captioned(fig, ax, created, [data])
    return _save(fig, out, overwrite, data)


def _away_sign(data: RunData, k: int) -> float:
    """+1 if notch ``k`` lies above the mean height of the notch tips (its crack runs towards +y), else −1."""
    tips_y = [c.end[1] for c in data.cracks]
    return 1.0 if data.cracks[k].end[1] >= np.mean(tips_y) else -1.0


def _reference_directions(ax: Axes, data: RunData, refs: dict, reach: float) -> None:
    """From each notch tip, the published crack angles of ``refs`` (``crack_angle_deg``, degrees to the
    notch line) as dashed lines of length ``reach`` (m), away from the other notches (Kalthoff–Winkler,
    paper §6.2)."""
    for (entry, ls), (k, crack) in itertools.product(
            zip(refs.get("crack_angle_deg", []), itertools.cycle(("--", "-.", ":"))),
            enumerate(data.cracks)):
        a = np.radians(float(entry["value"]))
        seed = np.asarray(crack.end, float)
        end = seed + reach * np.array([np.cos(a), _away_sign(data, k) * np.sin(a)])
        ax.plot(np.array([seed[0], end[0]]) * _MM, np.array([seed[1], end[1]]) * _MM, color="tab:gray", ls=ls,
                lw=1.2, label=f"{entry['label']} ≈ {float(entry['value']):.0f}°" if k == 0 else None)


def _draw_path(ax: Axes, data: RunData, histories: list[CrackHistory], title: str = "crack path") -> None:
    from matplotlib.patches import Rectangle

    la = data.lattice
    ax.add_patch(Rectangle((la.origin[0] * _MM, la.origin[1] * _MM), la.length * _MM, la.height * _MM,
                           fill=False, color="k", lw=1))
    _plate(ax, data, "k")
    if not histories:  # nothing tracked (no pre-crack): the cracked nodes, by when they cracked
        cracked = data.damage >= TIP_THRESHOLD
        first = np.where(cracked.any(axis=0), np.argmax(cracked, axis=0), -1)
        x, y = la.coordinates()
        ax.scatter(x[first >= 0] * _MM, y[first >= 0] * _MM, c=data.times[first[first >= 0]] * _US, s=6, marker="s",
                   vmin=data.times[0] * _US, vmax=data.times[-1] * _US, cmap="viridis", label="cracked nodes (φ ≥ "
                   f"{TIP_THRESHOLD:g})")
        title = f"{title}: cracked nodes (no tracked pre-crack)"
        if (first >= 0).any():
            _colorbar(ax, ax.collections[-1], "t cracked (µs)")
    for k, h in enumerate(histories):
        tips = np.concatenate(h.tips)
        times = np.concatenate([np.full(len(p), t) for t, p in zip(h.times, h.tips)])
        dots = ax.scatter(tips[:, 0] * _MM, tips[:, 1] * _MM, c=times * _US, marker="osd^v<>"[k % 7], s=14,
                          vmin=data.times[0] * _US, vmax=data.times[-1] * _US, cmap="viridis",
                          label="tips" if len(histories) == 1 else f"tips, crack {k + 1}")
        if k == 0:
            _colorbar(ax, dots, "t (µs)")
    pad = 0.02 * max(la.length, la.height) * _MM
    ax.set(xlim=(la.origin[0] * _MM - pad, (la.origin[0] + la.length) * _MM + pad),
           ylim=(la.origin[1] * _MM - pad, (la.origin[1] + la.height) * _MM + pad), title=title)


def crack_path(data, ax: Axes | None = None, out=None, *, overwrite: bool = False) -> Figure:
    """Crack tip positions (mm) of every dump, coloured by time (µs), over the plate outline.

    Tips from :func:`jaxpd.observe.crack_history`, one marker shape per pre-crack.
    """
    data = _load(data)
    fig, ax, created = _plate_axes(data, ax)
    histories = _histories(data)
    _draw_path(ax, data, histories)
    if histories:
        ax.legend(fontsize=7, loc="best")
    _captioned(fig, ax, created, [data])
    return _save(fig, out, overwrite, data)


def _draw_speed(ax: Axes, histories: list[CrackHistory], refs: dict, rayleigh: float | None) -> None:
    for k, h in enumerate(histories):
        ax.plot(h.times * _US, h.speeds, "o-", ms=3, label="jaxpd" if len(histories) == 1 else f"jaxpd, crack {k + 1}")
    for entry, color in zip(refs.get("crack_speed_m_s", []), itertools.cycle(_REFERENCE_COLORS)):
        v = float(entry["value"])
        ax.axhline(v, color=color, ls="--", lw=1, label=f"{entry['label']}: {v:.0f} m/s")
    rayleigh = refs.get("rayleigh_speed_m_s") if rayleigh is None else rayleigh
    if rayleigh is not None:
        ax.axhline(rayleigh, color="tab:red", ls=":", lw=1.2, label=f"$c_R$ = {rayleigh:.0f} m/s")
    ax.set(xlabel="t (µs)", ylabel="crack speed (m/s)", title="crack speed")
    ax.set_ylim(bottom=0)
    if not histories:
        ax.text(0.5, 0.5, "no tracked pre-crack: no crack speed", transform=ax.transAxes, ha="center", va="center",
                fontsize=9, color="0.3")
    if ax.lines:
        ax.legend(fontsize=7, loc="best")


def crack_speed(data, ax: Axes | None = None, rayleigh: float | None = None, references: bool = True,
                out=None, *, overwrite: bool = False) -> Figure:
    """Crack speed (m/s, paper Eq. 40, the fastest branch) against time (µs).

    ``references``: draw the run's own references (dashed: its published ``crack_speed_m_s``;
    dotted: its material's Rayleigh speed c_R); ``rayleigh``: a c_R (m/s) to draw instead of the
    run's, drawn also with ``references=False``.
    """
    data = _load(data)
    created = ax is None
    if created:
        ax = _figure((6.4, 3.4 + _CAPTION_IN)).add_subplot()
    fig = ax.figure
    _draw_speed(ax, _histories(data), _references(data) if references else {}, rayleigh)
    _captioned(fig, ax, created, [data])
    return _save(fig, out, overwrite, data)


def summary_figure(data, out=None, rayleigh: float | None = None, references: bool = True, *,
                   overwrite: bool = False) -> Figure:
    """Damage map of the last dump, crack path and crack speed side by side (1 × 3 panels).

    The plate panels are as wide as the plate's aspect ratio makes them at the figure's height;
    ``rayleigh`` and ``references`` as in :func:`crack_speed` (``references`` also draws the run's
    published crack angles on the path panel, as :func:`kalthoff_winkler_paths` does).
    """
    from jaxpd.run.summary import ANGLE_LENGTH

    data = _load(data)
    w, h = _plate_box(data)
    speed_w = max(3.5, 0.9 * h)
    fig = _figure((2 * (w + _PLATE_MARGIN[0]) + speed_w + 0.95, h + _PLATE_MARGIN[1]))
    grid = fig.add_gridspec(1, 3, width_ratios=(w, w, speed_w))
    ax_damage, ax_path, ax_speed = (fig.add_subplot(grid[0, k]) for k in range(3))
    histories = _histories(data)
    refs = _references(data) if references else {}
    _draw_damage(ax_damage, data, -1)
    _draw_path(ax_path, data, histories)
    _reference_directions(ax_path, data, refs, 2 * ANGLE_LENGTH)
    if histories:
        ax_path.legend(fontsize=7, loc="best")
    _draw_speed(ax_speed, histories, refs, rayleigh)
    _captioned(fig, ax_damage, True, [data])
    return _save(fig, out, overwrite, data)


# --- Kalthoff–Winkler and convergence -----------------------------------------------------


def _crack_angles(data: RunData, histories: list[CrackHistory], angle_length: float) -> list[float]:
    """Per crack, the angle (degrees) of its first ``angle_length`` of growth: the summary's value when
    it was measured over the same length, else from the history; NaN before growth."""
    from jaxpd.run.summary import ANGLE_LENGTH

    stored = data.summary.get("crack_angle_deg")
    if isinstance(stored, list) and len(stored) == len(histories) and np.isclose(angle_length, ANGLE_LENGTH):
        return [float("nan") if a is None else float(a) for a in stored]
    return [h.angle_deg(angle_length) for h in histories]


def kalthoff_winkler_paths(data, ax: Axes | None = None, out=None, angle_length: float = 20e-3, *,
                           overwrite: bool = False) -> Figure:
    """Both crack paths of a Kalthoff–Winkler run over the specimen with its notches (mm).

    Tips of every dump (:func:`jaxpd.observe.crack_history`, coloured by time); from each notch tip
    the measured direction of the first ``angle_length`` (m) of growth (solid, labelled with its
    angle to the notch line: the summary's ``crack_angle_deg`` if it was measured over the same
    length, else :meth:`~jaxpd.observe.CrackHistory.angle_deg`) and, if the run has them, its
    published angles (``references["crack_angle_deg"]``, the experiment's ≈ 70°, paper §6.2) away
    from the impacted strip (dashed).
    """
    data = _load(data)
    fig, ax, created = _plate_axes(data, ax)
    histories = _histories(data)
    _draw_path(ax, data, histories, title="crack paths")
    _reference_directions(ax, data, _references(data), 2 * angle_length)
    for k, (crack, h, angle) in enumerate(zip(data.cracks, histories, _crack_angles(data, histories, angle_length))):
        seed = np.asarray(crack.end, float)
        if not np.isfinite(angle):
            ax.annotate(f"crack {k + 1}: no growth", seed * _MM, xytext=(6, 0), textcoords="offset points",
                        fontsize=8, va="center")
            continue
        grown = h.tips[-1][0] - seed
        side = np.sign(grown[1]) if abs(grown[1]) > 0 else _away_sign(data, k)
        a = np.radians(angle)
        end = seed + angle_length * np.array([np.cos(a), side * np.sin(a)])
        ax.plot(np.array([seed[0], end[0]]) * _MM, np.array([seed[1], end[1]]) * _MM, color="tab:red", lw=1.5,
                label=f"measured, first {angle_length * _MM:.0f} mm" if k == 0 else None)
        ax.annotate(f"crack {k + 1}: {angle:.1f}°", end * _MM, xytext=(8, -10 * side), textcoords="offset points",
                    fontsize=8, color="tab:red", va="center", bbox=dict(facecolor="w", alpha=0.7, lw=0))
    ax.legend(fontsize=7, loc="best")
    _captioned(fig, ax, created, [data])
    return _save(fig, out, overwrite, data)


def _published(datas: list[RunData], quantity: str) -> list[tuple[str, float]]:
    """The distinct ``(label, value)`` references ``quantity`` of the runs, in order."""
    return list(dict.fromkeys((e["label"], float(e["value"])) for d in datas
                              for e in _references(d).get(quantity, [])))


def convergence(datas, labels=None, ax=None, out=None, *, overwrite: bool = False) -> Figure:
    """δ-convergence of the branching plate from several runs (RunData or HDF5 paths), e.g. cases 1–3.

    Left panel: branch x and the mean x of the final tips (mm) against the horizon δ (mm, from each
    run's ``config["horizon_m"]``), with the runs' published positions (``references``:
    ``branch_x_m``, ``tip_x_m``, e.g. the paper's ≈ 71 and ≈ 94 mm, §6.1.1) as dashed lines;
    right panel: crack speed (m/s, Eq. 40) against time (µs) for each run. ``labels``: one per
    run (default "δ = … mm"); ``ax``: a pair of Axes (positions, speeds) to draw into, the
    caption then in the title of the first.
    """
    datas = [_load(d) for d in datas]
    require(len(datas) > 0, "convergence needs at least one run")
    for d in datas:
        require(d.config.get("horizon_m") is not None and d.cracks,
                f"convergence needs runs with a horizon and a pre-crack; {d.path} records "
                f"{'no horizon (config horizon_m)' if d.config.get('horizon_m') is None else 'no pre-crack'}")
    horizons = np.array([float(d.config["horizon_m"]) for d in datas])
    labels = [f"δ = {h * _MM:g} mm" for h in horizons] if labels is None else list(labels)
    require(len(labels) == len(datas), f"labels must have one entry per run ({len(datas)}), got {len(labels)}")
    if ax is None:
        fig, created = _figure((11, 3.8 + _CAPTION_IN)), True
        ax_x, ax_v = fig.subplots(1, 2)
    else:
        (ax_x, ax_v), created = ax, False
        fig = ax_x.figure
    histories = [crack_history(d.times, d.damage, d.lattice, d.cracks[0]) for d in datas]
    branch_x = np.array([np.nan if h.branch_point is None else h.branch_point[0] for h in histories])
    tip_x = np.array([h.tips[-1][:, 0].mean() for h in histories])
    order = np.argsort(horizons)
    ax_x.plot(horizons[order] * _MM, branch_x[order] * _MM, "o-", color="tab:blue", label="branch x")
    ax_x.plot(horizons[order] * _MM, tip_x[order] * _MM, "s-", color="tab:orange", label="final tip x (mean)")
    for h, hist in zip(horizons, histories):
        ax_x.scatter(np.full(len(hist.tips[-1]), h) * _MM, hist.tips[-1][:, 0] * _MM, color="tab:orange", s=10,
                     alpha=0.5)
    for quantity, color in (("branch_x_m", "tab:blue"), ("tip_x_m", "tab:orange")):
        for (label, value), ls in zip(_published(datas, quantity), itertools.cycle(("--", "-.", ":"))):
            ax_x.axhline(value * _MM, color=color, ls=ls, lw=1, label=f"{label} ≈ {value * _MM:.0f} mm")
    ax_x.set(xlabel="horizon δ (mm)", ylabel="x (mm)", title="convergence in δ")
    ax_x.set_xlim(0, horizons.max() * _MM * 1.15)
    ax_x.legend(fontsize=7, loc="best")
    for h, label in zip(histories, labels):
        ax_v.plot(h.times * _US, h.speeds, "o-", ms=3, label=label)
    ax_v.set(xlabel="t (µs)", ylabel="crack speed (m/s)", title="crack speed")
    ax_v.set_ylim(bottom=0)
    ax_v.legend(fontsize=7, loc="best")
    _captioned(fig, ax_x, created, datas)
    return _save(fig, out, overwrite, *datas)
