"""The projection regulator: the time-varying LQR gain K_r of PRONTO's projection operator.

The projection maps a curve (alpha, mu) to the feasible trajectory of u = mu + K_r (alpha - x)
(`_projection`). K_r solves the LQ regulator problem along the current trajectory,

    minimize  sum_k 1/2 [z_k; v_k]' W_k [z_k; v_k] + 1/2 z_{N-1}' W_P z_{N-1},
    subject to z_{k+1} = A_k z_k + B_k v_k,

by the Riccati recursion of `_riccati` (W_k = dt_k blkdiag(Q_r, R_r), W_P = P_r), or by the
differential Riccati equation (`tvlqr(method="continuous")`).
"""

from typing import Any

import equinox as eqx
import jax.numpy as jnp
import jax.scipy.linalg as jsl

from ._continuous_descent import ContinuousFirstOrder
from ._linearize import linearize, metric_weights
from ._misc import check_positive_definite, check_positive_semidefinite, check_square
from ._riccati import riccati
from ._trajectory import Trajectory
from ._tvlqr import tvlqr


class Regulator(eqx.Module):
    """The projection's time-varying LQR weights: u = mu + K_r (alpha - x).

    By default (`Q = R = None`) the cost's curvature: d^2 l / d(x, u)^2 along the trajectory
    (for the paper's quadratic cost, its Q and R) and d^2 m / dx^2 (its P), shifted to
    semidefinite where a cost that is not `convex` has it indefinite (`AbstractCost`). Or give both:

    - `Q`: (n, n), `R`: (m, m), and optionally `P`: (n, n) (default zero).
    - `method`: `"discrete"` (the exact discretization's Riccati recursion) or `"continuous"`
      (the differential Riccati equation integrated by diffrax, `tvlqr(method="continuous")`;
      needs `Q` and `R`).
    - `projection`: the gains that project the line search's trials after the guess's own
      projection. `"regulator"` (the default, PRONTO's): these weights' TV-LQR along each
      iterate. `"descent"`: the feedback of the descent's own LQ problem at the iterate, as
      DDP's forward pass uses it, so an iteration runs one Riccati recursion instead of two
      (with `FirstOrder()` and the default weights the two have the same gains). Newton's
      costate then takes the gains of the last projection. These weights still project the
      guess and give `Solution.gains`, computed once along the solution. Not for
      `ContinuousFirstOrder`, which solves no discrete LQ problem.

    Concrete weights are checked here (R positive definite, Q and P semidefinite). Traced ones
    (a `Regulator` built inside `jax.jit` or `jax.vmap`) cannot be: the solve then ends with
    `RESULTS.regulator_failed` where the discrete recursion's control Hessian R dt + B' P B is
    not positive definite (the continuous method's where R is not), and runs with that
    recursion's gains where it is (as it can be for R = 0: a valid projection, but not the
    regulator asked for).
    """

    Q: Any = None
    R: Any = None
    P: Any = None
    method: str = eqx.field(static=True, default="discrete")
    projection: str = eqx.field(static=True, default="regulator")

    def __check_init__(self):
        if self.projection not in ("regulator", "descent"):
            raise ValueError(f"`Regulator(projection=...)` must be 'regulator' or 'descent', got {self.projection!r}.")
        if (self.Q is None) != (self.R is None):
            raise ValueError("`Regulator` takes both `Q` and `R`, or neither (the cost's curvature).")
        if self.method not in ("discrete", "continuous"):
            raise ValueError(f"`Regulator(method=...)` must be 'discrete' or 'continuous', got {self.method!r}.")
        if self.method == "continuous" and self.Q is None:
            raise ValueError("`Regulator(method='continuous')` needs explicit `Q` and `R`.")
        if self.P is not None and self.Q is None:
            raise ValueError(
                "`Regulator(P=...)` goes with explicit `Q` and `R` (without them the cost's curvature is used)."
            )
        if self.Q is not None:
            check_square("Regulator(Q=...)", self.Q)
            check_square("Regulator(R=...)", self.R)
            check_positive_definite("Regulator(R=...)", self.R)
            check_positive_semidefinite("Regulator(Q=...)", self.Q)
            if self.P is not None:
                check_square("Regulator(P=...)", self.P, jnp.shape(self.Q)[0])
                check_positive_semidefinite("Regulator(P=...)", self.P)

    def check(self, problem, m: int):
        """Raise `ValueError` unless the weights fit the problem's states and m controls, and the
        method its form."""
        if self.method == "continuous" and problem.discrete:
            raise ValueError(
                "`Regulator(method='continuous')` integrates the differential Riccati equation, which "
                "a discrete-form problem does not have: pass `Regulator(Q, R)` (the discrete recursion)."
            )
        n = problem.n
        if self.Q is not None:
            for name, w, dim in (("Q", self.Q, n), ("R", self.R, m), ("P", self.P, n)):
                if w is not None:
                    check_square(f"Regulator({name}=...)", w, dim)

    def projecting(self, descent, direction, gains):
        """The gains that project the trials along `direction` (the descent's step at an iterate
        where the regulator's are `gains`): those, or with `projection="descent"` the
        direction's own. Raises `ValueError` for a descent that has none to give."""
        if self.projection == "regulator":
            return gains
        if isinstance(descent, ContinuousFirstOrder):
            raise ValueError(
                "`Regulator(projection='descent')` projects with the gains of the descent's discrete LQ "
                "problem, and `ContinuousFirstOrder` solves a continuous one: use the default "
                "`Regulator()` with it, or `FirstOrder()`."
            )
        if direction.gains is None:
            raise ValueError(
                f"`Regulator(projection='descent')` projects with the descent's LQ gains, and "
                f"`{type(descent).__name__}`'s directions carry none (`Direction.gains`): use "
                "the default `Regulator()`, or set the gains in your descent's directions."
            )
        return direction.gains

    def weights(self, problem, trajectory):
        """The regulator's LQ weights (W_k on (x, u), W_P) along `trajectory`."""
        if self.Q is None:
            return metric_weights(problem, trajectory, "cost")
        dtype = trajectory.xs.dtype  # integer or other-precision weights join the problem's dtype
        Q, R = jnp.asarray(self.Q, dtype), jnp.asarray(self.R, dtype)
        P = jnp.zeros_like(Q) if self.P is None else jnp.asarray(self.P, dtype)
        dt = problem.stage_weights[:, None, None]
        return dt * jsl.block_diag(Q, R), P

    def gains(self, problem, trajectory, linearization):
        """K_r along `trajectory` (linearized as `linearization`), shape (N, m, n)."""
        if self.method == "continuous":
            return tvlqr(problem.dynamics, trajectory, self.Q, self.R, self.P, problem.params, method="continuous")
        W, WP = self.weights(problem, trajectory)
        K = riccati(linearization.A, linearization.B, W, WP)
        return -jnp.concatenate([K, K[-1:]])

    def gains_along(self, problem, xs, us):
        """K_r along the trajectory (xs, us) on the problem's grid, linearized here."""
        trajectory = Trajectory(problem.ts, xs, us)
        return self.gains(problem, trajectory, linearize(problem, trajectory))
