"""Partitioned quasi-Newton weights for PRONTO's second-order model (`pronto(hessian="bfgs")`).

The discrete Lagrangian is a sum of one term per interval, L_k = c_k + lambda_{k+1}' Phi_k
in the stacked w_k = (x_k, u_k), so its Hessian is block diagonal: the weights W_k of the
second-order model (`_linearize`). Instead of computing each block (third derivatives of the
dynamics through the integrator on a sensitivity problem), a partitioned quasi-Newton method
(Griewank and Toint) keeps an estimate of each block and updates it from the change of its own
gradient between consecutive iterates w^- -> w,

    s_k = w_k - w_k^-,   y_k = grad L_k(w_k) - grad L_k(w_k^-)   (both with the current costate),

by Powell's damped BFGS update:

    r_k = theta_k y_k + (1 - theta_k) W_k s_k,
    theta_k = 1 if s_k' y_k >= 0.2 s_k' W_k s_k, else 0.8 s_k' W_k s_k / (s_k' W_k s_k - s_k' y_k),
    W_k <- W_k - (W_k s_k)(W_k s_k)' / (s_k' W_k s_k) + r_k r_k' / (s_k' r_k).

It meets the secant equation W_k s_k = r_k (= y_k where the pair has enough positive
curvature) and keeps a positive definite block positive definite (s_k' r_k >= 0.2 s_k' W_k s_k
> 0), so from positive definite first blocks the LQ model stays convex and its step a descent
direction; a block whose s_k' W_k s_k is not positive (s_k = 0, where the iterate did not move,
or s_k in the null space of a semidefinite first block) is kept. The blocks stay exactly
symmetric (each term is), and no pair is skipped for its size: a pair whose y_k is mostly
rounding misestimates its block (still positive definite), which can slow the solve but not
end it early (`pronto` stops on the first-order decrement). The price: the model is not the
Hessian, where the Lagrangian is indefinite it is a convex stand-in for it, and the
iterations converge superlinearly at best rather than quadratically.
"""

import jax.numpy as jnp
from jaxtyping import Array, Float


def damped_bfgs(W: Float[Array, "K d d"], s: Float[Array, "K d"], y: Float[Array, "K d"]) -> Float[Array, "K d d"]:
    """Each block W_k after Powell's damped BFGS update with the pair (s_k, y_k) (see the
    module docstring)."""
    Ws = jnp.einsum("kij,kj->ki", W, s)
    sWs = jnp.sum(s * Ws, axis=-1)
    sy = jnp.sum(s * y, axis=-1)
    update = sWs > 0
    sWs = jnp.where(update, sWs, 1.0)
    enough = sy >= 0.2 * sWs
    theta = jnp.where(enough, 1.0, 0.8 * sWs / jnp.where(enough, 1.0, sWs - sy))
    r = theta[:, None] * y + (1 - theta)[:, None] * Ws
    sr = jnp.where(update, jnp.sum(s * r, axis=-1), 1.0)
    outer = lambda a: a[:, :, None] * a[:, None, :]
    updated = W - outer(Ws) / sWs[:, None, None] + outer(r) / sr[:, None, None]
    return jnp.where(update[:, None, None], updated, W)
