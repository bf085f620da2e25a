"""What a built-in case's results are compared with: the published numbers of the paper's own
configuration, and the Rayleigh speed of the case's material.

A case stores them in its configuration (``config["references"]``, written to the run file), so a
figure draws the references of the run it shows and no other: a run set up by hand has none, and a
case run away from the paper's configuration (another material, load or fracture energy) keeps
only its material's Rayleigh speed. The layout (JSON)::

    {"rayleigh_speed_m_s": 3151.2,                        # plane stress, the case's material
     "crack_speed_m_s": [{"label": ..., "value": ...}],   # published speeds (m/s)
     "branch_x_m": [...], "tip_x_m": [...],               # published positions (m)
     "crack_angle_deg": [...]}                            # published angle to the notch line (°)

Values from the paper (Liu et al. 2020, §6) and the experiments it cites.
"""

from __future__ import annotations

from jaxpd.materials import Material, rayleigh_speed

#: Published numbers of each case at the paper's configuration: quantity -> [(label, value)].
PUBLISHED = {
    "branching": {  # Duran 50, 12 MPa (paper §6.1.1)
        "branch_x_m": [("paper: branching", 71e-3)],
        "tip_x_m": [("paper: branch tips at 46 µs", 94e-3)],
    },
    "crack_speed": {  # soda-lime, 14 MPa (paper §6.1.2)
        "branch_x_m": [("paper: branching", 68e-3)],
        "crack_speed_m_s": [("paper (coupled)", 1736.0), ("Ha & Bobaru PD", 1681.0),
                            ("experiment (Bowden et al. 1967)", 1580.0)],
    },
    "kalthoff_winkler": {  # maraging steel, V0 = 16.5 m/s (paper §6.2)
        "crack_angle_deg": [("experiment (Kalthoff & Winkler)", 70.0)],
    },
}


def references(case: str, material: Material, *, paper_configuration: bool) -> dict:
    """The references of built-in case ``case`` (see the module docstring): the Rayleigh speed
    (m/s, plane stress) of ``material``, and the published numbers of :data:`PUBLISHED` when the
    run is at the ``paper_configuration`` (the case's own material, load and fracture energy)."""
    out: dict = {"rayleigh_speed_m_s": rayleigh_speed(material)}
    if paper_configuration:
        for quantity, entries in PUBLISHED.get(case, {}).items():
            out[quantity] = [dict(label=label, value=value) for label, value in entries]
    return out
