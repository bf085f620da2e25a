"""Batched integration: many members of one shape as one vmapped program, sharded over devices.

A batch is laid out ``(n_groups, group_size, ...)``: :func:`advance_batch` runs ``lax.map`` over
the groups and ``vmap`` within a group, so ``group_size`` bounds the working memory of a step,
and the group axis of every leaf is sharded over the devices of a 1-D mesh.
"""

from __future__ import annotations

import dataclasses
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from jaxpd.geometry import Lattice
from jaxpd.integrate import State, central_difference_step

BATCH_AXIS = "batch"


def uniform_metadata(model):
    """``model`` with the static metadata that the dynamics never read made uniform, so that members
    of different lattice spacing or material stack: the lattice keeps only its shape, the material
    its arrays, and a stable step is zeroed (the host keeps each member's own model for these)."""
    lattice = Lattice(nx=model.lattice.nx, ny=model.lattice.ny, dx=1.0, thickness=1.0)
    changes = dict(lattice=lattice, material=dataclasses.replace(model.material, name="custom"))
    if hasattr(model, "critical_dt"):
        changes["critical_dt"] = 0.0
    return dataclasses.replace(model, **changes)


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
    return jax.tree.map(lambda x: np.asarray(x[g, k]), tree)


def mesh(devices=None) -> Mesh:
    """A 1-D mesh named ``"batch"`` over ``devices`` (default: all)."""
    return Mesh(np.asarray(jax.devices() if devices is None else devices), (BATCH_AXIS,))


def shard(tree, mesh_: Mesh):
    """Place a stacked tree on ``mesh_``, its group axis (axis 1) split over the devices."""
    sharding = NamedSharding(mesh_, PartitionSpec(None, BATCH_AXIS))
    return jax.device_put(tree, sharding)


def _steps(model, state: State, dt, quota, n_steps: int, masked: bool) -> State:
    """``n_steps`` steps; with ``masked``, only the first ``quota`` advance the state.

    A masked-off step is a step of size zero: it leaves u, v, a, t and the bond history exactly
    as they are (breaking at an unchanged displacement changes nothing) and does not count, so
    the active steps compute the same numbers as an unmasked run.
    """

    def body(s, k):
        if not masked:
            return central_difference_step(model, s, dt), None
        go = k < quota
        new = central_difference_step(model, s, jnp.where(go, dt, jnp.zeros_like(dt)))
        return dataclasses.replace(new, step=s.step + go.astype(s.step.dtype)), None

    return jax.lax.scan(body, state, jnp.arange(n_steps))[0]


@partial(jax.jit, static_argnames=("n_steps", "masked"), donate_argnames="states")
def advance_batch(models, states: State, dts, quotas, *, n_steps: int, masked: bool) -> State:
    """Advance every member by its own ``quotas`` of central-difference steps of its ``dts`` (s).

    All arguments are stacked ``(n_groups, group_size, ...)``. With ``masked`` False every quota
    must equal ``n_steps`` (no per-step select); otherwise member k takes ``quotas[k] <= n_steps``.
    """

    def one(args):
        model, state, dt, quota = args
        return _steps(model, state, dt, quota, n_steps, masked)

    return jax.lax.map(jax.vmap(one), (models, states, dts, quotas))


@jax.jit
def observe_batch(models, states: State):
    """Damage ``(n_groups, group_size, ny, nx)`` and broken-bond counts of every member."""

    def one(args):
        model, state = args
        return model.damage(state.bonds), model.n_broken(state.bonds)

    return jax.lax.map(jax.vmap(one), (models, states))
