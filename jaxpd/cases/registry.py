"""The built-in cases by name (the CLI's CASE), and building one."""

from __future__ import annotations

import inspect

from jaxpd.cases.plates import branching, crack_speed, kalthoff_winkler
from jaxpd.cases.specimens import crack_face_pressure, hole_plate, inclined_crack
from jaxpd.checks import require, require_choice
from jaxpd.run import Simulation

#: The paper's three examples (§6), then the specimens beyond it (:mod:`jaxpd.cases.specimens`).
CASES = {"branching": branching, "crack_speed": crack_speed, "kalthoff_winkler": kalthoff_winkler,
         "hole_plate": hole_plate, "crack_face_pressure": crack_face_pressure, "inclined_crack": inclined_crack}


def get_case(name: str, **options) -> Simulation:
    """Build the built-in case ``name`` (one of :data:`CASES`) with keyword ``options``; an option
    the case does not take is a ValueError naming it and the ones it takes."""
    require_choice("case name", name, tuple(CASES))
    accepted = tuple(inspect.signature(CASES[name]).parameters)
    unknown = [k for k in options if k not in accepted]
    require(not unknown, f"case {name} has no option {unknown[0] if unknown else ''!r}; its options: "
            f"{', '.join(accepted)}")
    return CASES[name](**options)
