"""The paper's listed Newmark scheme (§5, Eqs. 38–39): implicit average acceleration, solved
matrix-free with a Jacobi-preconditioned BiCGSTAB inside the jitted ``lax.scan``.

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

from functools import partial

import equinox as eqx
import jax
import jax.numpy as jnp

from jaxpd.integrate import State, healthy
from jaxpd.integrate import tree_apply as _map


def _dot(x, y) -> jnp.ndarray:
    return sum(jnp.vdot(a, b) for a, b in zip(jax.tree.leaves(x), jax.tree.leaves(y)))


def _norm(x) -> jnp.ndarray:
    return jnp.sqrt(_dot(x, x))


def _div(a, b):
    """a / b, 0 where b = 0 (BiCGSTAB breakdown guard)."""
    nonzero = b != 0
    return jnp.where(nonzero, a / jnp.where(nonzero, b, 1), 0)


def bicgstab(matvec, b, x0, inv_diag, tol, maxiter):
    """Right-preconditioned BiCGSTAB (van der Vorst 1992) on pytrees.

    ``matvec``: x -> A x (any non-singular, possibly non-symmetric A); ``b``, ``x0``: right-hand
    side and initial guess, pytrees of the same structure; ``inv_diag``: the Jacobi
    preconditioner diag(A)⁻¹, same structure; ``tol``: relative tolerance on ‖b − A x‖₂ / ‖b‖₂;
    ``maxiter``: iteration cap (each iteration is two matvecs).

    The loop stops on the recursive residual; the returned residual is the true one,
    ‖b − A x‖/‖b‖ (one more matvec), which round-off keeps near eps·cond(A) at best.

    Returns ``(x, iterations, residual)``: the solution, the iterations taken (int32; = maxiter
    means not converged) and the true relative residual.
    """
    r0 = _map(lambda b, ax: b - ax, b, matvec(x0))
    b_norm = _norm(b)
    goal = tol * b_norm
    one = jnp.ones((), b_norm.dtype)
    zeros = _map(jnp.zeros_like, b)

    def cond(c):
        k, x, r, p, v, rho, alpha, omega, r_norm = c
        return (k < maxiter) & (r_norm > goal) & (rho != 0) & (omega != 0) & jnp.isfinite(r_norm)

    def body(c):
        k, x, r, p, v, rho, alpha, omega, _ = c
        rho_new = _dot(r0, r)
        beta = _div(rho_new, rho) * _div(alpha, omega)
        p = _map(lambda r, p, v: r + beta * (p - omega * v), r, p, v)
        y = _map(jnp.multiply, inv_diag, p)
        v = matvec(y)
        alpha = _div(rho_new, _dot(r0, v))
        x = _map(lambda x, y: x + alpha * y, x, y)
        s = _map(lambda r, v: r - alpha * v, r, v)
        half_done = _norm(s) <= goal
        z = _map(jnp.multiply, inv_diag, s)
        t = matvec(z)
        # Converged at the half step: take omega = 0 for the update but keep the loop's
        # breakdown test (omega != 0) from firing by reporting omega = 1.
        omega = jnp.where(half_done, 0.0, _div(_dot(t, s), _dot(t, t)))
        x = _map(lambda x, z: x + omega * z, x, z)
        r = _map(lambda s, t: s - omega * t, s, t)
        omega = jnp.where(half_done, one, omega)
        return k + 1, x, r, p, v, rho_new, alpha, omega, _norm(r)

    init = (jnp.zeros((), jnp.int32), x0, r0, zeros, zeros, one, one, one, _norm(r0))
    k, x, *_ = jax.lax.while_loop(cond, body, init)
    return x, k, _div(_norm(_map(jnp.subtract, b, matvec(x))), b_norm)


class ImplicitNewmark(eqx.Module):
    """Parameters of the implicit Newmark scheme and its Krylov solve.

    - ``tol``: BiCGSTAB stops at ‖r‖ ≤ tol·‖r₀‖, r₀ the out-of-balance force of the explicit
      predictor (see :func:`implicit_newmark_step`). The loop tests the recursive residual, so
      1e-8 also ends in float32 (2 iterations at 25 ns), where the true residual stalls at ~1e-7.
    - ``maxiter``: BiCGSTAB iteration cap per step.
    - ``alpha``: Newmark α (¼: average acceleration); ``delta``: Newmark δ (½).
      Unconditionally stable for δ ≥ ½ and α ≥ (δ + ½)²/4 (paper Eq. 39 states 0.5 ≤ δ ≤ 2α).
    """

    tol: float = 1e-8
    maxiter: int = 100
    alpha: float = 0.25
    delta: float = 0.5


def implicit_newmark_step(model, state: State, dt, scheme: ImplicitNewmark = ImplicitNewmark()):
    """One implicit Newmark step of size ``dt`` (s) for any model with the
    :class:`~jaxpd.model.Model` interface (dofs may be a pytree, e.g. XFEM's ``(u, a)``).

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
    - ``failed_step`` records the first step that is not :func:`~jaxpd.integrate.healthy`.

    Returns ``(state, iterations, residual)``: the new :class:`~jaxpd.integrate.State`, the
    BiCGSTAB iterations (int32; ``== scheme.maxiter`` means not converged) and the true
    relative residual ‖r₀ − K̃Δ‖/‖r₀‖ (0 when r₀ = 0).
    """
    alpha, delta = scheme.alpha, scheme.delta
    a1 = 1.0 / (alpha * dt * dt)
    history = state.bonds
    solve = _map(lambda free, inv: free * (inv > 0).astype(free.dtype), model.free, model.inverse_mass)
    predictor = _map(lambda s, free, u, v, a, vel: s * (u + dt * v + (0.5 * dt * dt) * a)
                     + (1 - free) * (u + dt * vel) + (free - s) * u,
                     solve, model.free, state.u, state.v, state.a, model.velocity)

    def matvec(x):
        kx = model.stiffness(x, history)
        return _map(lambda s, k, m, x: s * (k + a1 * m * x) + (1 - s) * x, solve, kx, model.mass, x)

    k_predictor = model.stiffness(predictor, history)
    r0 = _map(lambda s, f, k, m, a: s * (f - k - m * a), solve, model.load, k_predictor, model.mass, state.a)
    inv_diag = _map(lambda s, inv: s * inv / a1 + (1 - s), solve, model.inverse_mass)
    zeros = _map(jnp.zeros_like, r0)
    correction, iterations, residual = bicgstab(matvec, r0, zeros, inv_diag, scheme.tol, scheme.maxiter)

    u = _map(jnp.add, predictor, correction)
    acc = _map(lambda s, a, d: s * (a + a1 * d), solve, state.a, correction)
    vel = _map(lambda v, a0, a1_: v + dt * ((1 - delta) * a0 + delta * a1_), state.v, state.a, acc)
    _, history = model.internal_force(u, history)
    step = state.step + 1
    failed = jnp.where((state.failed_step < 0) & ~healthy(model, vel), step, state.failed_step)
    new = State(u=u, v=vel, a=acc, bonds=history, t=state.t + dt, step=step, failed_step=failed)
    return new, iterations, residual


@partial(jax.jit, static_argnames="n_steps")
def advance_implicit(model, state: State, dt, n_steps: int, scheme: ImplicitNewmark = ImplicitNewmark()):
    """Advance ``state`` by ``n_steps`` implicit Newmark steps of ``dt`` (s) in one ``lax.scan``.

    Returns ``(state, iterations, residuals)``: the final state and, per step, the BiCGSTAB
    iterations ``(n_steps,)`` int32 and true relative residuals ``(n_steps,)``. Check a step's
    convergence as iterations < ``scheme.maxiter`` and residual ≲ ``scheme.tol`` (or round-off;
    a rare BiCGSTAB breakdown stops early with a large residual).
    """

    def body(s, _):
        s, iterations, residual = implicit_newmark_step(model, s, dt, scheme)
        return s, (iterations, residual)

    state, (iterations, residuals) = jax.lax.scan(body, state, None, length=n_steps)
    return state, iterations, residuals
