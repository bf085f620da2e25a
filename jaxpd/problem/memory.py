"""The memory a run needs, estimated before anything is built, and the refusal when it cannot fit."""

from __future__ import annotations

import math

from jaxpd.checks import require_memory
from jaxpd.geometry import Lattice

#: Peak memory of a run (bytes), per bond slot and per node, fitted to the peak RSS of pure-PD
#: float32 runs of 64,000 to 4,096,000 nodes at δ = 4Δx (docs/scaling.md): a slot is one offset
#: at one node of the padded grid (bond masks, history, their host copies at build time and the
#: step's temporaries); a node's share covers the dof fields, the dumps kept for the summary and
#: the lattice's host arrays. Float64 and coupled runs stay within it (a coupled model's bonds
#: cover its PD window only).
BYTES_PER_BOND_SLOT, BYTES_PER_NODE = 4, 200
#: What any JAX process holds before a model exists (bytes): the runtime and compiled programs.
BASE_BYTES = 0


def memory_estimate(lattice: Lattice, horizon: float) -> float:
    """Estimated peak memory (bytes) of a run on ``lattice`` with horizon δ (m).

    Bond slots: the ≈ π m²/2 offsets of half a family (m = δ/Δx) on the lattice padded by m nodes.
    """
    m = math.ceil(horizon / lattice.dx)
    slots = 0.5 * math.pi * (horizon / lattice.dx) ** 2 * (lattice.nx + 2 * m) * (lattice.ny + 2 * m)
    return BASE_BYTES + slots * BYTES_PER_BOND_SLOT + lattice.n_nodes * BYTES_PER_NODE


def require_fits(lattice: Lattice, horizon: float) -> None:
    """ValueError with the estimate when a run on ``lattice`` cannot fit in the available memory."""
    m = horizon / lattice.dx
    require_memory(memory_estimate(lattice, horizon),
                   f"dx = {lattice.dx:g} m and horizon = {horizon:g} m ({lattice.n_nodes:,} nodes, about "
                   f"{math.pi * m * m * lattice.n_nodes:,.0f} bond slots)", "use a larger dx or a smaller horizon")
