"""How `pronto` is differentiated: implicitly at the optimum, or through its iterations.

At a local minimum xi* of the discrete problem (the one `pronto` solves, see `_linearize`)
with parameters theta (everything in the `Problem` that is a floating-point array: dynamics
parameters, x0, cost weights, the reference), the conditions of optimality

    x_{k+1} = Phi_k(x_k, u_k; theta),   x_0 = x0(theta),
    d/d(x_k, u_k) [c_k + lambda_{k+1}' Phi_k] = (lambda_k, 0),   lambda_{N-1} = grad m(x_{N-1})

hold. Differentiating them in a direction dtheta gives the tangent (z, v) = dxi*/dtheta dtheta as
the solution of an LQ problem of the form of `_riccati`:

    minimize   sum_k [ w_k' [z_k; v_k] + 1/2 [z_k; v_k]' W_k [z_k; v_k] ]
               + w_P' z_{N-1} + 1/2 z_{N-1}' W_P z_{N-1}
    subject to z_{k+1} = A_k z_k + B_k v_k + e_k,   z_0 = dx0,

with W_k the Hessian of the discrete Lagrangian (`Newton(hessian="exact")`'s model), and the
data w_k, w_P, e_k, dx0 the derivatives along dtheta of the conditions above at fixed (xi*,
lambda): one `jax.jvp`. The tangent is linear in the data, so JAX transposes it for reverse
mode: `jax.grad`, `jax.jacfwd` and `jax.vjp` of any function of the `Solution` all work, at
the cost of one LQ solve per direction (no iterations are stored). It is the derivative of
the local minimum that was found: exact up to the solve's tolerance if it converged, and
meaningless if it did not (check `Solution.result`). Its Riccati recursion needs W_k positive
definite along it, as at a minimum that the second-order conditions confirm; at a stationary
point where they fail (a saddle, where a first-order or BFGS solve can stop; in float32 also a
minimum whose curvature its rounding does not resolve) the tangent LQ problem has no solution:
the differentiated solve's result is then `RESULTS.not_differentiable` (so `pronto(throw=True)`
raises) and its derivatives nan.
"""

import abc
from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.tree_util as jtu
from jax.core import Tracer

from ._cost import AbstractCost
from ._integrate import DiscreteMap, first_argument
from ._linearize import costate, discrete_lagrangian, lagrangian_weights, linearize, stacked
from ._riccati import lq_solve
from ._solution import RESULTS
from ._trajectory import Trajectory


class AbstractAdjoint(eqx.Module):
    """How to differentiate `pronto` (the `adjoint` argument)."""

    @abc.abstractmethod
    def apply(self, solve, problem, guess) -> Any:
        """Run `solve(problem, guess, loop_kind)`, differentiably in `problem`."""


class ImplicitAdjoint(AbstractAdjoint):
    """Differentiate the optimum by the implicit function theorem: the default.

    At the local minimum found, the optimality conditions (the dynamics, and the stationarity
    of the discrete Lagrangian c_k + lambda_{k+1}' Phi_k in (x_k, u_k)) are differentiated in
    every floating-point array of the `Problem` (dynamics parameters, x0, cost weights, a
    reference stored as arrays, values the dynamics or the cost close over). The tangent
    dxi*/dtheta dtheta is the solution of an LQ problem weighted by the Lagrangian's Hessian
    (`Newton(hessian="exact")`'s model), so `jax.grad`, `jax.jacfwd` and `jax.vjp` cost one LQ
    solve per direction, whatever the number of iterations; the guess gets no derivative.
    Second derivatives (`jax.hessian`, `jax.jacrev(jax.grad(f))`) differentiate that tangent
    again, with the optimum moving by the same rule.

    It is the derivative of the minimum where the solve stopped: accurate to the solve's
    tolerance if it converged (tighten `tol` where derivatives must be accurate), meaningless
    if it did not. Where the Hessian is not positive definite along the optimum (a saddle),
    the differentiated solve's result is `RESULTS.not_differentiable` and its derivatives nan.
    The equations are in the module docstring of `jaxsens._adjoint`."""

    def apply(self, solve, problem, guess):
        # traced once, here: the primal and the JVP rule evaluate the same program (each
        # calling `solve` traced the iterations, a differentiated solve's longest trace, twice)
        traced = eqx.filter_closure_convert(lambda problem, guess: solve(problem, guess, "lax"), problem, guess)
        # its own arrays (the regulator's and the line search's, `tol`) do not move the
        # optimum: no tangent (the custom JVP's keyword arguments take none)
        arrays, rest = eqx.partition(traced, eqx.is_inexact_array)
        return _implicit(problem, guess, solve=eqx.combine(jax.lax.stop_gradient(arrays), rest))


class UnrolledAdjoint(AbstractAdjoint):
    """Differentiate through every iteration of the solver, forward or reverse mode (the loops
    become `equinox.internal.while_loop(kind="bounded")`, so reverse mode stores every
    iteration: memory and compile time grow with `max_steps`). The derivative of what the
    iterations computed, converged or not: useful to study the solver itself.

    It is the optimum's derivative only where the iterations converge to it from away. A solve
    warm-started at an optimum takes no step, and its derivatives are then those of the
    guess's projection, the guess's controls held: the cost's is still the optimal cost's (the
    cost is stationary there), but the trajectory's and the controls' are not the optimum's.
    (It does not warn: a host callback would keep the solve out of JAX's persistent cache.)
    `ImplicitAdjoint` (the default) gives the optimum's derivatives from any start."""

    def apply(self, solve, problem, guess):
        return solve(problem, guess, "bounded")


class _ConvertedCost(AbstractCost):
    """A cost whose `running` and `terminal` are closure-converted functions (of a cost as
    `convex` as this one)."""

    running_fn: Callable
    terminal_fn: Callable
    of_convex_cost: bool = eqx.field(static=True)

    @property
    def convex(self):
        return self.of_convex_cost

    def running(self, t, x, u):
        return self.running_fn(t, x, u)

    def terminal(self, x):
        return self.terminal_fn(x)


def with_closed_over_tracers_as_leaves(problem, m: int):
    """`problem`, with every JAX tracer that its dynamics or its cost close over made a leaf.

    A value of an outer transformation (the argument of your `jax.grad`, `jax.jvp`, `jax.vmap`
    or `jax.jit`) captured by a Python closure, e.g. `lambda t, x, u, p: -c * x` or
    `x_ref=lambda t: a * t`, is no leaf of the `Problem`, so the solver's derivative rules
    (`ImplicitAdjoint`'s custom JVP, `UnrolledAdjoint`'s checkpointed loop) would not see it:
    its derivative would come out zero, or JAX would raise. Here the functions that close over
    one are replaced by their `equinox.filter_closure_convert` (a jaxpr with the captured
    values as leaves), the dynamics by itself, the cost by a `_ConvertedCost` and a constraint
    by an `Inequality` of its converted `values`; a problem
    whose functions capture no tracer (its own leaves do not count) is returned as it is.
    `m` is the number of controls (for the functions' example arguments).
    """
    visible = {id(leaf) for leaf in jtu.tree_leaves(problem)}
    t, x, u = first_argument(problem.dynamics, problem.ts[0]), problem.x0, jnp.zeros(m, problem.x0.dtype)

    def captures(fn, *args):
        consts = eqx.filter_make_jaxpr(fn)(*args)[0].consts
        return any(isinstance(c, Tracer) and id(c) not in visible for c in consts)

    if captures(problem.dynamics, t, x, u, problem.params):
        dynamics = eqx.filter_closure_convert(problem.dynamics, t, x, u, problem.params)
        dynamics = DiscreteMap(dynamics) if problem.discrete else dynamics
        problem = eqx.tree_at(lambda p: p.dynamics, problem, dynamics)
    cost = problem.cost
    if captures(cost.running, t, x, u) or captures(cost.terminal, x):
        cost = _ConvertedCost(
            eqx.filter_closure_convert(cost.running, t, x, u), eqx.filter_closure_convert(cost.terminal, x), cost.convex
        )
        problem = eqx.tree_at(lambda p: p.cost, problem, cost)
    if any(captures(c.values, t, x, u, problem.params) for c in problem.constraints):
        from ._constraints import Inequality

        constraints = tuple(
            Inequality(eqx.filter_closure_convert(c.values, t, x, u, problem.params))
            if captures(c.values, t, x, u, problem.params)
            else c
            for c in problem.constraints
        )
        problem = eqx.tree_at(lambda p: p.constraints, problem, constraints)
    return problem


@eqx.filter_custom_jvp
def _implicit(problem, guess, *, solve):
    return solve(problem, guess)


@_implicit.def_jvp
def _implicit_jvp(primals, tangents, *, solve):
    problem, guess = primals
    t_problem, _ = tangents
    # the primal through `_implicit` again, not `solve`: differentiated once more (a second
    # derivative), the optimum moves by this rule, not through the iterations' while loop
    final = _implicit(problem, guess, solve=solve)
    xs, us, cost, ok = optimum_tangent(problem, final.trajectory, t_problem)
    # Where the tangent LQ problem has no solution, say so in the result (so that `throw`
    # raises) instead of returning nan derivatives of a "successful" solve.
    failed = (final.result == RESULTS.successful) & ~ok
    final = eqx.tree_at(lambda s: s.result, final, RESULTS.where(failed, RESULTS.not_differentiable, final.result))
    t_final = jtu.tree_map(lambda _: None, final)
    t_final = eqx.tree_at(
        lambda s: (s.trajectory.xs, s.trajectory.us, s.cost), t_final, (xs, us, cost), is_leaf=lambda x: x is None
    )
    return final, t_final


@eqx.filter_custom_jvp
def carried(value, *args, fn):
    """`value`, which the solver computed as `fn(*args)` (at its last iterate), with the tangent
    of `fn(*args)`: the same derivative as calling `fn` again, without tracing it into the primal
    program."""
    return value


@carried.def_jvp
def _carried_jvp(primals, tangents, *, fn):
    value, *args = primals
    _, *t_args = tangents
    dyn, static = eqx.partition(args, eqx.is_inexact_array)
    _, t_value = jax.jvp(lambda dyn: fn(*eqx.combine(dyn, static)), (dyn,), (_zeros_for_none(dyn, t_args),))
    return value, t_value


def _zeros_for_none(primals, tangents):
    """The tangents with each symbolic zero (None) made an array of zeros."""
    return jtu.tree_map(lambda x, t: jnp.zeros_like(x) if t is None else t, primals, tangents)


def optimum_tangent(problem, trajectory: Trajectory, t_problem):
    """The tangent (dxs, dus, dcost) of the optimal `trajectory` along the tangent `t_problem`
    of the problem's floating-point arrays (None for a zero tangent), by the LQ problem of the
    module docstring, and whether that problem's Riccati recursion succeeded (where it did
    not, the tangent is nan)."""
    dyn, static = eqx.partition(problem, eqx.is_inexact_array)
    t_dyn = _zeros_for_none(dyn, t_problem)
    n = trajectory.n
    lin = linearize(problem, trajectory)
    lam = costate(lin)[1:]
    k = jnp.arange(trajectory.ts.shape[0] - 1)
    xu = stacked(trajectory)

    def conditions(dyn):
        pb = eqx.combine(dyn, static)
        lagrangian = discrete_lagrangian(pb, n)
        # (lam, the optimum's costate, moves with the problem too: differentiated again, a
        # second derivative in a dynamics parameter holds lam's tangent times d2 Phi/dxu dtheta)
        grad, x_next = jax.vmap(jax.grad(lagrangian, argnums=1, has_aux=True))(k, xu, lam)
        return grad, jax.grad(pb.cost.terminal)(trajectory.xs[-1]), x_next, pb.x0

    _, (w, w_P, e, z0) = jax.jvp(conditions, (dyn,), (t_dyn,))
    W, WP = lagrangian_weights(problem, trajectory, lam, "exact")
    tangent = lq_solve(lin.A, lin.B, W, WP, w[:, :n], w[:, n:], w_P, e, z0)
    z, v = tangent.z, jnp.concatenate([tangent.v, tangent.v[-1:]])

    def cost(dyn, xs, us):
        return eqx.combine(dyn, static).cost_of(Trajectory(trajectory.ts, xs, us))

    _, dcost = jax.jvp(cost, (dyn, trajectory.xs, trajectory.us), (t_dyn, z, v))
    return z, v, dcost, tangent.ok
