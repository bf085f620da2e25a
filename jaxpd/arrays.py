"""Global arrays across processes: placing host data on a sharding, and reading it back on the host."""

from __future__ import annotations

import jax
import numpy as np
from jax.sharding import Sharding


def put(array, sharding: Sharding) -> jax.Array:
    """``array`` (host or device, the same on every process) as a global array with ``sharding``;
    each process copies only the blocks of its own devices."""
    host = np.asarray(array)
    return jax.make_array_from_callback(host.shape, sharding, lambda index: host[index])


def to_host(x) -> np.ndarray:
    """A (possibly multi-process) array as one host numpy array, on every process. Collective
    for an array split over processes: every process must call it."""
    if isinstance(x, jax.Array) and not (x.is_fully_addressable or x.is_fully_replicated):
        from jax.experimental import multihost_utils

        return np.asarray(multihost_utils.process_allgather(x, tiled=True))
    return np.asarray(x)
