"""PRONTO's descent directions: the strategy that `pronto(descent=...)` takes, and its first-order step.

At each iterate xi, a descent returns a direction zeta = (z, v), a tangent of the feasible
trajectories (z_{k+1} = A_k z_k + B_k v_k, z_0 = 0), usually the solution of the LQ problem

    minimize   Dh(xi).zeta + 1/2 sum_k [z_k; v_k]' W_k [z_k; v_k] + 1/2 z_{N-1}' W_P z_{N-1}

(`_riccati`), with Dh(xi).zeta = sum_k (q_k' z_k + r_k' v_k) + p' z_{N-1} (`_linearize`). The
first-order step (`FirstOrder`, the paper's) weighs zeta by a fixed metric W: the cost's
curvature (equation (3): Q dt_k, R dt_k and P) or the identity. Newton's step (`Newton`) takes
the Hessian of the Lagrangian instead, `BFGS` an estimate of it, and `ContinuousFirstOrder`
solves the first-order problem in continuous time.

A descent of your own subclasses `AbstractDescent` with its `init` and `step`: `step` sees the
`Iterate` (the feasible trajectory, its linearization and projection gains) and the state
that `init` made and earlier steps updated, and returns a `Direction` and the next state.
"""

import abc

import equinox as eqx
import equinox.internal as eqxi
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from ._linearize import Linearization, metric_weights
from ._riccati import lq_solve
from ._trajectory import Trajectory


class Iterate(eqx.Module):
    """What a descent sees at one iteration of `pronto`.

    **Fields:**

    - `trajectory`: the feasible iterate xi_i.
    - `linearization`: its discrete linearization (A_k, B_k, q_k, r_k, p; `_linearize`).
    - `gains`: the projection regulator K_r along it, shape (N, m, n).
    - `step`: the number of accepted steps before this one (0 at the first step).
    - `fallback`: the line search along this iterate's last direction failed, and that direction
      was not the first-order step: the solve continues only if this one is
      (`Direction.first_order`).
    - `tol`: the solve's tolerance on -Dh(xi).zeta.
    - `loop_kind`: `"lax"`, or `"bounded"` where the solve is differentiated through its
      iterations (`UnrolledAdjoint`): a descent must then take no branch whose unused side holds
      nans, which zero cotangents would still turn into nan gradients.
    """

    trajectory: Trajectory
    linearization: Linearization
    gains: Float[Array, "N m n"]
    step: Int[Array, ""]
    fallback: Bool[Array, ""]
    tol: Float[Array, ""]
    loop_kind: str = eqx.field(static=True, default="lax")


class Direction(eqx.Module):
    """A descent direction zeta = (z, v) on the grid, as a descent returns it.

    **Fields:**

    - `z`: (N, n), the states' perturbation, z_0 = 0.
    - `v`: (N - 1, m), the controls' perturbation on each interval.
    - `ok`: whether its Riccati recursion succeeded (where not, the solve ends with
      `RESULTS.riccati_failed`).
    - `curvature`: the fraction tau of the Lagrangian's curvature in its model (0 for a
      first-order model, 1 for Newton's; `Stats.curvature` records it).
    - `first_order`: whether it is the discrete first-order step. A failed line search along any
      other direction is followed by a pass that has `Iterate.fallback`; along this one, the solve
      ends with `RESULTS.line_search_failed`.
    - `gains`: the feedback of the LQ problem it solves, (N, m, n) in the projection's convention
      (v_k = -gains_k z_k + kappa_k), for `Regulator(projection="descent")`; None for a direction
      that solves none.
    """

    z: Float[Array, "N n"]
    v: Float[Array, "K m"]
    ok: Bool[Array, ""]
    curvature: Float[Array, ""]
    first_order: Bool[Array, ""]
    gains: Float[Array, "N m n"] | None = None


class AbstractDescent(eqx.Module):
    """The descent direction of `pronto` (see the module docstring), with a state of its own
    between iterations (None where it keeps none)."""

    @abc.abstractmethod
    def init(self, problem, trajectory: Trajectory):
        """The state before the first step, from the problem and the guess (a curve of the
        problem's shapes and dtype)."""

    @abc.abstractmethod
    def step(self, problem, iterate: Iterate, state) -> tuple[Direction, object]:
        """The direction at `iterate`, and the state after it (of the structure `init` made)."""

    def check(self, problem):
        """Raise `ValueError` where the descent cannot apply to `problem` (by default, none)."""

    def max_retries(self, max_steps: int) -> int:
        """The most passes of a solve of `max_steps` steps that can follow a failed line search
        without a step (those of directions that are not `first_order`): the bound of the
        solve's loop, beyond its `max_steps` steps and the guess's projection."""
        return max_steps


def dh_zeta(linearization: Linearization, z, v) -> Float[Array, ""]:
    """Dh(xi).zeta = sum_k (q_k' z_k + r_k' v_k) + p' z_{N-1}."""
    lin = linearization
    return jnp.sum(lin.q * z[:-1]) + jnp.sum(lin.r * v) + lin.p @ z[-1]


def lq_direction(linearization: Linearization, W, WP, curvature, first_order) -> Direction:
    """The direction that solves the LQ problem of the module docstring with weights (W, WP)."""
    lin = linearization
    lq = lq_solve(lin.A, lin.B, W, WP, lin.q, lin.r, lin.p)
    gains = -jnp.concatenate([lq.K, lq.K[-1:]])
    return Direction(lq.z, lq.v, lq.ok, jnp.asarray(curvature, W.dtype), jnp.asarray(first_order), gains)


def zero_direction(linearization: Linearization, gains=None) -> Direction:
    """The zero direction (a line search along it projects the current curve), with `gains` (by
    default zeros, as `lq_direction`'s to stand in for one in a `lax.cond`)."""
    K, n, m = linearization.B.shape
    dtype = linearization.A.dtype
    zero = jnp.zeros((), dtype)
    gains = jnp.zeros((K + 1, m, n), dtype) if gains is None else gains
    return Direction(
        jnp.zeros((K + 1, n), dtype), jnp.zeros((K, m), dtype), jnp.array(True), zero, jnp.array(False), gains
    )


def check_metric(owner: str, metric: str):
    """Raise `ValueError` unless `metric` is "cost" or "identity"."""
    if metric not in ("cost", "identity"):
        raise ValueError(f"`{owner}(metric=...)` must be 'cost' or 'identity', got {metric!r}.")


class FirstOrder(AbstractDescent):
    """The first-order step (the paper's, `pronto(order=1)`): the LQ problem with a fixed metric.

    **Arguments:**

    - `metric`: `"cost"` (the default: the cost's curvature d^2 l / d(x, u)^2 dt_k and
      d^2 m / dx^2, for `QuadraticCost` its Q dt_k, R dt_k and P; for a cost that is not
      `convex`, shifted to semidefinite where it is not, see `AbstractCost`) or `"identity"`
      (W_k = dt_k I, W_P = I).
    """

    metric: str = eqx.field(static=True, default="cost")

    def __check_init__(self):
        check_metric("FirstOrder", self.metric)

    def init(self, problem, trajectory):
        return None

    def step(self, problem, iterate, state):
        W, WP = metric_weights(problem, iterate.trajectory, self.metric)
        return lq_direction(iterate.linearization, W, WP, 0.0, True), state

    def max_retries(self, max_steps):
        return 0


def checked_by_first_order(problem, iterate, preferred, fallback, metric):
    """`preferred()` (a `Direction`), replaced by the first-order step (`FirstOrder(metric)`)
    where `fallback` holds or its decrement -Dh.zeta is below `tol`, and where it was replaced.

    For a direction whose decrement is not the discrete problem's first-order test (the
    continuous direction, near the optimum mostly its O(dt) error; BFGS's, which depends on its
    blocks): so the solve stops on the first-order decrement, at the discrete problem's optimum.
    Under `jax.vmap` of the solver each direction is computed where any member needs it.
    """
    lin = iterate.linearization
    direction = jax.lax.cond(eqxi.unvmap_all(fallback), lambda: zero_direction(lin), preferred)
    replaced = fallback | (-dh_zeta(lin, direction.z, direction.v) < iterate.tol)
    first = jax.lax.cond(
        eqxi.unvmap_any(replaced), lambda: FirstOrder(metric).step(problem, iterate, None)[0], lambda: direction
    )
    direction = jax.tree.map(lambda a, b: jnp.where(replaced, a, b), first, direction)
    return direction, replaced
