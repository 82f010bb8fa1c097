"""A quasi-Newton descent: PRONTO's second-order model with BFGS estimates of its blocks (`BFGS`).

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

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._descent import AbstractDescent, check_metric, checked_by_first_order
from ._linearize import Linearization, costate, lagrangian_gradients, metric_weights, stacked
from ._misc import check_count, python_int
from ._newton import after_first_order_steps, damped_newton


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


class _Blocks(eqx.Module):
    """The blocks W_k, the stacked (x_k, u_k) of their last update and the linearization there."""

    W: Float[Array, "K d d"]
    xu: Float[Array, "K d"]
    linearization: Linearization


class BFGS(AbstractDescent):
    """The second-order step with each interval's block of the Lagrangian's Hessian estimated by
    the damped BFGS update of the module docstring: no second derivatives of the dynamics.

    The blocks start as the first-order metric's weights, so the first step is the first-order
    one, and take an update at every step after it. W_P is the terminal cost's Hessian. The
    model is convex where the first blocks are positive definite and W_P semidefinite (the
    paper's Q, R, P), so it needs no damping; convergence is superlinear at best. The blocks'
    decrement depends on them, and blocks that overstate the curvature would stop a solve that
    has not converged: where it falls below `tol` (and after a failed line search), the
    first-order step is taken instead and the blocks restart, so the solve stops on the
    first-order decrement. Derivatives of the solution (`ImplicitAdjoint`) still use the exact
    Hessian at the optimum. A method for warm starts where the exact Hessian is expensive (third
    derivatives of the dynamics, as on the vehicle's sensitivity problem); from cold starts it
    can end in worse minima than Newton's. Its steps can understate their length: pair it with
    `Armijo(max_step=...)`.

    **Arguments:**

    - `first_order_steps`: take this many first-order steps before the quasi-Newton ones.
    - `metric`: the first blocks and the first-order step (`FirstOrder(metric=...)`).
    """

    first_order_steps: int = eqx.field(static=True, default=0, converter=python_int)
    metric: str = eqx.field(static=True, default="cost")

    def __check_init__(self):
        check_count("BFGS(first_order_steps=...)", self.first_order_steps, 0)
        check_metric("BFGS", self.metric)

    def init(self, problem, trajectory):
        N, n, m = trajectory.xs.shape[0], trajectory.n, trajectory.m
        zeros = lambda *shape: jnp.zeros(shape, trajectory.xs.dtype)
        before = Linearization(
            A=zeros(N - 1, n, n), B=zeros(N - 1, n, m), q=zeros(N - 1, n), r=zeros(N - 1, m), p=zeros(n)
        )
        return _Blocks(zeros(N - 1, n + m, n + m), zeros(N - 1, n + m), before)

    def step(self, problem, iterate, state):
        first = metric_weights(problem, iterate.trajectory, self.metric)
        W1 = first[0]
        W, WP = self._update(problem, iterate, state, W1)

        def blocks_step():
            direction = damped_newton(iterate, first, (W, WP), iterate.fallback)
            # the first step, with the first blocks, is the first-order one
            return eqx.tree_at(lambda d: d.first_order, direction, direction.first_order | (iterate.step == 0))

        preferred = lambda: after_first_order_steps(self, problem, iterate, blocks_step)
        direction, replaced = checked_by_first_order(problem, iterate, preferred, iterate.fallback, self.metric)
        W = jnp.where(replaced, W1, W)  # the blocks restart where the first-order step replaced theirs
        return direction, _Blocks(W, stacked(iterate.trajectory), iterate.linearization)

    def _update(self, problem, iterate, before, W1):
        """The blocks for this step (W1 at the first) and W_P."""
        lin = iterate.linearization
        lam = costate(lin, iterate.gains)[1:]
        y = lagrangian_gradients(lin, lam) - lagrangian_gradients(before.linearization, lam)
        s = stacked(iterate.trajectory) - before.xu
        W = jnp.where(iterate.step > 0, damped_bfgs(before.W, s, y), W1)
        return W, jax.hessian(problem.cost.terminal)(iterate.trajectory.xs[-1])
