"""Figures of a run: damage map, crack path, crack speed (matplotlib, imported on first use).

Each function takes a :class:`~jaxpd.io.RunData` or the path of a jaxpd HDF5 file, draws into
``ax`` (or a new figure), saves the figure to ``out`` if given (format from the suffix, PNG by
default; an existing image is replaced, the run's own file never: ValueError) and returns the
:class:`matplotlib.figure.Figure`. Lengths are drawn in mm, times in µs.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from jaxpd.checks import require
from jaxpd.io.hdf5 import RunData, read
from jaxpd.io.output import check_output
from jaxpd.model import REGIONS
from jaxpd.observe import CrackHistory, crack_history

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

#: Reference crack speeds (m/s) that :func:`crack_speed` draws.
REFERENCE_SPEEDS = {
    "paper (coupled)": 1736.0,
    "Ha & Bobaru PD": 1681.0,
    "experiment (Bowden et al. 1967)": 1580.0,
}
#: Zones of a coupled model that :func:`damage_map` outlines: label -> region ids (:data:`REGIONS`).
ZONES = {
    "Ω1 (PD)": (REGIONS["pd"],),
    "Ω2 (coupling)": (REGIONS["coupling_pd"], REGIONS["coupling_xfe"]),
    "Ω3 (XFE)": (REGIONS["xfe"],),
}
_MM, _US = 1e3, 1e6


def _load(data) -> RunData:
    data = data if isinstance(data, RunData) else read(data)
    require(len(data.times) > 0, f"file {data.path} has no dumps to plot")
    return data


def _axes(ax: Axes | None) -> tuple[Figure, Axes]:
    if ax is not None:
        return ax.figure, ax
    from matplotlib.figure import Figure

    fig = Figure(figsize=(6.4, 3.4), layout="constrained")
    return fig, fig.add_subplot()


def _save(fig: Figure, out, *datas: RunData) -> Figure:
    """Save ``fig`` to ``out`` (if given), which must not be the file of any of ``datas``."""
    if out is None:
        return fig
    check_output(out, overwrite=True, inputs=[d.path for d in datas], what="image file")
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


def _plate(ax: Axes, data: RunData, crack_color: str) -> None:
    """Pre-cracks as lines, mm axes with equal aspect."""
    for k, c in enumerate(data.cracks):
        ax.plot(np.array([c.start[0], c.end[0]]) * _MM, np.array([c.start[1], c.end[1]]) * _MM, color=crack_color,
                lw=2, label="pre-crack" if k == 0 else None)
    ax.set(aspect="equal", xlabel="x (mm)", ylabel="y (mm)")


def _zones(ax: Axes, data: RunData) -> None:
    """Lines between the zones Ω1, Ω2, Ω3 and their labels, if there is more than one."""
    zone = np.zeros(data.region.shape)
    for z, ids in enumerate(ZONES.values(), 1):
        zone[np.isin(data.region, ids)] = z
    present = np.unique(zone[zone > 0])
    if len(present) < 2:
        return
    x, y = data.lattice.coordinates()
    ax.contour(x * _MM, y * _MM, zone, levels=(present[1:] + present[:-1]) / 2, colors="w", linewidths=1)
    for z, label in enumerate(ZONES, 1):
        inside = zone == z
        if inside.any():
            top = y[inside].min() + 0.85 * np.ptp(y[inside])  # label near the top, clear of the crack
            gap = np.where(inside, np.hypot(x - x[inside].mean(), y - top), np.inf)
            i = np.unravel_index(np.argmin(gap), gap.shape)
            ax.text(x[i] * _MM, y[i] * _MM, label, color="w", ha="center", va="center", fontsize=8,
                    bbox=dict(facecolor="k", alpha=0.5, lw=0))


def damage_map(data, dump: int = -1, ax: Axes | None = None, out=None) -> Figure:
    """Damage φ (0..1) of dump ``dump`` on the plate (mm), pre-cracks and zone outlines.

    The field is a pcolormesh with one cell per node, ``(ny, nx)``.
    """
    data = _load(data)
    n = len(data.times)
    require(isinstance(dump, (int, np.integer)) and -n <= dump < n,
            f"dump must be an integer in [{-n}, {n - 1}] (the file {data.path} has {n} dumps), got {dump!r}")
    fig, ax = _axes(ax)
    la = data.lattice
    xe = (la.origin[0] + np.arange(la.nx + 1) * la.dx) * _MM
    ye = (la.origin[1] + np.arange(la.ny + 1) * la.dx) * _MM
    mesh = ax.pcolormesh(xe, ye, data.damage[dump], vmin=0, vmax=1, cmap="inferno", shading="flat")
    _colorbar(ax, mesh, "damage φ")
    _zones(ax, data)
    _plate(ax, data, "c")
    ax.set_title(f"{data.case}, t = {data.times[dump] * _US:.1f} µs")
    return _save(fig, out, data)


def _draw_path(ax: Axes, data: RunData, histories: list[CrackHistory]) -> None:
    from matplotlib.patches import Rectangle

    la = data.lattice
    ax.add_patch(Rectangle((la.origin[0] * _MM, la.origin[1] * _MM), la.length * _MM, la.height * _MM,
                           fill=False, color="k", lw=1))
    _plate(ax, data, "k")
    for k, h in enumerate(histories):
        tips = np.concatenate(h.tips)
        times = np.concatenate([np.full(len(p), t) for t, p in zip(h.times, h.tips)])
        dots = ax.scatter(tips[:, 0] * _MM, tips[:, 1] * _MM, c=times * _US, marker="osd^v<>"[k % 7], s=14,
                          vmin=data.times[0] * _US, vmax=data.times[-1] * _US, cmap="viridis",
                          label="tips" if len(histories) == 1 else f"tips, crack {k + 1}")
        if k == 0:
            _colorbar(ax, dots, "t (µs)")
    if histories:
        ax.legend(fontsize=7, loc="best")
    pad = 0.02 * max(la.length, la.height) * _MM
    ax.set(xlim=(la.origin[0] * _MM - pad, (la.origin[0] + la.length) * _MM + pad),
           ylim=(la.origin[1] * _MM - pad, (la.origin[1] + la.height) * _MM + pad), title=f"{data.case}: crack path")


def crack_path(data, ax: Axes | None = None, out=None) -> Figure:
    """Crack tip positions (mm) of every dump, coloured by time (µs), over the plate outline.

    Tips from :func:`jaxpd.observe.crack_history`, one marker shape per pre-crack.
    """
    data = _load(data)
    fig, ax = _axes(ax)
    _draw_path(ax, data, _histories(data))
    return _save(fig, out, data)


def _draw_speed(ax: Axes, data: RunData, histories: list[CrackHistory], rayleigh, references: bool) -> None:
    for k, h in enumerate(histories):
        ax.plot(h.times * _US, h.speeds, "o-", ms=3, label="jaxpd" if len(histories) == 1 else f"jaxpd, crack {k + 1}")
    lines = list(REFERENCE_SPEEDS.items()) if references else []
    for (label, v), color in zip(lines, ("tab:green", "tab:purple", "tab:gray")):
        ax.axhline(v, color=color, ls="--", lw=1, label=f"{label}: {v:.0f} m/s")
    if rayleigh is not None:
        ax.axhline(rayleigh, color="tab:red", ls=":", lw=1.2, label=f"$c_R$ = {rayleigh:.0f} m/s")
    ax.set(xlabel="t (µs)", ylabel="crack speed (m/s)", title=f"{data.case}: crack speed")
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=7, loc="best")


def crack_speed(data, ax: Axes | None = None, rayleigh: float | None = None, references: bool = True,
                out=None) -> Figure:
    """Crack speed (m/s, paper Eq. 40, the fastest branch) against time (µs).

    ``references``: draw the speeds of :data:`REFERENCE_SPEEDS`; ``rayleigh``: the Rayleigh
    wave speed c_R (m/s) to draw, if given.
    """
    data = _load(data)
    fig, ax = _axes(ax)
    _draw_speed(ax, data, _histories(data), rayleigh, references)
    return _save(fig, out, data)


def summary_figure(data, out=None, rayleigh: float | None = None) -> Figure:
    """Damage map of the last dump, crack path and crack speed side by side (1 × 3 panels)."""
    from matplotlib.figure import Figure

    data = _load(data)
    fig = Figure(figsize=(16, 4), layout="constrained")
    ax_damage, ax_path, ax_speed = fig.subplots(1, 3)
    histories = _histories(data)
    damage_map(data, ax=ax_damage)
    _draw_path(ax_path, data, histories)
    _draw_speed(ax_speed, data, histories, rayleigh, references=True)
    return _save(fig, out, data)


#: Crack angle (degrees to the notch line) measured by Kalthoff & Winkler, drawn by :func:`kalthoff_winkler_paths`.
KALTHOFF_WINKLER_ANGLE_DEG = 70.0
#: The paper's branching-plate targets (m) drawn by :func:`convergence` (REFERENCE.md §2).
PAPER_BRANCH_X = 71e-3
PAPER_TIP_X = 94e-3


def _crack_angles(data: RunData, histories: list[CrackHistory], angle_length: float) -> list[float]:
    """Per crack, the angle (degrees) of its first ``angle_length`` of growth: the summary's value when
    it was measured over the same length, else from the history; NaN before growth."""
    from jaxpd.run.summary import ANGLE_LENGTH

    stored = data.summary.get("crack_angle_deg")
    if isinstance(stored, list) and len(stored) == len(histories) and np.isclose(angle_length, ANGLE_LENGTH):
        return [float("nan") if a is None else float(a) for a in stored]
    return [h.angle_deg(angle_length) for h in histories]


def _away_sign(data: RunData, k: int) -> float:
    """+1 if notch ``k`` lies above the mean height of the notch tips (its crack runs towards +y), else −1."""
    tips_y = [c.end[1] for c in data.cracks]
    return 1.0 if data.cracks[k].end[1] >= np.mean(tips_y) else -1.0


def kalthoff_winkler_paths(data, ax: Axes | None = None, out=None, angle_length: float = 20e-3) -> Figure:
    """Both crack paths of a Kalthoff–Winkler run over the specimen with its notches (mm).

    Tips of every dump (:func:`jaxpd.observe.crack_history`, coloured by time); from each notch tip
    the measured direction of the first ``angle_length`` (m) of growth (solid, labelled with its
    angle to the notch line: the summary's ``crack_angle_deg`` if it was measured over the same
    length, else :meth:`~jaxpd.observe.CrackHistory.angle_deg`) and the experimental
    :data:`KALTHOFF_WINKLER_ANGLE_DEG` direction away from the impacted strip (dashed).
    """
    data = _load(data)
    if ax is None:
        from matplotlib.figure import Figure

        la = data.lattice
        fig = Figure(figsize=(5.6, float(np.clip(1.4 + 3.2 * la.height / la.length, 3.0, 9.0))), layout="constrained")
        ax = fig.add_subplot()
    fig = ax.figure
    histories = _histories(data)
    _draw_path(ax, data, histories)
    angles = _crack_angles(data, histories, angle_length)
    ref = np.radians(KALTHOFF_WINKLER_ANGLE_DEG)
    reach = 2 * angle_length
    for k, (crack, h, angle) in enumerate(zip(data.cracks, histories, angles)):
        seed = np.asarray(crack.end, float)
        away = _away_sign(data, k)
        end = seed + reach * np.array([np.cos(ref), away * np.sin(ref)])
        ax.plot(np.array([seed[0], end[0]]) * _MM, np.array([seed[1], end[1]]) * _MM, color="tab:gray", ls="--",
                lw=1.2, label=f"experiment ≈ {KALTHOFF_WINKLER_ANGLE_DEG:.0f}°" if k == 0 else None)
        if not np.isfinite(angle):
            ax.annotate(f"crack {k + 1}: no growth", seed * _MM, xytext=(6, 0), textcoords="offset points",
                        fontsize=8, va="center")
            continue
        grown = h.tips[-1][0] - seed
        side = np.sign(grown[1]) if abs(grown[1]) > 0 else away
        a = np.radians(angle)
        end = seed + angle_length * np.array([np.cos(a), side * np.sin(a)])
        ax.plot(np.array([seed[0], end[0]]) * _MM, np.array([seed[1], end[1]]) * _MM, color="tab:red", lw=1.5,
                label=f"measured, first {angle_length * _MM:.0f} mm" if k == 0 else None)
        ax.annotate(f"crack {k + 1}: {angle:.1f}°", end * _MM, xytext=(8, -10 * side), textcoords="offset points",
                    fontsize=8, color="tab:red", va="center", bbox=dict(facecolor="w", alpha=0.7, lw=0))
    ax.legend(fontsize=7, loc="upper left")
    ax.set_title(f"{data.case}: crack paths")
    return _save(fig, out, data)


def convergence(datas, labels=None, ax=None, out=None) -> Figure:
    """δ-convergence of the branching plate from several runs (RunData or HDF5 paths), e.g. cases 1–3.

    Left panel: branch x and the mean x of the final tips (mm) against the horizon δ (mm, from each
    run's ``config["horizon_m"]``), with the paper's ≈ 71 mm and ≈ 94 mm as reference lines,
    shaded ± 4 mm (REFERENCE.md §2); right panel: crack speed (m/s, Eq. 40) against time (µs)
    for each run. ``labels``: one per run (default "δ = … mm"); ``ax``: a pair of Axes (positions,
    speeds) to draw into.
    """
    datas = [_load(d) for d in datas]
    require(len(datas) > 0, "convergence needs at least one run")
    horizons = np.array([float(d.config["horizon_m"]) for d in datas])
    labels = [f"δ = {h * _MM:g} mm" for h in horizons] if labels is None else list(labels)
    require(len(labels) == len(datas), f"labels must have one entry per run ({len(datas)}), got {len(labels)}")
    if ax is None:
        from matplotlib.figure import Figure

        fig = Figure(figsize=(11, 3.8), layout="constrained")
        ax_x, ax_v = fig.subplots(1, 2)
    else:
        ax_x, ax_v = ax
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
    for target, color in ((PAPER_BRANCH_X, "tab:blue"), (PAPER_TIP_X, "tab:orange")):
        ax_x.axhspan((target - 4e-3) * _MM, (target + 4e-3) * _MM, color=color, alpha=0.08, lw=0)
    ax_x.axhline(PAPER_BRANCH_X * _MM, color="tab:blue", ls="--", lw=1,
                 label=f"paper: branching ≈ {PAPER_BRANCH_X * _MM:.0f} mm")
    ax_x.axhline(PAPER_TIP_X * _MM, color="tab:orange", ls="--", lw=1,
                 label=f"paper: tips ≈ {PAPER_TIP_X * _MM:.0f} mm")
    ax_x.set(xlabel="horizon δ (mm)", ylabel="x (mm)", title="convergence in δ")
    ax_x.set_xlim(0, horizons.max() * _MM * 1.15)
    ax_x.legend(fontsize=7, loc="best")
    for h, label in zip(histories, labels):
        ax_v.plot(h.times * _US, h.speeds, "o-", ms=3, label=label)
    ax_v.set(xlabel="t (µs)", ylabel="crack speed (m/s)", title="crack speed")
    ax_v.set_ylim(bottom=0)
    ax_v.legend(fontsize=7, loc="best")
    return _save(fig, out, *datas)
