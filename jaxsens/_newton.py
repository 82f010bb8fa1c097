"""PRONTO's second-order step: the LQ descent problem weighted by the Lagrangian's Hessian.

With the costate lambda of the projection's closed loop (`_linearize.costate`), the Hessian of
the projected cost h o P at xi is that of the discrete Lagrangian,

    W_k = d^2/d(x_k, u_k)^2 [c_k + lambda_{k+1}' Phi_k(x_k, u_k)],   W_P = d^2 m / dx^2,

so the LQ problem of `_descent` with these weights gives Newton's step (`hessian="exact"`).
Where W is not positive definite along the Riccati recursion, the model is blended back towards
the first-order metric W_1: W_1 + tau (W - W_1), with the largest tau of `NEWTON_DAMPING` whose
recursion is positive definite and whose step decreases the cost (tau = 1 is Newton's step,
tau = 0 the first-order one).
"""

import equinox as eqx
import equinox.internal as eqxi
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float, Int

from ._descent import AbstractDescent, Direction, FirstOrder, check_metric, dh_zeta, lq_direction
from ._linearize import costate, lagrangian_weights, metric_weights
from ._misc import check_count, python_int

# The curvature fractions tau tried, largest first. A blended step converges only linearly,
# at a rate that grows with 1 - tau: on the vehicle's sensitivity problem (701 points, from the
# standard optimum's rollout), with 0.9 as the largest tau below 1, Newton's model stays
# indefinite for over 100 iterations and the solve takes 164; with 0.99 and 0.97 it takes 39.
NEWTON_DAMPING = (1.0, 0.99, 0.97, 0.9, 0.75, 0.5, 0.25, 0.1, 0.03, 0.0)


def damped_newton(iterate, first, second, forbid) -> Direction:
    """The step of the model W_1 + tau (W_2 - W_1) with the largest good tau (module docstring),
    `first` = (W_1, W_1P) and `second` = (W_2, W_2P); where `forbid` holds, tau = 0.

    Newton's step is tried alone (near a minimum, where its model is convex, one Riccati solve
    suffices); where it fails, the other candidates are solved at once (`jax.vmap`). Under
    `jax.vmap` of the solver Newton's step alone suffices when it does for every member.
    Differentiated through the iterations (`loop_kind="bounded"`), the candidates that fail hold
    nans and infs, which zero cotangents would still turn into nan gradients: there tau is chosen
    from all candidates without gradients and its step solved again.
    """
    lin = iterate.linearization
    taus = jnp.asarray(NEWTON_DAMPING, first[0].dtype)

    def solve(tau):
        W, WP = (a + tau * (b - a) for a, b in zip(first, second))
        direction = lq_direction(lin, W, WP, tau, tau == 0)
        dh = dh_zeta(lin, direction.z, direction.v)
        return direction, direction.ok & jnp.isfinite(dh) & (dh < 0) & ~forbid

    def first_good(good):  # the first good candidate; if none, the last (tau = 0), whose failure is reported
        return jnp.where(jnp.any(good), jnp.argmax(good), len(good) - 1)

    if iterate.loop_kind == "bounded":
        return solve(taus[first_good(jax.vmap(lambda tau: solve(tau)[1])(taus))])[0]

    newton, newton_good = solve(taus[0])

    def damped():
        directions, good = jax.vmap(solve)(taus[1:])
        j = first_good(good)
        # a member whose Newton step is good keeps it
        return jax.tree.map(lambda a, b: jnp.where(newton_good, a, b[j]), newton, directions)

    return jax.lax.cond(eqxi.unvmap_all(newton_good), lambda: newton, damped)


def newton_weights(problem, iterate, hessian: str):
    """Newton's weights (W_k, W_P): the Lagrangian's Hessian with the projection's costate."""
    lam = costate(iterate.linearization, iterate.gains)[1:]
    return lagrangian_weights(problem, iterate.trajectory, lam, hessian)


def after_first_order_steps(descent, problem, iterate, second_order) -> Direction:
    """`second_order()`, or the first-order step while fewer than `descent.first_order_steps`
    steps were taken."""
    if descent.first_order_steps == 0:
        return second_order()
    first = FirstOrder(descent.metric)
    return jax.lax.cond(
        iterate.step < descent.first_order_steps, lambda: first.step(problem, iterate, None)[0], second_order
    )


class _ReusedHessian(eqx.Module):
    """Newton's weights and the Newton iterations since they were computed (`hessian_every` > 1)."""

    W: Float[Array, "K d d"]
    WP: Float[Array, "n n"]
    age: Int[Array, ""]


class Newton(AbstractDescent):
    """Newton's step (`pronto(order=2)`), falling back towards the first-order step where its
    model is not positive definite (the module docstring; `Stats.curvature` records tau). Where
    the line search along a step with tau > 0 fails, the next pass takes the first-order step from
    the same iterate, and the solve ends with `line_search_failed` only where that one fails too.

    **Arguments:**

    - `hessian`: `"exact"` (the default: the discrete problem's own Hessian, so exact Newton
      steps and quadratic convergence) or `"sampled"` (continuous PRONTO's Hessian of
      l + lambda' f at the grid points, dt_k d^2/d(x, u)^2 [l + lambda_{k+1}' f]: no second
      derivatives through the integrator's stages, but linear convergence).
    - `hessian_every`: compute the Hessian at every this many Newton iterations and reuse it in
      between (the linearization, gradient and regulator stay fresh: Shamanskii's chord steps,
      superlinear near a minimum). It pays where the Hessian is most of an iteration (the
      vehicle's sensitivity problem); from cold starts it can take more iterations to worse minima.
    - `first_order_steps`: take this many first-order steps before the Newton ones.
    - `metric`: the first-order model it falls back to (`FirstOrder(metric=...)`).
    """

    hessian: str = eqx.field(static=True, default="exact")
    hessian_every: int = eqx.field(static=True, default=1, converter=python_int)
    first_order_steps: int = eqx.field(static=True, default=0, converter=python_int)
    metric: str = eqx.field(static=True, default="cost")

    def __check_init__(self):
        if self.hessian not in ("exact", "sampled"):
            raise ValueError(
                f"`Newton(hessian=...)` must be 'exact' or 'sampled', got {self.hessian!r} "
                "(for quasi-Newton blocks pass `descent=jaxsens.BFGS()`)."
            )
        check_count("Newton(hessian_every=...)", self.hessian_every, 1)
        check_count("Newton(first_order_steps=...)", self.first_order_steps, 0)
        check_metric("Newton", self.metric)

    def check(self, problem):
        if self.hessian == "sampled" and problem.discrete:
            raise ValueError(
                "`Newton(hessian='sampled')` samples the continuous-time Hessian of l + lambda' f, which "
                "a discrete-form problem (`DiscreteProblem`) does not have: pass `Newton()` (the exact one)."
            )

    def init(self, problem, trajectory):
        if self.hessian_every == 1:
            return None
        N, n, m = trajectory.xs.shape[0], trajectory.n, trajectory.m
        zeros = lambda *shape: jnp.zeros(shape, trajectory.xs.dtype)
        return _ReusedHessian(zeros(N - 1, n + m, n + m), zeros(n, n), jnp.array(self.hessian_every))

    def step(self, problem, iterate, state):
        second, state = self._weights(problem, iterate, state)

        def second_order():
            first = metric_weights(problem, iterate.trajectory, self.metric)
            weights = newton_weights(problem, iterate, self.hessian) if second is None else second
            return damped_newton(iterate, first, weights, iterate.fallback)

        return after_first_order_steps(self, problem, iterate, second_order), state

    def _weights(self, problem, iterate, state):
        """With `hessian_every` > 1, Newton's weights for this step (computed again where they
        are `hessian_every` Newton steps old; under `jax.vmap`, where any member's are) and the
        state after it; else None (computed in the step)."""
        if state is None:
            return None, None
        newton_step = iterate.step >= self.first_order_steps
        fresh = newton_step & (state.age >= self.hessian_every)
        new = jax.lax.cond(
            eqxi.unvmap_any(fresh), lambda: newton_weights(problem, iterate, self.hessian), lambda: (state.W, state.WP)
        )
        W, WP = (jnp.where(fresh, a, b) for a, b in zip(new, (state.W, state.WP)))
        age = jnp.where(fresh, 1, state.age + newton_step.astype(state.age.dtype))
        return (W, WP), _ReusedHessian(W, WP, age)
