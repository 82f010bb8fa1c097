"""PRONTO's first-order descent direction in continuous time, integrated by diffrax.

`ContinuousFirstOrder`, the continuous-time variant of the first-order LQ problem of `_descent`:

    minimize   integral [ a' z + b' v + 1/2 [z; v]' W(t) [z; v] ] dt + p' z(T) + 1/2 z(T)' W_P z(T)
    subject to z' = A(t) z + B(t) v,  z(T0) = 0,

with A = f_x, B = f_u, a = l_x, b = l_u and the metric W = [[Q, N], [N', R]] (the cost's
Hessian of l, or the identity) along the trajectory (state interpolated linearly between the
grid points, control held). It is solved by the backward Riccati and affine ODEs

    -P' = A' P + P A + Q - (P B + N) R^{-1} (B' P + N'),             P(T) = W_P,
    -s' = A' s + a - (P B + N) R^{-1} (B' s + b),                      s(T) = p,

then v = -R^{-1} [(B' P + N') z + B' s + b] and the forward z ODE, all with diffrax (Tsit5, PID,
stepping onto the grid, where the held control jumps). The direction is sampled at the grid
(v_k = v(t_k)): it is the continuous problem's, so it differs from the exact discretization's
(`FirstOrder`) by O(dt), and it is no tangent of the discrete trajectories (z solves the
z ODE under v(t), not the discrete linearization under the held v_k). So it is mapped onto one
by the projection's derivative, DP(xi).zeta (`_projection.projection_derivative`): the line
search moves along P(xi + gamma zeta), whose slope at gamma = 0 is Dh(xi).DP(xi).zeta, and the
discrete problem's Dh(xi).zeta of the mapped direction is that slope exactly (without the map
the two differed, by 2.5% on a cart-pendulum at 81 points, and line searches failed). Near the
optimum the direction is mostly its O(dt) error, so it no longer decreases the discrete cost,
or too little for a step to pass Armijo's test: there the discrete step is taken instead, and
the solve stops on its decrement, at the discrete optimum.
"""

from typing import cast

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp

from ._descent import AbstractDescent, Direction, check_metric, checked_by_first_order
from ._linalg import cholesky_solve
from ._linearize import running_metric, terminal_metric
from ._projection import projection_derivative


class ContinuousFirstOrder(AbstractDescent):
    """The first-order step of the continuous-time LQ problem (the module docstring), solved by
    diffrax's Riccati, affine and z ODEs and mapped onto the discrete trajectories' tangents.

    It differs from the discrete step (`FirstOrder`) by O(dt), so near the optimum it no longer
    decreases the discrete cost, or too little for its line search: where its decrement falls
    below `tol`, and after its first failed line search, the step is the discrete one, and the
    solve stops on the discrete decrement, at the discrete problem's optimum.

    **Arguments:**

    - `metric`: `"cost"` or `"identity"`, as for `FirstOrder`.
    - `rtol`, `atol`: the ODE solves' tolerances.
    """

    metric: str = eqx.field(static=True, default="cost")
    rtol: float = eqx.field(static=True, default=1e-8)
    atol: float = eqx.field(static=True, default=1e-8)

    def __check_init__(self):
        check_metric("ContinuousFirstOrder", self.metric)

    def check(self, problem):
        if problem.discrete:
            raise ValueError(
                "`ContinuousFirstOrder` solves the continuous-time LQ problem, which a discrete-form "
                "problem (`DiscreteProblem`) does not have: pass `FirstOrder()`."
            )

    def init(self, problem, trajectory):
        return jnp.array(False)  # whether every later step is the discrete one

    def step(self, problem, iterate, discrete):
        discrete = discrete | iterate.fallback
        continuous = lambda: continuous_direction(problem, iterate, self.metric, self.rtol, self.atol)
        return checked_by_first_order(problem, iterate, continuous, discrete, self.metric)[0], discrete

    def max_retries(self, max_steps):
        return 1


def continuous_direction(problem, iterate, metric: str, rtol: float, atol: float) -> Direction:
    """The descent direction of the module docstring at `iterate`, on the grid."""
    trajectory, lin, gains = iterate.trajectory, iterate.linearization, iterate.gains
    n, m = trajectory.n, trajectory.m
    ts = trajectory.ts
    dynamics, cost, params = problem.dynamics, problem.cost, problem.params
    metric_at = running_metric(problem, metric, n, m)

    def data(t):
        """A, B, the metric blocks Q, N, R and the gradients a, b at time t."""
        x, u = trajectory.evaluate(t)
        A, B = jax.jacfwd(dynamics, argnums=(1, 2))(t, x, u, params)
        xu = jnp.concatenate([x, u])
        l = lambda xu: cost.running(t, xu[:n], xu[n:])
        g = jax.grad(l)(xu)
        W = metric_at(t, xu)
        return A, B, W[:n, :n], W[:n, n:], W[n:, n:], g[:n], g[n:]

    def feedback(d, P, s):
        """(gain K, feedforward kappa, ok) of v = K z + kappa, from the data d at one time."""
        A, B, Q, N, R, a, b = d
        rhs = jnp.concatenate([B.T @ P + N.T, (B.T @ s + b)[:, None]], axis=1)
        sol, ok = cholesky_solve(0.5 * (R + R.T), rhs)
        return -sol[:, :n], -sol[:, n], ok

    def backward(t, y, args):
        P, s = y
        d = data(t)
        A, B, Q, N, R, a, b = d
        K, kappa, _ = feedback(d, P, s)
        PBN = P @ B + N
        dP = -(A.T @ P + P @ A + Q + PBN @ K)
        ds = -(A.T @ s + a + PBN @ kappa)
        return 0.5 * (dP + dP.T), ds

    xT = trajectory.xs[-1]
    WP = terminal_metric(problem, metric, xT)
    controller = diffrax.ClipStepSizeController(diffrax.PIDController(rtol=rtol, atol=atol), jump_ts=ts)
    max_steps = 100 * ts.shape[0]
    back = diffrax.diffeqsolve(
        diffrax.ODETerm(backward),
        diffrax.Tsit5(),
        t0=ts[-1],
        t1=ts[0],
        dt0=-(ts[-1] - ts[-2]),
        y0=(WP, jax.grad(cost.terminal)(xT)),
        saveat=diffrax.SaveAt(dense=True),
        stepsize_controller=controller,
        max_steps=max_steps,
        throw=False,
    )

    def law(t, z):
        d = data(t)
        K, kappa, ok = feedback(d, *back.evaluate(t))
        return d, K @ z + kappa, ok

    def forward(t, z, args):
        (A, B, *_), v, _ = law(t, z)
        return A @ z + B @ v

    fwd = diffrax.diffeqsolve(
        diffrax.ODETerm(forward),
        diffrax.Tsit5(),
        t0=ts[0],
        t1=ts[-1],
        dt0=ts[1] - ts[0],
        y0=jnp.zeros(n, xT.dtype),
        saveat=diffrax.SaveAt(ts=ts),
        stepsize_controller=controller,
        max_steps=max_steps,
        throw=False,
    )
    zs = cast(jax.Array, fwd.ys)  # saved at `ts`
    _, v, ok = jax.vmap(law)(ts[:-1], zs[:-1])
    z, v = projection_derivative(lin, gains, zs, v)
    ok = jnp.all(ok) & (back.result == diffrax.RESULTS.successful) & (fwd.result == diffrax.RESULTS.successful)
    return Direction(z, v, ok, jnp.zeros((), z.dtype), jnp.array(False), gains)  # the feedback it was projected with
