"""Matrix-free right-preconditioned BiCGSTAB on dof pytrees, run inside jit, scan and vmap.

Kept rather than ``lineax.BiCGStab`` or ``jax.scipy.sparse.linalg.bicgstab``: see
docs/architecture.md ("Krylov solve") for the measurement that decided it.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxpd.model import tree_apply as _map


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


