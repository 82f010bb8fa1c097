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

(H_ux' kappa = K' h_u, as H_uu is symmetric) run in one backward pass (`lq_solve`; `riccati`
alone for gains). The affine recursion's operations are linear in the data and use the Riccati
recursion's values, so JAX's partial evaluation separates the two and transposes the affine part
for reverse-mode implicit differentiation, as long as the gain and the feedforward are solved
apart (one solve of the joint [H_ux, h_u] defeats that separation). One pass instead of two
(the second reusing the first's K and H_uu) takes the vehicle's 16-state LQ solve 7.2 instead
of 8.7-8.9 ms.
H_uu is factored by Cholesky (positive definite exactly when the LQ problem is convex in v along
the recursion; a failed factor is reported, not hidden). With q = r = p = 0 and
W = blkdiag(Q dt, R dt), W_P = P this is the time-varying LQR of `tvlqr`.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float

from ._linalg import cholesky_solve, mul


class LQSolution(eqx.Module):
    """The trajectory (z, v) that solves the discrete LQ problem, its feedback gains K_k
    (v_k = K_k z_k + kappa_k) and whether every factor of its Riccati recursion succeeded."""

    z: Float[Array, "N n"]
    v: Float[Array, "K m"]
    K: Float[Array, "K m n"]
    ok: Bool[Array, ""]


def _riccati_step(A, B, W, P):
    """One stage of the Riccati recursion from P = P_{k+1}: `(K, P_k, H_uu, ok)`."""
    n = A.shape[-1]
    PB = mul(P, B)
    H_uu = W[n:, n:] + mul(B.T, PB)  # symmetric; its factor reads the lower triangle
    H_ux = W[n:, :n] + mul(PB.T, A)
    sol, ok = cholesky_solve(H_uu, H_ux)
    K = -sol
    P_prev = W[:n, :n] + mul(A.T, mul(P, A)) + mul(H_ux.T, K)
    return K, 0.5 * (P_prev + P_prev.T), H_uu, ok


def riccati(A, B, W, WP):
    """The Riccati recursion of the module docstring.

    **Returns:** the gains K_k (not finite from a stage whose H_uu is not positive definite:
    its callers check the gains).
    """

    def back(P, stage):
        A, B, W = stage
        K, P_prev, _, _ = _riccati_step(A, B, W, P)
        return P_prev, K

    _, K = jax.lax.scan(back, WP, (A, B, W), reverse=True)
    return K


def lq_solve(A, B, W, WP, q, r, p, e=None, z0=None) -> LQSolution:
    """Solve the discrete LQ problem of the module docstring (backward passes, forward z)."""
    e = jnp.zeros(A.shape[:-1], A.dtype) if e is None else e
    z0 = jnp.zeros_like(p) if z0 is None else z0

    def back(carry, stage):
        P, s = carry
        A, B, W, q, r, e = stage
        s_e = s + mul(P, e)
        h_u = r + mul(B.T, s_e)
        K, P_prev, H_uu, ok = _riccati_step(A, B, W, P)
        kappa = -cholesky_solve(H_uu, h_u)[0]
        return (P_prev, q + mul(A.T, s_e) + mul(K.T, h_u)), (K, kappa, ok)

    _, (K, kappa, ok) = jax.lax.scan(back, (WP, p), (A, B, W, q, r, e), reverse=True)

    def forward(z, stage):
        A, B, K, kappa, e = stage
        v = mul(K, z) + kappa
        return mul(A, z) + mul(B, v) + e, (z, v)

    zN, (z, v) = jax.lax.scan(forward, z0, (A, B, K, kappa, e))
    return LQSolution(z=jnp.concatenate([z, zN[None]]), v=v, K=K, ok=jnp.all(ok))
