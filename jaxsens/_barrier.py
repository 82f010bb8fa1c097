"""PRONTO's barrier method for constrained problems (Hauser and Saccon, CDC 2006).

Each constraint c_j(t, x, u) <= 0 enters the cost through a relaxed log barrier,

    l_eps(t, x, u) = l(t, x, u) + eps sum_j beta_delta(-c_j(t, x, u)),
    m_eps(x)       = m(x) + eps sum_j beta_delta(-c_j^x(T, x))     (state-only entries),

    beta_delta(z) = -log z                                  for z > delta,
                    1/2 ((z - 2 delta) / delta)^2 - 1/2 - log delta   for z <= delta,

which is twice continuously differentiable and finite everywhere, so that a guess that
violates the constraints still has a finite cost and gradient. `Barrier` solves a sequence of
such problems, eps shrinking by `shrink` per stage and delta by its square, each by the usual
PRONTO (any descent: Newton's model takes the barrier's exact Hessian) warm-started from the
last; its final stage's optimum is the solution, differentiated like any solve's.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._cost import AbstractCost


def relaxed_log_barrier(z, delta):
    """beta_delta(z): -log z above delta, its quadratic extension (matching value, slope and
    curvature at delta) below."""
    above = z > delta
    log_part = -jnp.log(jnp.where(above, z, delta))  # no log of z <= 0 in the branch not taken
    quadratic = 0.5 * ((z - 2.0 * delta) / delta) ** 2 - 0.5 - jnp.log(delta)
    return jnp.where(above, log_part, quadratic)


class BarrierCost(AbstractCost):
    """`base` plus `weight` times the relaxed log barrier of `constraints` (see the module
    docstring): in the running cost every entry of c, in the terminal cost the state-only
    entries at the final time `T`."""

    base: AbstractCost
    constraints: tuple
    params: object
    weight: Float[Array, ""]
    delta: Float[Array, ""]
    T: Float[Array, ""]

    def _barrier(self, c):
        return self.weight * jnp.sum(relaxed_log_barrier(-c, self.delta))

    def running(self, t, x, u):
        c = [jnp.ravel(k.values(t, x, u, self.params)) for k in self.constraints]
        return self.base.running(t, x, u) + self._barrier(jnp.concatenate(c))

    def terminal(self, x):
        c = [k.state_values(self.T, x, self.params) for k in self.constraints]
        c = [jnp.ravel(v) for v in c if v is not None]
        barrier = self._barrier(jnp.concatenate(c)) if c else 0.0
        return self.base.terminal(x) + barrier


class Barrier(eqx.Module):
    """How `pronto` solves a problem with constraints: PRONTO's barrier method.

    Stage i = 0 .. `stages`-1 minimizes the relaxed-barrier cost (the module docstring) with
    eps_i = `weight` shrink^i and delta_i = `delta` shrink^(2 i), from the last stage's solution
    (the first from the guess); every stage is a whole PRONTO solve with `pronto`'s descent,
    search, regulator, `max_steps` and `tol`. The barrier keeps an optimum of stage i strictly
    inside the constraints (by about eps_i over the constraint's multiplier nu), once delta_i
    is below eps_i / nu: delta shrinks faster than eps so that the last stages are pure log
    barriers (above delta the quadratic branch pushes back with a slope of at most
    2 eps / delta, and a constraint whose multiplier exceeds it ends violated). The last stage's
    optimum is within O(eps) of the constrained optimum in cost (for a convex problem, within
    the number of constraint entries times eps). The solution is the last
    stage's: its result code is that solve's, except that a successful one which ends with a
    constraint violated by more than `violation_tol` at a grid point is `RESULTS.infeasible`,
    never a violating "optimum". Its derivatives (`ImplicitAdjoint`) are those of the last stage's
    optimum; the earlier stages only warm-start it.

    **Arguments:**

    - `weight`: eps_0, the first stage's barrier weight, in the cost's units.
    - `delta`: delta_0, where the first stage's barrier turns quadratic, in the constraints'
      units (below it, an infeasible point still has a finite cost).
    - `shrink`: the factor on eps from one stage to the next (on delta its square), in (0, 1).
    - `stages`: how many solves.
    - `violation_tol`: the largest c at a grid point that still counts as feasible.
    """

    weight: float = 0.1
    delta: float = 0.1
    shrink: float = 0.1
    stages: int = eqx.field(static=True, default=6)
    violation_tol: float = 1e-6

    def __check_init__(self):
        for name in ("weight", "delta", "violation_tol"):
            if not getattr(self, name) > 0:
                raise ValueError(f"`Barrier({name}=...)` must be positive, got {getattr(self, name)!r}.")
        if not 0 < self.shrink < 1:
            raise ValueError(f"`Barrier(shrink=...)` must be in (0, 1), got {self.shrink!r}.")
        if not isinstance(self.stages, int) or self.stages < 1:
            raise ValueError(f"`Barrier(stages=...)` must be a positive int, got {self.stages!r}.")

    def relaxed(self, problem, weight, delta):
        """The unconstrained problem of one stage: `problem`'s cost with the barrier added."""
        cost = BarrierCost(problem.cost, tuple(problem.constraints), problem.params, weight, delta, problem.ts[-1])
        return eqx.tree_at(lambda p: (p.cost, p.constraints), problem, (cost, ()))

    def apply(self, solve, adjoint, problem, guess):
        """The stages: (the last solve's state, its relaxed problem, the iterations per stage)."""
        dtype = problem.ts.dtype
        factors = jnp.asarray(self.shrink, dtype) ** jnp.arange(self.stages, dtype=dtype)
        weights, deltas = self.weight * factors, self.delta * factors**2
        arrays, rest = eqx.partition(problem, eqx.is_inexact_array)
        held = eqx.combine(jax.lax.stop_gradient(arrays), rest)  # the early stages only warm-start

        def stage(trajectory, schedule):
            state = solve(self.relaxed(held, *schedule), trajectory, "lax")
            ok = jnp.isfinite(state.cost)
            trajectory = jax.tree.map(lambda new, old: jnp.where(ok, new, old), state.trajectory, trajectory)
            return trajectory, state.stats.iterations

        warm, iterations = jax.lax.scan(stage, guess, (weights[:-1], deltas[:-1]))
        last = self.relaxed(problem, weights[-1], deltas[-1])
        final = adjoint.apply(solve, last, warm)
        return final, last, jnp.concatenate([iterations, final.stats.iterations[None]])
