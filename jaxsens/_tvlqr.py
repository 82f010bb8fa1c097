"""Time-varying LQR gains along a trajectory (the projection's regulator and the evaluation feedback).

For the linearization z' = A(t) z + B(t) v of the dynamics along xi = (x(t), u(t)) and weights
Q, R, P, the LQR gain is K(t) = R^{-1} B(t)' P(t), with the differential Riccati equation

    -P' = A' P + P A - P B R^{-1} B' P + Q,   P(T) = P_T,                        (continuous)

so that u = u(t) + K(t) (x(t) - x) tracks xi. `method="discrete"` (the default) solves the
discrete problem on the trajectory's grid, the dynamics' exact discretization z_{k+1} = A_k z_k
+ B_k v_k with v held over each interval and the weights' rectangle rule, Q dt_k and R dt_k
(not the exact integral of z' Q z over the interval), by the recursion of `_riccati`: it is
what the sample-and-hold loop really needs, costs one scan, and converges to the continuous
gains as the grid is refined (tested; about first order, slowest near T where a stiff P_T
meets the largest steps). `method="continuous"` integrates the equation above backwards with
diffrax (Tsit5, adaptive, stepping exactly onto the grid where the held control jumps).
"""

from typing import cast

import diffrax
import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
from jaxtyping import Array, Float

from ._cost import QuadraticCost
from ._integrate import RK4, DiscreteMap
from ._jit import jit
from ._linearize import linearize, metric_weights
from ._misc import NOMINAL_PART, TRAJECTORY_STATES, check_dynamics, check_square
from ._problem import Problem
from ._riccati import riccati
from ._trajectory import Trajectory


def _check_weights(dynamics, trajectory, Q, R, P=None, *args, **kwargs):
    """The weights' shapes, and where they are concrete their values (`QuadraticCost`'s checks)."""
    try:
        check_square("Q", Q, trajectory.n)
        check_square("R", R, trajectory.m)
    except ValueError as e:  # as a sensitivity solve's trajectory passed with the nominal weights
        raise ValueError(
            f"{e} (`trajectory` has {trajectory.n} states and {trajectory.m} controls; a "
            f"sensitivity-augmented one holds [x, vec(S)]: {NOMINAL_PART}.)"
        ) from None
    try:
        QuadraticCost(Q, R, P)
    except TypeError as e:  # as params passed in P's place
        raise TypeError(
            f"{e} (`tvlqr(dynamics, trajectory, Q, R, P=None, params=None)`: the dynamics' "
            f"parameters come after P; pass them as `params=...`.)"
        ) from None


@jit(prepare=_check_weights)
def tvlqr(
    dynamics,
    trajectory: Trajectory,
    Q,
    R,
    P=None,
    params=None,
    *,
    method: str = "discrete",
    solver=RK4(),
    substeps: int = 1,
    rtol: float = 1e-8,
    atol: float = 1e-8,
) -> Float[Array, "N m n"]:
    """Time-varying LQR gains K(t_k) along `trajectory` (see the module docstring).

    **Arguments:**

    - `dynamics`: `f(t, x, u, params)`.
    - `trajectory`: the `Trajectory` to linearize about.
    - `Q`, `R`, `P`: state, control and terminal weights ((n, n), (m, m), (n, n); P default 0).
    - `params`: the parameters of `dynamics`.
    - `method`: `"discrete"` or `"continuous"`.
    - `solver`, `substeps`: the integration of each interval (discrete method).
    - `rtol`, `atol`: the tolerances of the continuous Riccati integration.

    **Returns:** gains of shape (N, m, n), for the feedback `u = u*(t) + K(t) (x*(t) - x)`.

    **Raises:** `TypeError` for a weight that is not an array (as `params` passed in P's
    place); `ValueError` for weights of the wrong shape, dynamics that do not return the
    trajectory's state shape, an unknown `method`, and (where the weights are concrete) a
    non-positive-definite R or a Q or P that is not positive semidefinite. Weights traced under
    `jax.jit` or `jax.vmap` are not checked: there a bad R gives nan gains where the discrete
    recursion's control Hessian R dt + B' P B is not positive definite (the continuous
    method's where R is not), and that recursion's finite gains where it is (as it can be for
    R = 0 with a P that makes B' P B positive definite).
    """
    cost = QuadraticCost(Q, R, P)
    check_dynamics(dynamics, trajectory.ts[0], trajectory.xs[0], trajectory.us[0], params, TRAJECTORY_STATES)
    if method == "discrete":
        problem = Problem(dynamics, cost, trajectory.xs[0], trajectory.ts, params, solver=solver, substeps=substeps)
        lin = linearize(problem, trajectory)
        W, WP = metric_weights(problem, trajectory, "cost")
        K = riccati(lin.A, lin.B, W, WP)
        return -jnp.concatenate([K, K[-1:]])
    if method == "continuous" and isinstance(dynamics, DiscreteMap):
        raise ValueError(
            "`tvlqr(method='continuous')` integrates the differential Riccati equation, which a "
            "`DiscreteMap` does not have: pass `method='discrete'`."
        )
    if method == "continuous":
        return _continuous(dynamics, trajectory, cost, params, rtol, atol)
    raise ValueError(f"`method` must be 'discrete' or 'continuous', got {method!r}.")


def _continuous(dynamics, trajectory, cost, params, rtol, atol):
    Q, R, P_T = cost.Q, cost.R, cost.P
    factor = jsl.cho_factor(R, lower=True)

    def AB(t):
        x, u = trajectory.evaluate(t)
        return jax.jacfwd(dynamics, argnums=(1, 2))(t, x, u, params)

    def rhs(t, P, args):
        A, B = AB(t)
        PB = P @ B
        dP = -(A.T @ P + P @ A - PB @ jsl.cho_solve(factor, PB.T) + Q)
        return 0.5 * (dP + dP.T)

    ts = trajectory.ts
    controller = diffrax.ClipStepSizeController(diffrax.PIDController(rtol=rtol, atol=atol), jump_ts=ts)
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(rhs),
        diffrax.Tsit5(),
        t0=ts[-1],
        t1=ts[0],
        dt0=-(ts[-1] - ts[-2]),
        y0=P_T,
        saveat=diffrax.SaveAt(ts=ts[::-1]),
        stepsize_controller=controller,
        max_steps=100 * ts.shape[0],
    )
    Ps = cast(jax.Array, sol.ys)[::-1]  # saved at the grid, backwards
    Bs = jax.vmap(lambda t: AB(t)[1])(ts)
    return jax.vmap(lambda B, P: jsl.cho_solve(factor, B.T @ P))(Bs, Ps)
