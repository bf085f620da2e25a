"""The run summary (JSON-ready) and crack histories, from dumped damage fields: shared by the
runner, sweeps, ``jaxpd info`` and the plots."""

from __future__ import annotations

import numpy as np

from jaxpd.observe import TIP_THRESHOLD, CrackHistory, crack_history, crack_nodes
from jaxpd.run.simulation import Simulation, scheme_name

#: Growth (m) that counts as crack initiation, in lattice spacings.
INITIATION_GROWTH_DX = 2
#: Length of crack growth (m) over which the crack angle is measured.
ANGLE_LENGTH = 20e-3
#: Damage away from the tracked cracks, as a fraction of the plate's area, above which the summary warns.
UNTRACKED_WARNING_FRACTION = 0.01


def _finite_or_none(value: float):
    return float(value) if np.isfinite(value) else None


def damage_areas(damage, lattice, cracks) -> tuple[float, float]:
    """``(grown, untracked)`` (m²) of dumped damage fields ``(n_dumps, ny, nx)``: the area of the
    nodes cracked (φ ≥ :data:`~jaxpd.observe.TIP_THRESHOLD`) at the last dump but not at the
    first, and of those outside the crack set of every tracked crack (:func:`~jaxpd.observe.crack_nodes`)."""
    damage = np.asarray(damage)
    grown = (damage[-1] >= TIP_THRESHOLD) & (damage[0] < TIP_THRESHOLD)
    tracked = np.zeros_like(grown)
    for crack in cracks:
        tracked |= crack_nodes(damage[-1], lattice, crack)
    cell = lattice.dx**2
    return float(grown.sum() * cell), float((grown & ~tracked).sum() * cell)


def _damage_summary(damage, lattice, cracks) -> dict:
    """``damaged_area_m2``, ``untracked_damage_m2`` (:func:`damage_areas`) and, when cracks are
    tracked and the untracked area exceeds :data:`UNTRACKED_WARNING_FRACTION` of the plate, ``warnings``."""
    grown, untracked = damage_areas(damage, lattice, cracks)
    out = dict(damaged_area_m2=grown, untracked_damage_m2=untracked)
    plate = lattice.length * lattice.height
    if cracks and untracked > UNTRACKED_WARNING_FRACTION * plate:  # with none tracked, all damage is untracked
        out["warnings"] = [f"{untracked * 1e6:.4g} mm² ({100 * untracked / plate:.3g} % of the plate) cracked away "
                           "from the tracked crack(s): the tips, branch point and speeds describe only the crack(s) "
                           "grown from the pre-crack tip(s)"]
    return out


def summarize(times, damage, lattice, cracks, **extra) -> tuple[dict, list[CrackHistory]]:
    """The run summary (JSON-ready) and crack histories from dumped damage fields.

    Per tracked crack: branch point, tips at the last dump and at every dump, speeds (Eq. 40), the
    initiation time (first dump with the tip more than 2Δx from the pre-crack's end) and the angle
    of its first 20 mm of growth to the +x axis. Of the whole plate: the cracked area grown since
    the first dump, the part of it that no tracked crack accounts for, and a warning when that
    part is large (:func:`damage_areas`). No dumps: sizes and counts only.
    """
    histories = [crack_history(times, damage, lattice, c) for c in cracks] if len(times) else []
    summary = dict(n_nodes=lattice.n_nodes, n_dumps=len(times), t_last_s=float(times[-1]) if len(times) else 0.0)
    summary.update(extra)
    if len(times):
        summary.update(_damage_summary(damage, lattice, cracks))
    per_crack = []
    for h in histories:
        per_crack.append(dict(
            branch_x_m=None if h.branch_point is None else float(h.branch_point[0]),
            tip_x_m=[float(v) for v in h.tips[-1][:, 0]],
            tip_y_m=[float(v) for v in h.tips[-1][:, 1]],
            max_speed_m_s=h.max_speed,
            speeds_m_s=[None if not np.isfinite(v) else float(v) for v in h.speeds],
            tips_m=[tips.tolist() for tips in h.tips],
            initiation_time_s=_finite_or_none(h.growth_time(INITIATION_GROWTH_DX * lattice.dx)),
            crack_angle_deg=_finite_or_none(h.angle_deg(ANGLE_LENGTH)),
        ))
    if per_crack:
        summary.update({k: per_crack[0][k] for k in ("branch_x_m", "tip_x_m", "max_speed_m_s")})
        summary.update({k: [c[k] for c in per_crack] for k in ("initiation_time_s", "crack_angle_deg")})
    summary["cracks"] = per_crack
    return summary, histories


def summarize_simulation(sim: Simulation, times, damage, *, wall_s: float, status: str = "ok",
                         **extra) -> tuple[dict, list[CrackHistory]]:
    """:func:`summarize` of a run of ``sim``, with the simulation's and its model's facts
    (case, dtype, steps, bond and node counts, scheme, Δt), ``wall_s`` (s), ``status`` and ``extra``."""
    return summarize(
        times, damage, sim.lattice, sim.cracks, case=sim.name, dtype=sim.dtype, n_steps=sim.n_steps,
        **sim.model.counts(), scheme=scheme_name(sim.scheme), wall_s=wall_s, **extra, dt_s=sim.dt, status=status,
    )
