"""Column slabs over a 1-D device mesh: what the split PD force (:mod:`jaxpd.pd.slabs`) and the
split XFE elements (:mod:`jaxpd.xfem.slabs`) share.

Device ``d`` of ``n`` owns a window's columns ``[d w, (d + 1) w)``, ``w`` = ceil(nx / n); slab
arrays are stacked on a leading device axis and split along it (docs/scaling.md).
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh

#: The mesh axis the columns are split over.
AXIS = "x"


def slab_width(nx: int, n_devices: int) -> int:
    """Columns per slab, ceil(nx / n_devices)."""
    return math.ceil(nx / n_devices)


def to_slabs(extended: np.ndarray, halo: int, width: int, n_devices: int, fill=0) -> np.ndarray:
    """``(..., nx + 2 halo)`` columns with ``halo`` columns on each side (an extended grid's
    ``(..., ny+2P, nx+2P)``, P = ``halo``) → ``(n, ..., width + 2 halo)`` overlapping slabs (host),
    slab ``d`` starting at column ``d width``; the padding columns of the last slab hold ``fill``."""
    extended = np.asarray(extended)
    missing = n_devices * width + 2 * halo - extended.shape[-1]
    extended = np.pad(extended, [(0, 0)] * (extended.ndim - 1) + [(0, missing)], constant_values=fill)
    return np.stack([extended[..., d * width : d * width + width + 2 * halo] for d in range(n_devices)])


class ColumnSlabs(eqx.Module):
    """What the column-slab splits of a window share (:class:`jaxpd.pd.slabs.SlabbedPDForce`,
    :class:`jaxpd.xfem.slabs.SlabbedXFE`): ``mesh``, a static 1-D mesh with axis ``"x"`` of ``n``
    devices, and ``nx``, static, the window's columns."""

    mesh: Mesh = eqx.field(static=True)
    nx: int = eqx.field(static=True)

    @property
    def n_devices(self) -> int:
        return self.mesh.shape[AXIS]

    def with_neighbours(self, block: jnp.ndarray, q: int) -> jnp.ndarray:
        """Inside ``shard_map``: a slab's ``(..., w)`` ``block`` with ``q`` columns of each
        neighbour on its sides (zeros past the window's edges): ``(..., w + 2q)``."""
        n = self.n_devices
        from_left = jax.lax.ppermute(block[..., -q:], AXIS, [(d, d + 1) for d in range(n - 1)])
        from_right = jax.lax.ppermute(block[..., :q], AXIS, [(d + 1, d) for d in range(n - 1)])
        return jnp.concatenate([from_left, block, from_right], axis=-1)
