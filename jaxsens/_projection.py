"""The projection operator of PRONTO (`docs/method.md`).

Given any curve (alpha, mu) on the grid and regulator gains K_r, the projection is the feasible
trajectory of the closed loop

    u_k = mu_k + K_r,k (alpha_k - x_k),   (x_{k+1}, c_k) = Phi_k(x_k, u_k),   x_0 = x0,

(the control held over each interval, see `Trajectory`), together with its cost
h = sum_k c_k + m(x_{N-1}). A feasible (alpha, mu) is its own projection, and a trajectory that
comes out of it is exactly one the dynamics produce: every PRONTO iterate is feasible.
"""

import jax
import jax.numpy as jnp

from ._integrate import interval_flow
from ._trajectory import Trajectory


def closed_loop(dynamics, solver, substeps, ts, x0, alpha, mu, gains, params, running=None, *, state_as_tuple=False):
    """Simulate u_k = mu_k + gains_k (alpha_k - x_k) on the grid `ts`.

    `state_as_tuple`: carry the state through the loop as a tuple of its n components instead
    of one array. Under `jax.vmap` (a sweep of rollouts, `rollout`) each component is then a
    contiguous batch, where a (B, n) array makes every evaluation of the dynamics read and
    write strided columns: 1000 rollouts of the vehicle run 1.2-1.4x faster. Unbatched (PRONTO's
    projections) the array is faster: the vehicle's 16-state projection takes 4.8 against 9.6
    ms alone, and the BFGS sensitivity solve 1.03-1.06x less time.

    **Returns:** `(trajectory, c)`: the feasible `Trajectory` and the running cost of each
    interval (zeros if `running` is None).
    """
    split, join = (tuple, jnp.stack) if state_as_tuple else (lambda x: x, lambda x: x)

    def step(x, stage):
        k, t0, t1, a, m, K = stage
        x = join(x)
        u = m + K @ (a - x)
        x_next, c = interval_flow(dynamics, solver, substeps, k, t0, t1, x, u, params, running)
        return split(x_next), (x, u, c)

    stages = (jnp.arange(ts.shape[0] - 1), ts[:-1], ts[1:], alpha[:-1], mu[:-1], gains[:-1])
    x_last, (xs, us, c) = jax.lax.scan(step, split(x0), stages)
    xs = jnp.concatenate([xs, join(x_last)[None]])
    us = jnp.concatenate([us, us[-1:]])
    return Trajectory(ts, xs, us), c


def projection(problem, alpha, mu, gains):
    """P(alpha, mu) for `problem`: the feasible trajectory and its cost h."""
    trajectory, c = closed_loop(
        problem.dynamics,
        problem.solver,
        problem.substeps,
        problem.ts,
        problem.x0,
        alpha,
        mu,
        gains,
        problem.params,
        running=problem.cost.running,
    )
    return trajectory, jnp.sum(c) + problem.cost.terminal(trajectory.xs[-1])


def projection_derivative(lin, gains, z, v):
    """DP(xi).zeta, the projection's derivative along a perturbation zeta = (z, v) of the curve:
    the linear closed loop

        v~_k = v_k + K_k (z_k - z~_k),   z~_{k+1} = A_k z~_k + B_k v~_k,   z~_0 = 0,

    with `lin`'s (A_k, B_k) (the discrete linearization along xi) and the regulator's `gains`
    K_k. Its image (z~, v~) is a tangent of the feasible trajectories, of which it is a
    projection: a tangent (z_{k+1} = A_k z_k + B_k v_k, z_0 = 0) is its own image."""

    def step(z_tilde, interval):
        A, B, K, z_k, v_k = interval
        v_tilde = v_k + K @ (z_k - z_tilde)
        return A @ z_tilde + B @ v_tilde, (z_tilde, v_tilde)

    last, (z_tilde, v_tilde) = jax.lax.scan(step, jnp.zeros_like(z[0]), (lin.A, lin.B, gains[:-1], z[:-1], v))
    return jnp.concatenate([z_tilde, last[None]]), v_tilde
