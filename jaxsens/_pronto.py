"""PRONTO: the projection-operator-based Newton method for trajectory optimization (Hauser).

Each iteration, from the feasible trajectory xi_i:

1. linearize the discretized problem along xi_i (`_linearize`);
2. the projection regulator K_r(t): time-varying LQR along xi_i (`Regulator`; with
   `Regulator(projection="descent")`, the feedback of step 3's LQ problem instead, DDP's);
3. the descent direction zeta = (z, v) (`AbstractDescent`: the LQ problem
       min Dh(xi).zeta + 1/2 sum_k zeta_k' W_k zeta_k,   z_{k+1} = A_k z_k + B_k v_k, z_0 = 0,
   with a first-order metric W (`FirstOrder`), the Lagrangian's Hessian (`Newton`) or an
   estimate of it (`BFGS`));
4. stop if -Dh(xi).zeta < tol;
5. a line search (`AbstractSearch`; Armijo's by default) on h(P(xi + gamma zeta)), P the
   projection with K_r (`_projection`).
The solver is init / step / terminate in one bounded `while_loop`, so `pronto` is jittable,
vmappable and pure; derivatives of the solution come from `_adjoint` (implicit at the optimum,
or unrolled).
"""

import dataclasses
import numbers

import equinox as eqx
import equinox.internal as eqxi
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from ._adjoint import AbstractAdjoint, ImplicitAdjoint, carried, with_closed_over_tracers_as_leaves
from ._barrier import Barrier
from ._constraints import check_constraints, check_finite_at, violation
from ._descent import AbstractDescent, FirstOrder, Iterate, dh_zeta, zero_direction
from ._integrate import first_argument
from ._jit import jit
from ._linearize import linearize
from ._misc import is_concrete, warn
from ._newton import Newton
from ._problem import Problem
from ._projection import projection
from ._regulator import Regulator
from ._search import AbstractSearch, Armijo
from ._sensitivity import warn_unused_parameters
from ._solution import RESULTS, Solution, Stats
from ._trajectory import Trajectory, off_grid, same_grid


def descent_of(order, descent) -> AbstractDescent:
    """The descent `order` stands for (1: `FirstOrder()`, 2: `Newton()`), or `descent` itself."""
    if isinstance(descent, str):
        raise TypeError(
            f"`descent` takes a descent Module, not {descent!r}: pass `descent=jaxsens.FirstOrder()`, "
            "`jaxsens.Newton()`, `jaxsens.BFGS()` or `jaxsens.ContinuousFirstOrder()`."
        )
    if descent is not None and order is not None:
        raise ValueError(
            "pass `order` (1 or 2, the shorthands for `FirstOrder()` and `Newton()`) or `descent`, not both."
        )
    if descent is None:
        if order not in (None, 1, 2):
            raise ValueError(f"`order` must be 1 or 2, got {order!r}.")
        return Newton() if order == 2 else FirstOrder()
    if not isinstance(descent, AbstractDescent):
        raise TypeError(f"`descent` must be a `jaxsens.AbstractDescent`, got {type(descent).__name__}.")
    return descent


def strategies(regulator, search) -> tuple[Regulator, AbstractSearch]:
    """`regulator` and `search`, None made the defaults `Regulator()` and `Armijo()`; `TypeError`
    for any other type."""
    regulator = Regulator() if regulator is None else regulator
    search = Armijo() if search is None else search
    if not isinstance(regulator, Regulator):
        raise TypeError(f"`regulator` must be a `jaxsens.Regulator`, got {type(regulator).__name__}.")
    if not isinstance(search, AbstractSearch):
        raise TypeError(
            f"`search` must be a `jaxsens.AbstractSearch` (e.g. `jaxsens.Armijo()`), got {type(search).__name__}."
        )
    return regulator, search


# Keywords that are fields of a descent, and where they go.
MOVED_TO_DESCENT = {
    "metric": "`descent=jaxsens.FirstOrder(metric=...)` (or `Newton(metric=...)`, `BFGS(metric=...)`)",
    "hessian": "`descent=jaxsens.Newton(hessian='sampled')` or `descent=jaxsens.BFGS()` ('exact' is `Newton`'s default)",
    "hessian_every": "`descent=jaxsens.Newton(hessian_every=...)`",
    "first_order_steps": "`descent=jaxsens.Newton(first_order_steps=...)` (or `BFGS(first_order_steps=...)`)",
}


def check_moved(function: str, options: dict):
    """Raise `TypeError` for a keyword of `MOVED_TO_DESCENT`, naming where it goes."""
    for name in options.keys() & MOVED_TO_DESCENT.keys():
        raise TypeError(f"`{function}` takes no `{name}`: it is a field of the descent, pass {MOVED_TO_DESCENT[name]}.")


OFF_GRID = (
    "`guess.ts` is not the problem's grid `problem.ts`: pass a Trajectory on that grid "
    "(e.g. `problem.simulate(us)`), or the controls alone."
)

# `pronto`'s default tolerance (named, since `_prepare` sees only the arguments passed).
TOL = 1e-8


def _as_guess(problem: Problem, guess) -> Trajectory:
    """A guess as a (possibly infeasible) curve on the problem's grid, in its dtype: a
    Trajectory, or controls (N, m) from x0."""
    N, dtype = problem.ts.shape[0], problem.x0.dtype
    if isinstance(guess, Trajectory):
        if guess.xs.shape != (N, problem.n):
            raise ValueError(f"`guess.xs` must have shape ({N}, {problem.n}), got {guess.xs.shape}.")
        return jax.tree.map(lambda a: a.astype(dtype), guess)
    us = jnp.asarray(guess, dtype)
    if us.ndim != 2 or us.shape[0] != N:
        raise ValueError(
            f"`guess` must be a Trajectory or controls of shape (N, m) = ({N}, m) on the problem's "
            f"grid, got shape {us.shape}."
        )
    return Trajectory(problem.ts, jnp.broadcast_to(problem.x0, (N, problem.n)), us)


def _check_tol(tol):
    if not isinstance(tol, (numbers.Real, jax.Array, np.ndarray)):
        raise TypeError(f"`tol` must be a number, got {type(tol).__name__}.")
    if is_concrete(tol) and not np.all(np.asarray(tol) >= 0):
        raise ValueError(f"`tol` must be >= 0 (0 iterates until `max_steps` or the line search stops), got {tol}.")


def _check_first_step(problem, guess):
    """Raise `ValueError` where a discrete problem's map, concrete, gives a non-finite state at its
    first step from x0 under the guess's first control (the first step the guess's projection takes)."""
    u0 = (guess.us if isinstance(guess, Trajectory) else jnp.asarray(guess))[0]
    arrays = eqx.filter((problem.x0, problem.params, u0), eqx.is_array)
    if not is_concrete(arrays) or jnp.shape(u0) == ():
        return
    try:
        x1 = problem.dynamics(
            first_argument(problem.dynamics, problem.ts[0]),
            problem.x0,
            jnp.asarray(u0, problem.x0.dtype),
            problem.params,
        )
    except Exception:  # a call that fails is reported, with its shapes, by the solve's own checks
        return
    if not np.all(np.isfinite(np.asarray(x1))):
        raise ValueError(
            "`step` returned a non-finite state at k = 0, from x0 under the guess's first control: "
            "check the map there, or start from other controls."
        )


def _prepare(problem, guess, *, tol=TOL, **options):
    """`pronto`'s arguments as it compiles them (see `_jit.jit`), checked: a `Trajectory` guess,
    where it is concrete, on the problem's grid (to rounding; a traced one is compared at run
    time, `RESULTS.guess_off_grid`), a concrete guess finite, and the constraints finite along
    it (all concrete); the guess's arrays in the
    problem's dtype (a weakly typed guess, as `jnp.full` makes, or a list would compile a program
    of its own), and `tol` an array of that dtype too (one program serves every tolerance)."""
    check_moved("pronto", options)
    if isinstance(guess, Trajectory) and (
        jnp.shape(guess.ts) != problem.ts.shape or not same_grid(guess.ts, problem.ts)
    ):
        raise ValueError(OFF_GRID)
    arrays = (guess.xs, guess.us) if isinstance(guess, Trajectory) else (guess,)
    if is_concrete(*arrays) and not all(np.all(np.isfinite(np.asarray(a))) for a in arrays):
        raise ValueError("`guess` holds nan or inf values: pass finite controls (or a finite Trajectory).")
    _check_tol(tol)
    if problem.discrete:
        _check_first_step(problem, guess)
    if problem.constraints and jnp.ndim(arrays[-1]) == 2 and jnp.shape(arrays[-1])[0] == problem.ts.shape[0]:
        us = jnp.asarray(arrays[-1])
        xs = guess.xs if isinstance(guess, Trajectory) else jnp.broadcast_to(problem.x0, (us.shape[0], problem.n))
        check_finite_at(problem.constraints, Trajectory(problem.ts, xs, us), problem.params)
    as_array = lambda a: jnp.asarray(a, problem.x0.dtype)
    if isinstance(guess, Trajectory):
        guess = eqx.tree_at(lambda g: (g.xs, g.us), guess, (as_array(guess.xs), as_array(guess.us)))
    else:
        guess = as_array(guess)
    return (problem, guess), dict(options, tol=as_array(tol))


def _checked(problem, guess, descent, regulator):
    """The problem (its closed-over tracers made leaves), the guess as a curve on its grid, and
    whether a traced guess is off the grid; raising or warning for what is wrong at trace time."""
    # traced grids are compared here, in the solve (no host callback, which would keep the solve
    # out of JAX's persistent cache)
    off = isinstance(guess, Trajectory) and off_grid(guess.ts, problem.ts, jnp)
    guess = _as_guess(problem, guess)
    problem.check_functions(guess.m)
    warn_unused_parameters(problem, guess.m)
    if problem.x0.dtype == jnp.float32 and not jax.config.read("jax_enable_x64"):
        warn(
            "pronto is solving in float32, JAX's default: its Riccati equations and line search lose "
            "digits (a sensitivity solve can end in `line_search_failed`); enable float64 at startup, "
            "`jax.config.update('jax_enable_x64', True)`, or filter this warning if float32 is meant."
        )
    regulator.check(problem, guess.m)
    descent.check(problem)
    check_constraints(problem.constraints, problem.n, guess.m, guess, problem.params)
    return with_closed_over_tracers_as_leaves(problem, guess.m), guess, off


def _trial(problem, trajectory, direction, gains, gamma):
    """P(xi + gamma zeta): the projected trajectory and cost a step gamma along `direction`."""
    vs = jnp.concatenate([direction.v, direction.v[-1:]])
    return projection(problem, trajectory.xs + gamma * direction.z, trajectory.us + gamma * vs, gains)


def _finite(*arrays) -> Bool[Array, ""]:
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(a)) for a in arrays]))


class _State(eqx.Module):
    trajectory: Trajectory
    gains: Float[Array, "N m n"]  # the last projection's, along the last trajectory the loop linearized
    cost: Float[Array, ""]  # inf before the guess is projected
    step: Int[Array, ""]
    result: RESULTS
    done: Bool[Array, ""]
    stats: Stats
    fallback: Bool[Array, ""]  # `Iterate.fallback` for the next pass
    descent_state: object


class _Solver(eqx.Module):
    """PRONTO's loop with its strategies: `solver(problem, guess, loop_kind)` runs it.

    The loop's first pass projects the guess: a line search along the zero direction from an
    infinite cost, with the regulator linearized along the guess. So the linearization, the
    regulator and the projection each appear once in the traced loop (they dominate the compile
    time of a solve), and once in the solve: the loop carries its last regulator gains out
    (`Solution.gains`). A guess whose projection is not finite costs the search's backtracks
    before the solve stops with `RESULTS.nonfinite`. After a failed line search along a direction
    that is not the first-order step, the next pass (`Iterate.fallback`) lets the descent take
    that step from the same iterate: a failed Newton step, whose direction can be too long for
    the search's backtracks, need not end the solve."""

    descent: AbstractDescent
    search: AbstractSearch
    regulator: Regulator
    tol: Float[Array, ""]
    max_steps: int = eqx.field(static=True)
    verbose: bool = eqx.field(static=True)

    def __call__(self, problem, guess, loop_kind) -> _State:
        passes = 1 + self.max_steps + self.descent.max_retries(self.max_steps)
        step = lambda state: self.step(problem, state, loop_kind)
        return eqxi.while_loop(self.cond, step, self.init(problem, guess), max_steps=passes, kind=loop_kind)

    def init(self, problem, guess: Trajectory) -> _State:
        N, n, m = guess.xs.shape[0], guess.n, guess.m
        dtype = guess.xs.dtype
        return _State(
            guess,
            jnp.zeros((N, m, n), dtype),
            jnp.array(jnp.inf, dtype),
            jnp.array(0),
            RESULTS.successful,  # pyright: ignore[reportArgumentType] (an inherited member: see RESULTS)
            jnp.array(False),
            Stats.empty(self.max_steps, dtype),
            jnp.array(False),
            self.descent.init(problem, guess),
        )

    def cond(self, s: _State) -> Bool[Array, ""]:
        return ~s.done & ((s.step < self.max_steps) | ~jnp.isfinite(s.cost))

    def step(self, problem, s: _State, loop_kind) -> _State:
        """One pass: linearize, regulate, descend, search (steps 1-5 of the module docstring)."""
        lin = linearize(problem, s.trajectory)
        first_pass = ~jnp.isfinite(s.cost)  # only the guess's projection starts from an infinite cost
        gains = self._regulator_gains(problem, s, lin, first_pass)
        iterate = Iterate(s.trajectory, lin, gains, s.step, s.fallback, self.tol, loop_kind)
        direction, descent_state = jax.lax.cond(
            first_pass,
            lambda: (zero_direction(lin, gains), s.descent_state),
            lambda: self._descent_step(problem, iterate, s.descent_state),
        )
        gains = direction.gains  # the projection's along this direction
        dh = dh_zeta(lin, direction.z, direction.v)
        converged = ~first_pass & (-dh < self.tol)
        trial = lambda gamma: _trial(problem, s.trajectory, direction, gains, gamma)
        found = self.search(trial, s.cost, dh, loop_kind, skip=converged)
        take = ~converged & found.accepted
        retry = ~first_pass & ~converged & ~found.accepted & ~direction.first_order
        trajectory = jax.tree.map(lambda a, b: jnp.where(take, a, b), found.trajectory, s.trajectory)
        cost = jnp.where(take, found.cost, s.cost)
        succeeded, nonfinite = RESULTS.successful, RESULTS.nonfinite
        result = RESULTS.where(converged | take | retry, succeeded, RESULTS.line_search_failed)  # pyright: ignore[reportArgumentType] (an inherited member: see RESULTS)
        result = RESULTS.where(jnp.isfinite(dh) & (take | ~first_pass), result, nonfinite)  # pyright: ignore[reportArgumentType] (an inherited member: see RESULTS)
        # after the check of dh, which a failed factor's nans make non-finite too
        result = RESULTS.where(direction.ok, result, RESULTS.riccati_failed)
        # a regulator whose recursion broke down on a finite linearization (a bad R under jit)
        result = RESULTS.where(_finite(lin.A, lin.B) & ~_finite(gains), RESULTS.regulator_failed, result)
        stats = s.stats.record(s.step, first_pass, take, cost, dh, found, direction.curvature)
        if self.verbose:
            _print(s.step, first_pass, retry, found.cost, cost, dh, stats.step[s.step], direction.curvature)
        step = s.step + (take & ~first_pass).astype(int)
        return _State(trajectory, gains, cost, step, result, ~take & ~retry, stats, retry, descent_state)

    def _regulator_gains(self, problem, s: _State, lin, first_pass):
        """The regulator's gains along the iterate; with `projection="descent"` only on the first
        pass, after which the last projection's stand in (Newton's costate takes them)."""
        gains = lambda: self.regulator.gains(problem, s.trajectory, lin)
        if self.regulator.projection == "regulator":
            return gains()
        return jax.lax.cond(eqxi.unvmap_any(first_pass), gains, lambda: s.gains)

    def _descent_step(self, problem, iterate: Iterate, descent_state):
        """The descent's step, its direction carrying the gains to project along it."""
        direction, descent_state = self.descent.step(problem, iterate, descent_state)
        gains = self.regulator.projecting(self.descent, direction, iterate.gains)
        return dataclasses.replace(direction, gains=gains), descent_state


def _print(i, first_pass, retry, projected, cost, dh, gamma, tau):
    """The verbose line of pass i (from inside jit)."""
    jax.lax.switch(
        jnp.where(first_pass, 0, jnp.where(retry, 1, 2)),
        [
            lambda: jax.debug.print("pronto guess projected, cost {c:.10e}", c=projected),
            lambda: jax.debug.print(
                "pronto {i:4d}  line search failed (Dh.zeta {d:.3e}, tau {o:.2f}): "
                "the first-order step next, from the same iterate",
                i=i,
                d=dh,
                o=tau,
            ),
            lambda: jax.debug.print(
                "pronto {i:4d}  cost {c:.10e}  Dh.zeta {d:.3e}  gamma {g:.3e}  tau {o:.2f}",
                i=i,
                c=cost,
                d=dh,
                g=gamma,
                o=tau,
            ),
        ],
    )


def _checked_adjoint_and_barrier(adjoint, barrier) -> Barrier:
    """Raise `TypeError` for an `adjoint` or a `barrier` of the wrong type; the barrier (None:
    `Barrier()`)."""
    if not isinstance(adjoint, AbstractAdjoint):
        raise TypeError(
            f"`adjoint` must be `jaxsens.ImplicitAdjoint()` or `jaxsens.UnrolledAdjoint()`, "
            f"got {type(adjoint).__name__}."
        )
    if barrier is None:
        return Barrier()
    if not isinstance(barrier, Barrier):
        raise TypeError(f"`barrier` must be a `jaxsens.Barrier`, got {type(barrier).__name__}.")
    return barrier


def _solve(solver, adjoint, barrier, problem, guess):
    """The solver's final state, the problem it solved (a constrained problem's last barrier
    stage), the cost and result to report, the constraints' largest violation and the
    iterations of each barrier stage (None, None without constraints)."""
    if not problem.constraints:
        final = adjoint.apply(solver, problem, guess)
        result = RESULTS.where(final.done, final.result, RESULTS.pronto_max_steps_reached)
        return final, problem, final.cost, result, None, None
    # solved with the barrier's cost (and regulated by it); reported in the problem's own
    final, relaxed, stage_iterations = barrier.apply(solver, adjoint, problem, guess)
    worst = violation(problem.constraints, final.trajectory, problem.params)
    cost = jnp.where(jnp.isfinite(final.cost), problem.cost_of(final.trajectory), final.cost)
    result = RESULTS.where(final.done, final.result, RESULTS.pronto_max_steps_reached)
    # a violating "optimum" is no success (other failures keep their code)
    result = RESULTS.where((result == RESULTS.successful) & (worst > barrier.violation_tol), RESULTS.infeasible, result)
    return final, relaxed, cost, result, worst, stage_iterations


def _solution_gains(regulator: Regulator, problem, trajectory: Trajectory, last):
    """`Solution.gains`: the regulator's along `trajectory`. With the regulator projecting, the
    loop's `last` gains, differentiated as the gains along the final trajectory: their value is
    that (unless the solve stopped at max_steps), without tracing it again. With the descent
    projecting, the loop carried the descent's: the regulator's are computed here."""
    xs, us = trajectory.xs, trajectory.us
    if regulator.projection == "descent":
        return regulator.gains_along(problem, xs, us)
    return carried(last, regulator, problem, xs, us, fn=Regulator.gains_along)


@jit(prepare=_prepare)
def pronto(
    problem: Problem,
    guess,
    *,
    order: int | None = None,
    descent: AbstractDescent | None = None,
    search: AbstractSearch | None = None,
    regulator: Regulator | None = None,
    adjoint: AbstractAdjoint = ImplicitAdjoint(),
    barrier: Barrier | None = None,
    max_steps: int = 100,
    tol: float = TOL,
    throw: bool = True,
    verbose: bool = False,
) -> Solution:
    """Solve `problem` with PRONTO from `guess`; every iterate is a feasible trajectory.

    **Arguments:**

    - `problem`: a `Problem`.
    - `guess`: a `Trajectory` on the problem's grid (any curve: it is projected first; a
      feasible one is its own projection) or a control sequence of shape (N, m), which is the
      curve (x0 held at every grid point, the controls) projected: the regulator along that
      curve pulls the state towards x0, so a control guess starts from neither its own open-loop
      rollout nor, in general, near it. To start from that rollout, pass `problem.simulate(us)`:
      better where the open loop is stable, far worse where it is not (a pendulum swing-up).
    - `order`: the shorthand for the usual descents: 1 for `FirstOrder()` (the paper's step, the
      default), 2 for `Newton()` (Newton's step with its first-order fallback).
    - `descent`: the descent direction, an `AbstractDescent` (`FirstOrder`, `Newton`, `BFGS`,
      `ContinuousFirstOrder`, or your own); pass it or `order`, not both.
    - `search`: the line search, an `AbstractSearch` (None: `Armijo()`, backtracking from
      gamma = 1; `Armijo(max_step=4)` also extrapolates after a full step).
    - `regulator`: the projection's LQR weights (`Regulator`; None: `Regulator()`).
    - `adjoint`: how derivatives of the solution are computed: `ImplicitAdjoint()` (the default:
      the implicit function theorem at the optimum, one LQ solve per direction) or
      `UnrolledAdjoint()` (through the iterations).
    - `barrier`: how a problem with `constraints` is solved (`Barrier`; None: `Barrier()`):
      a sequence of relaxed-barrier solves, each with the options above, of which the last
      is the solution (its `stats`; `Solution.max_violation`, `Solution.stage_iterations`).
    - `max_steps`: the most descent iterations (0: only project the guess; as for any solve
      stopped by `max_steps`, the result is then `pronto_max_steps_reached`: pass `throw=False`).
    - `tol`: stop when -Dh(xi).zeta < tol (a number or a scalar array, taken in the problem's
      dtype: one compiled solve serves every value). Derivatives with respect to it are zero.
    - `throw`: raise at the end unless the solve succeeded (else read `Solution.result`). The
      error is equinox's `EquinoxRuntimeError` with the `RESULTS` message, also inside your own
      `equinox.filter_jit`; inside a plain `jax.jit` JAX reports it as a `JaxRuntimeError` from a
      callback: use `equinox.filter_jit`, or `throw=False` and `Solution.status`.
    - `verbose`: print each iteration from inside jit.

    **Returns:** a `Solution`.

    **Raises:** `ValueError` for a guess of the wrong shape, off the problem's grid or (where
    concrete) not finite, dynamics or a cost of the wrong output shape or dtype, references or
    regulator weights of the wrong size, a bad `order`, `max_steps` or `tol`; `TypeError` for a
    `descent`, `search`, `regulator`, `adjoint` or `tol` of the wrong type, and for a keyword
    that is a descent's field (`metric`, `hessian`, `hessian_every`, `first_order_steps`: the
    message says where it goes); with `throw=True`, an error naming the `RESULTS` code. A traced
    guess off the grid (under your jit) is found at run time: the result is `guess_off_grid`.

    **Warns:** `UserWarning` (when it compiles) if the dynamics are `augment_sensitivity`'s and
    do not depend on a parameter that they differentiate by, or if it solves in float32 with
    JAX's float64 disabled (its default).
    """
    if not isinstance(max_steps, numbers.Integral) or max_steps < 0:
        raise ValueError(f"`max_steps` must be a non-negative Python int (0 projects the guess), got {max_steps!r}.")
    descent = descent_of(order, descent)
    regulator, search = strategies(regulator, search)
    barrier = _checked_adjoint_and_barrier(adjoint, barrier)
    problem, guess, off = _checked(problem, guess, descent, regulator)
    solver = _Solver(descent, search, regulator, jnp.asarray(tol), max_steps, verbose)
    final, problem, cost, result, worst, stage_iterations = _solve(solver, adjoint, barrier, problem, guess)
    result = RESULTS.where(off, RESULTS.guess_off_grid, result)
    gains = _solution_gains(regulator, problem, final.trajectory, final.gains)
    sol = Solution(final.trajectory, gains, cost, result, final.stats, worst, stage_iterations)
    if throw:
        sol = result.error_if(sol, result != RESULTS.successful)
    return sol
