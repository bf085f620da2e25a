"""Time-stepping schemes: each is an Equinox module with ``init`` and ``step``, used by
:func:`~jaxpd.solve.simulate` (one jitted loop for all of them).

- :class:`CentralDifference`: explicit Newmark β = 0, γ = ½ (paper Eq. 38 with α = 0), the default.
- :class:`ImplicitNewmark`: the paper's listed implicit scheme (§5, Eqs. 38–39), below.

The implicit scheme is the average-acceleration Newmark scheme solved matrix-free with a
Jacobi-preconditioned BiCGSTAB (:mod:`jaxpd.solve.krylov`) inside the jitted loop.

With Newmark parameters α (the displacement weight, "β" elsewhere) and δ (the paper's β),

    A1 = 1/(αΔt²),  A2 = 1/(αΔt),  A3 = 1/(2α) − 1,
    (K + A1 M) δ_{t+Δt} = F + M (A1 δ_t + A2 δ̇_t + A3 δ̈_t),
    δ̈_{t+Δt} = A1 (δ_{t+Δt} − δ_t) − A2 δ̇_t − A3 δ̈_t,
    δ̇_{t+Δt} = δ̇_t + Δt [(1 − δ) δ̈_t + δ δ̈_{t+Δt}].

The first two lines are δ_{t+Δt} = δ_t + Δt δ̇_t + Δt² [(½ − α) δ̈_t + α δ̈_{t+Δt}] solved for
δ̈_{t+Δt} together with M δ̈_{t+Δt} + K δ_{t+Δt} = F. For α = ¼, δ = ½ (the paper's choice):
A1 = 4/Δt², A2 = 4/Δt, A3 = 1, δ̈_{t+Δt} = 4(δ_{t+Δt} − δ_t)/Δt² − 4δ̇_t/Δt − δ̈_t and
δ̇_{t+Δt} = 2(δ_{t+Δt} − δ_t)/Δt − δ̇_t, i.e. the trapezoidal rule
δ_{t+Δt} − δ_t = Δt(δ̇_t + δ̇_{t+Δt})/2, δ̇_{t+Δt} − δ̇_t = Δt(δ̈_t + δ̈_{t+Δt})/2, which conserves
½δ̇ᵀMδ̇ + ½δᵀKδ − Fᵀδ exactly for a linear, symmetric K.
"""

from __future__ import annotations

import abc

import equinox as eqx
import jax
import jax.numpy as jnp

from jaxpd.model import AbstractModel
from jaxpd.model import tree_apply as _map
from jaxpd.solve.krylov import bicgstab
from jaxpd.solve.results import RESULTS, first_failure
from jaxpd.solve.state import State, acceleration, impose_velocity, initial_state, step_outcome


class AbstractScheme(eqx.Module):
    """A time-stepping scheme: :meth:`init` builds the state at t = 0, :meth:`step` takes one step.

    ``step(model, state, dt) -> (state, stats)``: ``stats`` is a dict of per-step scalars (empty
    for explicit schemes); the returned state carries the step's outcome in ``state.result``
    (record it with :func:`~jaxpd.solve.results.first_failure`).
    """

    def init(self, model: AbstractModel, history, u0=None) -> State:
        """State at t = 0 (:func:`~jaxpd.solve.state.initial_state`)."""
        return initial_state(model, history, u0)

    @abc.abstractmethod
    def step(self, model: AbstractModel, state: State, dt) -> tuple[State, dict]:
        """One step of size ``dt`` (s)."""

    def masked_step(self, model: AbstractModel, state: State, dt, go) -> tuple[State, dict]:
        """:meth:`step` if ``go`` (a bool scalar, may be traced), else ``state`` exactly as it is
        (and not counted): how members of one program take different numbers of steps."""
        new, stats = self.step(model, state, dt)
        return jax.tree.map(lambda a, b: jnp.where(go, a, b), new, state), stats


class CentralDifference(AbstractScheme):
    """Explicit central difference (Newmark β = 0, γ = ½), stable below the model's
    :meth:`~jaxpd.model.AbstractModel.stable_dt`."""

    def step(self, model: AbstractModel, state: State, dt) -> tuple[State, dict]:
        t1 = state.t + dt
        u = _map(lambda u, v, a: u + dt * v + (0.5 * dt * dt) * a, state.u, state.v, state.a)
        if model.timed_velocity:
            u_imposed, v_imposed = impose_velocity(model, state.u, state.v, t1, dt)
            u = _map(lambda free, u, w: free * u + w, model.free, u, u_imposed)
        a, history = acceleration(model, u, state.bonds, t1)
        v = _map(lambda v, a0, a1: v + (0.5 * dt) * (a0 + a1), state.v, state.a, a)
        if model.timed_velocity:
            v = _map(lambda free, v, w: free * v + w, model.free, v, v_imposed)
        step = state.step + 1
        result, failed = first_failure(state.result, state.failed_step, step_outcome(model, u, v), step)
        return State(u=u, v=v, a=a, bonds=history, t=t1, step=step, failed_step=failed, result=result), {}

    def masked_step(self, model: AbstractModel, state: State, dt, go) -> tuple[State, dict]:
        """A step of size zero where ``go`` is False: it leaves u, v, a, t and the bond history exactly
        as they are (breaking at an unchanged displacement changes nothing) and is not counted.
        Unlike a select of the outputs, it keeps the arithmetic of an unmasked step, so a masked
        member computes the same bits as a lone run."""
        new, stats = self.step(model, state, jnp.where(go, dt, jnp.zeros_like(dt)))
        return eqx.tree_at(lambda s: s.step, new, state.step + go.astype(state.step.dtype)), stats


class ImplicitNewmark(AbstractScheme):
    """The implicit Newmark scheme and its Krylov solve (module docstring).

    - ``tol``: BiCGSTAB stops at ‖r‖ ≤ tol·‖r₀‖, r₀ the out-of-balance force of the explicit
      predictor (see :meth:`step`). The loop tests the recursive residual, so 1e-8 also ends in
      float32 (2 iterations at 25 ns), where the true residual stalls at ~1e-7.
    - ``maxiter``: BiCGSTAB iteration cap per step; a step that reaches it ends the run with
      ``RESULTS.solver_failed``.
    - ``alpha``: Newmark α (¼: average acceleration); ``delta``: Newmark δ (½).
      Unconditionally stable for δ ≥ ½ and α ≥ (δ + ½)²/4 (paper Eq. 39 states 0.5 ≤ δ ≤ 2α).
    """

    tol: float = 1e-8
    maxiter: int = 100
    alpha: float = 0.25
    delta: float = 0.5

    def step(self, model: AbstractModel, state: State, dt) -> tuple[State, dict]:
        """One implicit Newmark step of size ``dt`` (s) for any model with the
        model contract (dofs may be a pytree, e.g. XFEM's ``(u, a)``).

        - Solves (K + A1 M) δ_{t+Δt} = F + M(A1 δ_t + A2 δ̇_t + A3 δ̈_t) matrix-free, with
          K x = ``model.stiffness(x, state.bonds)`` (bonds frozen at the start of the step), as
          K̃ Δ = r₀ for the correction Δ = δ_{t+Δt} − δᵖ to the explicit predictor
          δᵖ = δ_t + Δt δ̇_t + Δt²/2 δ̈_t, whose residual is r₀ = F − K δᵖ − M δ̈_t (the same
          equations, without the cancellation of the large A1 M δ terms, which matters in float32).
          Then δ̈_{t+Δt} = δ̈_t + A1 Δ, which is A1(δ_{t+Δt} − δ_t) − A2 δ̇_t − A3 δ̈_t exactly.
        - :func:`bicgstab` starts from Δ = 0 with the Jacobi preconditioner (A1 M)⁻¹ only: diag(K)
          is not available from the model interface, and A1 M dominates K̃ at explicit-size steps
          (cond(M⁻¹K̃) ≈ 1.4 at 25 ns).
        - Dofs with a prescribed velocity (``model.free == 0``) move to δ_t + Δt·velocity with
          zero acceleration; massless dofs (``model.inverse_mass == 0``, e.g. unused enriched rows)
          stay where they are (at 0): both get identity rows in K̃ and Δ = 0.
        - The bond history is then updated once at δ_{t+Δt} by ``model.internal_force`` (breaking
          only masks bonds); the acceleration is the Newmark-consistent one above (not
          M⁻¹(F − Kδ) with the new bonds), so newly broken bonds act from the next step on.
        - The step's outcome (:func:`~jaxpd.solve.state.step_outcome`, or ``solver_failed`` when the
          solve reached ``maxiter``) goes into ``state.result``.

        Returns ``(state, stats)``: ``stats["krylov_iterations"]`` (int32; ``== maxiter`` means not
        converged) and ``stats["krylov_residual"]``, the true relative residual ‖r₀ − K̃Δ‖/‖r₀‖ (0 when r₀ = 0).
        """
        alpha, delta = self.alpha, self.delta
        a1 = 1.0 / (alpha * dt * dt)
        history = state.bonds
        solve = _map(lambda free, inv: free * (inv > 0).astype(free.dtype), model.free, model.inverse_mass)
        t_next = state.t + dt
        if model.timed_velocity:
            moved, v_imposed = impose_velocity(model, state.u, state.v, t_next, dt)
        else:
            moved = _map(lambda u, vel: u + dt * vel, state.u, model.velocity)
        predictor = _map(lambda s, free, u, v, a, m: s * (u + dt * v + (0.5 * dt * dt) * a) + (1 - free) * m
                         + (free - s) * u, solve, model.free, state.u, state.v, state.a, moved)

        def matvec(x):
            kx = model.stiffness(x, history)
            return _map(lambda s, k, m, x: s * (k + a1 * m * x) + (1 - s) * x, solve, kx, model.mass, x)

        k_predictor = model.stiffness(predictor, history)
        r0 = _map(lambda s, f, k, m, a: s * (f - k - m * a), solve, model.external_force(t_next), k_predictor,
                  model.mass, state.a)
        inv_diag = _map(lambda s, inv: s * inv / a1 + (1 - s), solve, model.inverse_mass)
        zeros = _map(jnp.zeros_like, r0)
        correction, iterations, residual = bicgstab(matvec, r0, zeros, inv_diag, self.tol, self.maxiter)

        u = _map(jnp.add, predictor, correction)
        acc = _map(lambda s, a, d: s * (a + a1 * d), solve, state.a, correction)
        vel = _map(lambda v, a0, a1_: v + dt * ((1 - delta) * a0 + delta * a1_), state.v, state.a, acc)
        if model.timed_velocity:
            vel = _map(lambda free, v, w: free * v + w, model.free, vel, v_imposed)
        _, history = model.internal_force(u, history)
        step = state.step + 1
        outcome = RESULTS.where(iterations >= self.maxiter, RESULTS.solver_failed, step_outcome(model, u, vel))
        result, failed = first_failure(state.result, state.failed_step, outcome, step)
        new = State(u=u, v=vel, a=acc, bonds=history, t=t_next, step=step, failed_step=failed, result=result)
        return new, dict(krylov_iterations=iterations, krylov_residual=residual)
