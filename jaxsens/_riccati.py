"""Riccati recursions: the LQ subproblems of PRONTO, time-varying LQR gains, and the tangent
problem of implicit differentiation.

The discrete LQ problem on the grid (the exact discretization of the continuous one, see
`_linearize`) is

    minimize   sum_k [ q_k' z_k + r_k' v_k + 1/2 [z_k; v_k]' W_k [z_k; v_k] ]
               + p' z_{N-1} + 1/2 z_{N-1}' W_P z_{N-1}
    subject to z_{k+1} = A_k z_k + B_k v_k + e_k,  z_0 = z0

(PRONTO's descent direction has e = 0 and z0 = 0). Its solution is v_k = K_k z_k + kappa_k,
with the cost-to-go 1/2 z' P_k z + s_k' z + const. The quadratic part does not depend on the
data (q, r, p, e, z0): the backward Riccati recursion (P_{N-1} = W_P)

    H_uu = W_uu + B' P B,   H_ux = W_ux + B' P A,   K = -H_uu^{-1} H_ux,
    P <- W_xx + A' P A + H_ux' K,

and the affine recursion (s_{N-1} = p), linear in the data,

    h_u = r + B' (s + P e),   kappa = -H_uu^{-1} h_u,   s <- q + A' (s + P e) + K' h_u

(H_ux' kappa = K' h_u, as H_uu is symmetric), are separate passes (`riccati`, `affine`), so
that the map from the data to (z, v) is linear in the eyes of JAX too, and can be transposed
for reverse-mode implicit differentiation. The affine pass takes K and H_uu from the Riccati
pass rather than forming B' P B and B' P A again (the vehicle's 16-state LQ solve: 7.4 against
9.5 ms, `benchmarks/README.md`, section 5).
H_uu is factored by Cholesky (positive definite exactly when the LQ problem is convex in v along
the recursion; a failed factor is reported, not hidden). With q = r = p = 0 and
W = blkdiag(Q dt, R dt), W_P = P this is the time-varying LQR of `tvlqr`.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from ._linalg import cholesky_solve


class LQSolution(eqx.Module):
    """The solution v = K z + kappa of the discrete LQ problem, and its trajectory (z, v)."""

    K: Float[Array, "K m n"]
    kappa: Float[Array, "K m"]
    z: Float[Array, "N n"]
    v: Float[Array, "K m"]
    ok: Bool[Array, ""]


def _stage_hessians(A, B, W, P):
    n = A.shape[-1]
    PB = P @ B
    H_uu = W[n:, n:] + B.T @ PB
    return 0.5 * (H_uu + H_uu.T), W[n:, :n] + PB.T @ A


def riccati(A, B, W, WP):
    """The Riccati recursion of the module docstring.

    **Returns:** `(K, P_next, H_uu, ok)`: the gains K_k, the cost-to-go Hessians P_{k+1} and
    the control Hessians H_uu that each stage used, and whether every H_uu was positive definite.
    """
    n = A.shape[-1]

    def back(P, stage):
        A, B, W = stage
        H_uu, H_ux = _stage_hessians(A, B, W, P)
        sol, ok = cholesky_solve(H_uu, H_ux)
        K = -sol
        P_prev = W[:n, :n] + A.T @ P @ A + H_ux.T @ K
        return 0.5 * (P_prev + P_prev.T), (K, P, H_uu, ok)

    _, (K, P_next, H_uu, ok) = jax.lax.scan(back, WP, (A, B, W), reverse=True)
    return K, P_next, H_uu, jnp.all(ok)


def affine(A, B, K, P_next, H_uu, q, r, p, e):
    """The affine recursion of the module docstring, with the Riccati pass's K, P_{k+1} and
    H_uu: the feedforward terms kappa_k."""

    def back(s, stage):
        A, B, K, P, H_uu, q, r, e = stage
        s_e = s + P @ e
        h_u = r + B.T @ s_e
        return q + A.T @ s_e + K.T @ h_u, -cholesky_solve(H_uu, h_u)[0]

    _, kappa = jax.lax.scan(back, p, (A, B, K, P_next, H_uu, q, r, e), reverse=True)
    return kappa


def lq_solve(A, B, W, WP, q, r, p, e=None, z0=None) -> LQSolution:
    """Solve the discrete LQ problem of the module docstring (backward passes, forward z)."""
    e = jnp.zeros(A.shape[:-1], A.dtype) if e is None else e
    z0 = jnp.zeros_like(p) if z0 is None else z0
    K, P_next, H_uu, ok = riccati(A, B, W, WP)
    kappa = affine(A, B, K, P_next, H_uu, q, r, p, e)

    def forward(z, stage):
        A, B, K, kappa, e = stage
        v = K @ z + kappa
        return A @ z + B @ v + e, (z, v)

    zN, (z, v) = jax.lax.scan(forward, z0, (A, B, K, kappa, e))
    return LQSolution(K=K, kappa=kappa, z=jnp.concatenate([z, zN[None]]), v=v, ok=ok)
