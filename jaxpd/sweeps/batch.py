"""Batched integration: many members of one shape as one vmapped program, sharded over devices.

A batch is laid out ``(n_groups, group_size, ...)``: :func:`advance_batch` runs ``lax.map`` over
the groups and ``vmap`` within a group, so ``group_size`` bounds the working memory of a step,
and the group axis of every leaf is sharded over the devices of a 1-D mesh.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from jaxpd.arrays import put, to_host
from jaxpd.solve import State, simulate

BATCH_AXIS = "batch"


def structure(tree) -> tuple:
    """What must agree for trees to stack: the tree structure (static fields included) and each
    leaf's shape and dtype."""
    leaves, treedef = jax.tree.flatten(tree)
    return treedef, tuple((np.shape(x), jnp.result_type(x)) for x in leaves)


def stack(trees, group_size: int):
    """Stack trees of one :func:`structure` into the ``(n_groups, group_size, ...)`` layout (host
    numpy: stacking compiles nothing).

    ``len(trees)`` must be a multiple of ``group_size``.
    """
    n_groups = len(trees) // group_size
    return jax.tree.map(lambda *xs: np.stack([np.asarray(x) for x in xs]).reshape((n_groups, group_size)
                                                                                  + np.shape(xs[0])), *trees)


def member(tree, index: int, group_size: int):
    """Member ``index`` of a stacked tree (host numpy leaves)."""
    g, k = divmod(index, group_size)
    return jax.tree.map(lambda x: to_host(x[g, k]), tree)


def mesh(devices=None) -> Mesh:
    """A 1-D mesh named ``"batch"`` over ``devices`` (default: all)."""
    return Mesh(np.asarray(jax.devices() if devices is None else devices), (BATCH_AXIS,))


def shard(tree, mesh_: Mesh):
    """Place a stacked tree on ``mesh_``, its group axis (axis 1) split over the devices."""
    sharding = NamedSharding(mesh_, PartitionSpec(None, BATCH_AXIS))
    return jax.tree.map(lambda leaf: put(leaf, sharding), tree)


@partial(jax.jit, static_argnames=("n_steps", "masked"), donate_argnames="states")
def advance_batch(models, states: State, scheme, dts, quotas, *, n_steps: int, masked: bool) -> State:
    """Advance every member by its own ``quotas`` of ``scheme`` steps of its ``dts`` (s), each member
    one :func:`~jaxpd.solve.simulate`.

    All arguments but ``scheme`` are stacked ``(n_groups, group_size, ...)``. With ``masked``
    False every quota must equal ``n_steps`` (no per-step select); otherwise member k takes
    ``quotas[k] <= n_steps`` and its remaining steps leave its state exactly as it is.
    """

    def one(args):
        model, state, dt, quota = args
        return simulate(model, state, scheme, dt, n_steps=n_steps, quota=quota if masked else None).state

    return jax.lax.map(jax.vmap(one), (models, states, dts, quotas))


@jax.jit
def observe_batch(models, states: State):
    """Damage ``(n_groups, group_size, ny, nx)`` and broken-bond counts of every member."""

    def one(args):
        model, state = args
        return model.damage(state.bonds), model.n_broken(state.bonds)

    return jax.lax.map(jax.vmap(one), (models, states))
