"""The memory a run needs, estimated before anything is built, and the refusal when it cannot fit."""

from __future__ import annotations

import math

from jaxpd.checks import require_memory
from jaxpd.geometry import Lattice

#: Peak memory of a run of the `jaxpd` command (bytes), per bond slot and per node, with what the
#: JAX runtime holds before a model exists: fitted to the peak RSS of pure-PD float32 runs of
#: 256,000 to 4,096,000 nodes at δ = 4Δx on the CPU (docs/scaling.md; 3.46 GB measured at
#: 4,096,000 nodes). A slot is one offset at one node of the padded grid: the bond masks and
#: history on the device, their host copies while building, the step's temporaries. A node's share
#: covers the dof fields and the damage dumps the summary keeps.
BYTES_PER_BOND_SLOT, BYTES_PER_NODE, BASE_BYTES = 25, 100, 450e6


def memory_estimate(lattice: Lattice, horizon: float) -> float:
    """Estimated peak memory (bytes) of a run on ``lattice`` with horizon δ (m).

    Bond slots: the ≈ π m²/2 offsets of half a family (m = δ/Δx) on the lattice padded by m nodes.
    """
    m = math.ceil(horizon / lattice.dx)
    nx, ny = float(min(lattice.nx, 10**150)), float(min(lattice.ny, 10**150))  # inf-free floats for any lattice
    slots = 0.5 * math.pi * (horizon / lattice.dx) ** 2 * (nx + 2 * m) * (ny + 2 * m)
    return BASE_BYTES + slots * BYTES_PER_BOND_SLOT + nx * ny * BYTES_PER_NODE


def require_fits(lattice: Lattice, horizon: float) -> None:
    """ValueError with the estimate when a run on ``lattice`` cannot fit in the available memory."""
    per_node, n = math.pi * (horizon / lattice.dx) ** 2, lattice.n_nodes
    slots = round(per_node * n) if n < 10**15 else int(per_node) * n  # a float product would overflow
    require_memory(memory_estimate(lattice, horizon),
                   f"dx = {lattice.dx:g} m and horizon = {horizon:g} m ({_count(lattice.n_nodes)} nodes, about "
                   f"{_count(slots)} bond slots)", "use a larger dx or a smaller horizon")


def _count(n: int) -> str:
    """A count with thousands separators, or its power of ten when it is astronomically large."""
    return f"{n:,}" if n < 10**15 else f"1e{len(str(n)) - 1}"
