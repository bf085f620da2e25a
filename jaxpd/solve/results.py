"""How a run ended: one enumeration for every scheme, the runner, sweeps and gradients."""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp


class RESULTS(eqx.Enumeration):
    """The outcome carried in a :class:`~jaxpd.solve.State` and returned in a
    :class:`~jaxpd.solve.Solution` (first failure wins; the step is ``State.failed_step``)."""

    successful = ""
    unstable = "a dof speed reached the bar wave speed sqrt(E/rho): the run became unstable"
    non_finite = "a displacement or velocity became NaN or infinite"
    solver_failed = "the implicit scheme's Krylov solve did not converge"
    capacity_overflow = "a fixed-capacity table of the model was too small (entries were dropped)"


def all_finite(tree) -> jnp.ndarray:
    """Whether every entry of every leaf of ``tree`` is finite.

    Tested with ``isfinite(...).all()``, never with a max: XLA's CPU max-reduction drops NaN in
    arrays of 4096 or more elements.
    """
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(leaf)) for leaf in jax.tree.leaves(tree)]))


def first_failure(result, failed_step, outcome, step):
    """``(result, failed_step)`` after a step whose own ``outcome`` is given: the first failure sticks."""
    ok = result == RESULTS.successful
    new_failure = ok & (outcome != RESULTS.successful)
    return RESULTS.where(ok, outcome, result), jnp.where(new_failure, step, failed_step)
