"""Riccati recursions: the LQ subproblems of PRONTO and time-varying LQR gains.

The discrete LQ problem on the grid (the exact discretization of the continuous one, see
`_linearize`) is

    minimize   sum_k [ q_k' z_k + r_k' v_k + 1/2 [z_k; v_k]' W_k [z_k; v_k] ]
               + p' z_{N-1} + 1/2 z_{N-1}' W_P z_{N-1}
    subject to z_{k+1} = A_k z_k + B_k v_k,  z_0 = 0.

Its solution is v_k = K_k z_k + kappa_k, with the backward Riccati recursion (P_{N-1} = W_P,
s_{N-1} = p)

    H_uu = W_uu + B' P B,   H_ux = W_ux + B' P A,   h_u = r + B' s,
    K = -H_uu^{-1} H_ux,    kappa = -H_uu^{-1} h_u,
    P <- W_xx + A' P A + H_ux' K,   s <- q + A' s + H_ux' kappa,

solved with a Cholesky factor of H_uu (positive definite exactly when the LQ problem is convex in
v along the recursion; a failed factor is reported, not hidden). With q = r = p = 0 and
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


def riccati(A, B, W, WP, q=None, r=None, p=None):
    """The backward recursion of the module docstring: returns (K, kappa, ok)."""
    n, m = B.shape[-2:]
    q = jnp.zeros(A.shape[:-1], A.dtype) if q is None else q
    r = jnp.zeros(B.shape[:1] + (m,), B.dtype) if r is None else r
    p = jnp.zeros(n, A.dtype) if p is None else p

    def back(carry, stage):
        P, s = carry
        A, B, W, q, r = stage
        PA, PB = P @ A, P @ B
        H_uu = W[n:, n:] + B.T @ PB
        H_ux = W[n:, :n] + PB.T @ A
        h_u = r + B.T @ s
        sol, ok = cholesky_solve(0.5 * (H_uu + H_uu.T), jnp.concatenate([H_ux, h_u[:, None]], axis=1))
        K, kappa = -sol[:, :n], -sol[:, n]
        P = W[:n, :n] + A.T @ PA + H_ux.T @ K
        s = q + A.T @ s + H_ux.T @ kappa
        return (0.5 * (P + P.T), s), (K, kappa, ok)

    _, (K, kappa, ok) = jax.lax.scan(back, (WP, p), (A, B, W, q, r), reverse=True)
    return K, kappa, jnp.all(ok)


def lq_solve(A, B, W, WP, q, r, p) -> LQSolution:
    """Solve the discrete LQ problem of the module docstring (backward Riccati, forward z)."""
    K, kappa, ok = riccati(A, B, W, WP, q, r, p)

    def forward(z, stage):
        A, B, K, kappa = stage
        v = K @ z + kappa
        return A @ z + B @ v, (z, v)

    zN, (z, v) = jax.lax.scan(forward, jnp.zeros_like(p), (A, B, K, kappa))
    return LQSolution(K=K, kappa=kappa, z=jnp.concatenate([z, zN[None]]), v=v, ok=ok)
