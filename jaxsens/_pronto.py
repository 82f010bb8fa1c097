"""PRONTO: the projection-operator-based Newton method for trajectory optimization (Hauser).

Each iteration, from the feasible trajectory xi_i (DESIGN.md, steps 2-5):
1. linearize the discretized problem along xi_i (`_linearize`);
2. the regulator K_r(t): time-varying LQR along xi_i, weights (Q_r, R_r) (`Regulator`);
3. the descent direction zeta = (z, v): the LQ problem
       min Dh(xi).zeta + 1/2 sum_k zeta_k' W_k zeta_k,   z_{k+1} = A_k z_k + B_k v_k, z_0 = 0,
   with W the first-order metric ("cost" or "identity") or, at `order=2`, the Hessian of the
   Lagrangian (Newton's step), blended back towards the first-order metric by the largest
   fraction tau of its curvature for which the Riccati recursion is positive definite, or
   (`hessian="bfgs"`) that Hessian's blocks estimated by damped BFGS updates (`_quasi_newton`);
4. stop if -Dh(xi).zeta < tol;
5. Armijo backtracking on h(P(xi + gamma zeta)), P the projection with K_r (with
   `Armijo(max_step > 1)`, one extrapolated trial after a full step, `_search`).
The loop is one bounded `while_loop`, so `pronto` is jittable, vmappable and pure. The
first-order step has a continuous-time variant (`descent="continuous"`, `_continuous_descent`);
derivatives of the solution come from `_adjoint` (implicit at the optimum, or unrolled).
"""

import numbers

import equinox as eqx
import equinox.internal as eqxi
import jax
import jax.numpy as jnp
import jax.scipy.linalg as jsl
import jax.tree_util as jtu
import numpy as np

from ._adjoint import AbstractAdjoint, ImplicitAdjoint, carried, with_closed_over_tracers_as_leaves
from ._continuous_descent import continuous_descent
from ._jit import jit
from ._linearize import (Linearization, costate, lagrangian_gradients, lagrangian_weights, linearize,
                         metric_weights, stacked)
from ._misc import check_positive_definite, check_positive_semidefinite, check_square, is_concrete, warn
from ._problem import Problem
from ._projection import projection
from ._quasi_newton import damped_bfgs
from ._riccati import LQSolution, lq_solve, riccati
from ._search import Armijo
from ._sensitivity import warn_unused_parameters
from ._solution import RESULTS, Solution, Stats
from ._trajectory import Trajectory, off_grid, same_grid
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

    Concrete weights are checked here (R positive definite, Q and P semidefinite). Traced ones
    (a `Regulator` built inside `jax.jit` or `jax.vmap`) cannot be: the solve then ends with
    `RESULTS.regulator_failed` where the discrete recursion's control Hessian R dt + B' P B is
    not positive definite (the continuous method's where R is not), and runs with that
    recursion's gains where it is (as it can be for R = 0: a valid projection, but not the
    regulator asked for).
    """

    Q: object = None
    R: object = None
    P: object = None
    method: str = eqx.field(static=True, default="discrete")

    def __check_init__(self):
        if (self.Q is None) != (self.R is None):
            raise ValueError("`Regulator` takes both `Q` and `R`, or neither (the cost's curvature).")
        if self.method not in ("discrete", "continuous"):
            raise ValueError(f"`Regulator(method=...)` must be 'discrete' or 'continuous', got {self.method!r}.")
        if self.method == "continuous" and self.Q is None:
            raise ValueError("`Regulator(method='continuous')` needs explicit `Q` and `R`.")
        if self.P is not None and self.Q is None:
            raise ValueError("`Regulator(P=...)` goes with explicit `Q` and `R` (without them the cost's curvature is used).")
        if self.Q is not None:
            check_square("Regulator(Q=...)", self.Q)
            check_square("Regulator(R=...)", self.R)
            if self.P is not None:
                check_square("Regulator(P=...)", self.P, jnp.shape(self.Q)[0])
            check_positive_definite("Regulator(R=...)", self.R)
            check_positive_semidefinite("Regulator(Q=...)", self.Q)
            if self.P is not None:
                check_positive_semidefinite("Regulator(P=...)", self.P)

    def check_shapes(self, n: int, m: int):
        """Raise `ValueError` unless the weights fit n states and m controls."""
        if self.Q is not None:
            for name, w, dim in (("Q", self.Q, n), ("R", self.R, m), ("P", self.P, n)):
                if w is not None:
                    check_square(f"Regulator({name}=...)", w, dim)

    def weights(self, problem, trajectory):
        """The regulator's LQ weights (W_k on (x, u), W_P) along `trajectory`."""
        if self.Q is None:
            return metric_weights(problem, trajectory, "cost")
        dtype = trajectory.xs.dtype  # integer or other-precision weights join the problem's dtype
        Q, R = jnp.asarray(self.Q, dtype), jnp.asarray(self.R, dtype)
        P = jnp.zeros_like(Q) if self.P is None else jnp.asarray(self.P, dtype)
        dt = jnp.diff(trajectory.ts)[:, None, None]
        return dt * jsl.block_diag(Q, R), P


class _State(eqx.Module):
    trajectory: Trajectory
    gains: jax.Array  # the regulator along the last trajectory the loop linearized
    cost: jax.Array
    step: jax.Array
    result: RESULTS
    done: jax.Array
    stats: Stats
    # whether this pass takes the discrete first-order step: a line search along another
    # direction failed (at order 2 the last one; with descent="continuous" any earlier one)
    fallback: jax.Array
    # the second-order weights carried between iterations, if any
    model: "_ReusedHessian | _BFGSBlocks | None"


class _ReusedHessian(eqx.Module):
    """With `hessian_every` > 1: Newton's weights and the Newton iterations since they were computed."""

    W: jax.Array
    WP: jax.Array
    age: jax.Array


class _BFGSBlocks(eqx.Module):
    """With `hessian="bfgs"`: the blocks W_k, the stacked (x_k, u_k) of their last update and the
    linearization there (`_quasi_newton`)."""

    W: jax.Array
    xu: jax.Array
    lin: Linearization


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


# The curvature fractions tau tried, largest first. A blended step converges only linearly,
# at a rate that grows with 1 - tau: on the vehicle's sensitivity problem (701 points, from the
# standard optimum's rollout) Newton's model stayed indefinite for over 100 iterations, which
# took 164 iterations with 0.9 as the largest tau below 1, and 39 with 0.99 and 0.97 added.
NEWTON_DAMPING = (1.0, 0.99, 0.97, 0.9, 0.75, 0.5, 0.25, 0.1, 0.03, 0.0)


def _descent(problem, trajectory, lin, order, metric, hessian, gains, loop_kind="lax",
             descent="discrete", newton_weights=None, first_order=False):
    """The descent direction (an LQSolution), the curvature fraction tau it used, and the
    model's weights (W_k, W_P) at that tau. `newton_weights`: the second-order weights to use
    at `order=2` where the loop carries them (reused Newton weights, or BFGS's); default: the
    Lagrangian's Hessian along `trajectory` (`lagrangian_weights`). `first_order`: at
    `order=2`, where it holds (a boolean array), tau = 0.

    At `order=2` the model's weights are W_first + tau (W_Newton - W_first), with the largest
    tau of `NEWTON_DAMPING` whose Riccati recursion is positive definite and gives a descent
    direction: tau = 1 is Newton's step, tau = 0 the first-order step. Newton's step is tried
    alone (near a minimum, where its model is convex, one Riccati solve suffices); where it
    fails, the other candidates are solved at once (`jax.vmap`), which on the vehicle took 17
    instead of up to 41 ms for nine (701 points, `benchmarks/README.md`, section 5). Under
    `jax.vmap` of the solver Newton's step alone suffices when it does for every member.
    Differentiated through the iterations (`loop_kind="bounded"`, `UnrolledAdjoint`), the
    candidates that fail hold nans and infs, which zero cotangents would still turn into nan
    gradients: there tau is chosen from all candidates without gradients and its step solved
    again.
    """
    W1, WP1 = metric_weights(problem, trajectory, metric)
    if order == 1:
        if descent == "continuous":
            desc = continuous_descent(problem, trajectory, lin, gains, metric)
        else:
            desc = lq_solve(lin.A, lin.B, W1, WP1, lin.q, lin.r, lin.p)
        return desc, jnp.zeros((), W1.dtype), (W1, WP1)
    W2, WP2 = _lagrangian_model(problem, trajectory, lin, gains, hessian) if newton_weights is None else newton_weights
    taus = jnp.asarray(NEWTON_DAMPING, W1.dtype)

    def model(tau):
        return W1 + tau * (W2 - W1), WP1 + tau * (WP2 - WP1)

    def solve(tau):
        desc = lq_solve(lin.A, lin.B, *model(tau), lin.q, lin.r, lin.p)
        dh = _dh_zeta(lin, desc)
        return desc, desc.ok & jnp.isfinite(dh) & (dh < 0)

    def first_good(good):  # the first good candidate; if none, the last (tau = 0), whose failure is reported
        return jnp.where(jnp.any(good), jnp.argmax(good), len(good) - 1)

    if loop_kind == "bounded":
        i = first_good(jax.vmap(lambda tau: solve(tau)[1])(taus) & ~first_order)
        return solve(taus[i])[0], taus[i], model(taus[i])

    newton, newton_good = solve(taus[0])
    newton_good = newton_good & ~first_order

    def damped():
        descs, good = jax.vmap(solve)(taus[1:])
        j = first_good(good & ~first_order)
        pick = lambda a, b: jnp.where(newton_good, a, b[j])  # a member whose Newton step is good keeps it
        return jax.tree.map(pick, newton, descs), jnp.where(newton_good, 0, j + 1)

    desc, i = jax.lax.cond(eqxi.unvmap_all(newton_good), lambda: (newton, jnp.array(0)), damped)
    return desc, taus[i], model(taus[i])


def _lagrangian_model(problem, trajectory, lin, gains, hessian):
    """Newton's weights (W_k, W_P): the Lagrangian's Hessian with the projection's costate."""
    return lagrangian_weights(problem, trajectory, costate(lin, gains)[1:], hessian)


def _dh_zeta(lin, desc):
    """Dh(xi).zeta = sum_k (q_k' z_k + r_k' v_k) + p' z_{N-1}."""
    return jnp.sum(lin.q * desc.z[:-1]) + jnp.sum(lin.r * desc.v) + lin.p @ desc.z[-1]


def _trial(problem, trajectory, desc, gains, gamma):
    """P(xi + gamma zeta): the projected trajectory and cost a step gamma along `desc`."""
    vs = jnp.concatenate([desc.v, desc.v[-1:]])
    return projection(problem, trajectory.xs + gamma * desc.z, trajectory.us + gamma * vs, gains)


def _regulator_gains(problem, trajectory, lin, regulator):
    """K_r along `trajectory` (linearized as `lin`), shape (N, m, n)."""
    if regulator.method == "continuous":
        return tvlqr(problem.dynamics, trajectory, regulator.Q, regulator.R, regulator.P,
                     problem.params, method="continuous")
    W, WP = regulator.weights(problem, trajectory)
    K = riccati(lin.A, lin.B, W, WP)
    return -jnp.concatenate([K, K[-1:]])


def _gains_along(problem, xs, us, regulator):
    trajectory = Trajectory(problem.ts, xs, us)
    return _regulator_gains(problem, trajectory, linearize(problem, trajectory), regulator)


def _zero_descent(lin) -> LQSolution:
    """The zero direction: a line search along it projects the current curve."""
    K, n, m = lin.B.shape
    dtype = lin.A.dtype
    return LQSolution(z=jnp.zeros((K + 1, n), dtype), v=jnp.zeros((K, m), dtype), ok=jnp.array(True))


def _iterate(problem, guess, loop_kind, *, order, metric, hessian, hessian_every, descent, regulator,
             search, max_steps, first_order_steps, tol, verbose) -> _State:
    """PRONTO's iterations from `guess` (steps 1-5 of the module docstring), as one bounded
    `while_loop` of `loop_kind`, "lax" or "bounded" (differentiable in both modes).

    The loop's first pass projects the guess: a line search along the zero direction from
    an infinite cost, with the regulator linearized along the guess. So the linearization, the
    regulator and the projection each appear once in the traced loop (they dominate the
    compile time of a solve), and once in the solve: the loop carries its last regulator
    gains out (`Solution.gains`). A guess whose projection is not finite costs the search's
    backtracks before the solve stops with `RESULTS.nonfinite`. The loop carries the
    second-order weights between iterations in two cases: with `hessian_every` = k > 1
    (`_ReusedHessian`), computed again at every k-th Newton iteration only; with
    `hessian="bfgs"` (`_BFGSBlocks`), updated at every iteration (`_quasi_newton`). And it
    carries whether the next pass takes the discrete first-order step in place of the
    preferred direction (`direction`): after a failed line search along a second-order step
    (tau > 0), for that pass, from the same iterate (a failed Newton step, whose direction can
    be too long for 25 backtracks, need not end the solve; a cart-pendulum swing-up, 101
    points, stopped so 43% above the optimum that one first-order step and Newton's then
    reached); after one along the continuous direction, for every later pass. The solve
    stops with `RESULTS.line_search_failed` where the discrete first-order step's search fails."""
    stats = Stats.empty(max_steps, guess.xs.dtype)
    N, n, m = guess.xs.shape[0], guess.n, guess.m
    empty = lambda *shape: jnp.zeros(shape, guess.xs.dtype)
    if order == 2 and hessian == "bfgs":
        before = Linearization(A=empty(N - 1, n, n), B=empty(N - 1, n, m), q=empty(N - 1, n), r=empty(N - 1, m),
                               p=empty(n))
        model = _BFGSBlocks(empty(N - 1, n + m, n + m), empty(N - 1, n + m), before)
    elif hessian_every > 1:
        model = _ReusedHessian(empty(N - 1, n + m, n + m), empty(n, n), jnp.array(hessian_every))
    else:
        model = None
    init = _State(guess, jnp.zeros((N, m, n), guess.xs.dtype), jnp.array(jnp.inf, guess.xs.dtype),
                  jnp.array(0), RESULTS.successful, jnp.array(False), stats, jnp.array(False), model)

    def projected(s: _State):
        # Only the first pass starts from an infinite cost; every accepted cost is finite.
        return jnp.isfinite(s.cost)

    def first_order(s, lin, gains):
        """The discrete first-order direction and its tau (0)."""
        return _descent(problem, s.trajectory, lin, 1, metric, hessian, gains, loop_kind)[:2]

    def preferred(s, lin, gains, weights):
        """The direction the options ask for: the second-order one (after `first_order_steps`
        first-order ones; where `s.fallback` holds, tau = 0), or the continuous one."""
        second_order = lambda: _descent(problem, s.trajectory, lin, 2, metric, hessian, gains, loop_kind,
                                        newton_weights=weights, first_order=s.fallback)[:2]
        if order == 2 and first_order_steps > 0:
            return jax.lax.cond(s.step < first_order_steps, lambda: first_order(s, lin, gains), second_order)
        if order == 2:
            return second_order()
        return _descent(problem, s.trajectory, lin, 1, metric, hessian, gains, loop_kind, descent)[:2]

    def direction(s, lin, gains, weights):
        """The descent direction, its tau, and whether it is the discrete first-order step
        taken in place of the preferred one (`preferred`), or order 1's own. Two directions
        can stop a solve that has not converged, so that where their decrement -Dh.zeta falls
        below `tol` the discrete first-order decrement, order 1's stopping test, decides
        instead; for them that step also replaces the preferred one where `s.fallback` holds
        (Newton's is its tau = 0):
        - BFGS's steps (there the blocks restart where it was taken): their decrement depends
          on the blocks, which can overstate the curvature (on the vehicle's sensitivity
          problem the solve stopped at points exact Newton then descended from: 61.3372 to
          61.3294 in 13 iterations, and by 3.6e-4 on `solve.py`'s start). Measured there (701
          points): 126 iterations, 2 of them first-order, to the minimum exact Newton confirms
          in one step; without the restart 230.
        - The continuous direction: near the optimum it no longer decreases the discrete cost
          (Dh.zeta > 0; a planar quadrotor's solve, 101 points, stopped so 1.1% above the
          discrete optimum, reported as a success).
        Under `jax.vmap` of the solver each direction is computed where any member needs it."""
        if order == 1 and descent == "discrete":
            return (*first_order(s, lin, gains), jnp.array(True))
        if descent == "discrete" and hessian != "bfgs":
            return (*preferred(s, lin, gains, weights), jnp.array(False))
        zero = jnp.zeros((), lin.A.dtype)
        desc, tau = jax.lax.cond(eqxi.unvmap_all(s.fallback), lambda: (_zero_descent(lin), zero),
                                 lambda: preferred(s, lin, gains, weights))
        check = s.fallback | (-_dh_zeta(lin, desc) < tol)
        first, _ = jax.lax.cond(eqxi.unvmap_any(check), lambda: first_order(s, lin, gains), lambda: (desc, tau))
        pick = lambda a, b: jnp.where(check, a, b)
        return jax.tree.map(pick, first, desc), jnp.where(check, zero, tau), check

    def reused_weights(s, lin, gains, first_pass):
        """With `hessian_every` > 1: Newton's weights for this iteration, and the state's
        `model` after it. Under `jax.vmap` of the solver they are computed when any member
        needs them (each member takes them only if it does)."""
        W, WP, age = s.model.W, s.model.WP, s.model.age
        newton_step = ~first_pass & (s.step >= first_order_steps)
        fresh = newton_step & (age >= hessian_every)
        new = jax.lax.cond(eqxi.unvmap_any(fresh),
                           lambda: _lagrangian_model(problem, s.trajectory, lin, gains, hessian),
                           lambda: (W, WP))
        W, WP = (jnp.where(fresh, a, b) for a, b in zip(new, (W, WP)))
        age = jnp.where(fresh, 1, age + newton_step.astype(age.dtype))
        return (W, WP), _ReusedHessian(W, WP, age)

    def bfgs_weights(s, lin, gains, W1):
        """With `hessian="bfgs"`: the quasi-Newton weights for this iteration, and the state's
        `model` after it. The blocks start as the first-order metric's, `W1`, at the first iteration
        (s.step = 0: every later pass follows an accepted step) and take a damped BFGS update at
        every iteration after it, first-order steps included; W_P is the terminal cost's Hessian."""
        before = s.model
        xu = stacked(s.trajectory)
        lam = costate(lin, gains)[1:]
        y = lagrangian_gradients(lin, lam) - lagrangian_gradients(before.lin, lam)
        W = jnp.where(s.step > 0, damped_bfgs(before.W, xu - before.xu, y), W1)
        WP = jax.hessian(problem.cost.terminal)(s.trajectory.xs[-1])
        return (W, WP), _BFGSBlocks(W, xu, lin)

    def body(s: _State) -> _State:
        lin = linearize(problem, s.trajectory)
        gains = _regulator_gains(problem, s.trajectory, lin, regulator)
        first_pass = ~projected(s)
        bfgs = order == 2 and hessian == "bfgs"
        if bfgs:
            W1 = metric_weights(problem, s.trajectory, metric)[0]
            weights, model = bfgs_weights(s, lin, gains, W1)
        elif hessian_every > 1:
            weights, model = reused_weights(s, lin, gains, first_pass)
        else:
            weights, model = None, s.model
        desc, tau, first = jax.lax.cond(
            first_pass, lambda: (_zero_descent(lin), jnp.zeros((), lin.A.dtype), jnp.array(False)),
            lambda: direction(s, lin, gains, weights))
        if bfgs:  # the blocks restart where the first-order step replaced theirs
            model = eqx.tree_at(lambda b: b.W, model, jnp.where(first, W1, model.W))
        dh = _dh_zeta(lin, desc)
        converged = ~first_pass & (-dh < tol)

        found = search(lambda gamma: _trial(problem, s.trajectory, desc, gains, gamma), s.cost, dh,
                       loop_kind, skip=converged)
        take = ~converged & found.accepted
        # A failed search along another direction than the discrete first-order step: the next
        # pass takes that step from the same iterate (with descent="continuous" every later pass).
        if order == 2:  # the first-order step by its model too: tau = 0, or BFGS's first blocks
            first = first | (tau == 0) | ((s.step == 0) if bfgs else False)
        retry = ~first_pass & ~converged & ~found.accepted & ~first
        fallback = (s.fallback | retry) if descent == "continuous" else retry
        trajectory = jax.tree.map(lambda a, b: jnp.where(take, a, b), found.trajectory, s.trajectory)
        cost = jnp.where(take, found.cost, s.cost)
        result = RESULTS.where(converged | take | retry, RESULTS.successful, RESULTS.line_search_failed)
        result = RESULTS.where(jnp.isfinite(dh) & (take | ~first_pass), result, RESULTS.nonfinite)
        # after the check of dh, which a failed factor's nans make non-finite too
        result = RESULTS.where(desc.ok, result, RESULTS.riccati_failed)
        # a regulator whose recursion broke down on a finite linearization (a bad R under jit)
        finite = lambda *arrays: jnp.all(jnp.stack([jnp.all(jnp.isfinite(a)) for a in arrays]))
        result = RESULTS.where(finite(lin.A, lin.B) & ~finite(gains), RESULTS.regulator_failed, result)
        i = s.step
        step = i + (take & ~first_pass).astype(int)
        record = lambda history, value: history.at[i].set(jnp.where(first_pass, history[i], value))
        stats = Stats(
            iterations=step,
            cost=s.stats.cost.at[jnp.where(first_pass, 0, i + 1)].set(jnp.where(take, cost, jnp.nan)),
            dh_zeta=record(s.stats.dh_zeta, dh),
            step=record(s.stats.step, jnp.where(take, found.step, 0.0)),
            backtracks=record(s.stats.backtracks, found.backtracks),
            curvature=record(s.stats.curvature, tau),
        )
        if verbose:
            jax.lax.switch(
                jnp.where(first_pass, 0, jnp.where(retry, 1, 2)),
                [lambda: jax.debug.print("pronto guess projected, cost {c:.10e}", c=found.cost),
                 lambda: jax.debug.print("pronto {i:4d}  line search failed (Dh.zeta {d:.3e}, tau {o:.2f}): "
                                         "the discrete first-order step next, from the same iterate", i=i, d=dh, o=tau),
                 lambda: jax.debug.print(
                     "pronto {i:4d}  cost {c:.10e}  Dh.zeta {d:.3e}  gamma {g:.3e}  tau {o:.2f}",
                     i=i, c=cost, d=dh, g=stats.step[i], o=tau)],
            )
        return _State(trajectory, gains, cost, step, result, ~take & ~retry, stats, fallback, model)

    def cond(s: _State):
        return ~s.done & ((s.step < max_steps) | ~projected(s))

    # passes: the guess's projection, max_steps steps, and the failed searches before a
    # first-order step (at order 2 before any step; with descent="continuous" one)
    passes = 1 + max_steps * (2 if order == 2 else 1) + int(descent == "continuous")
    return eqxi.while_loop(cond, body, init, max_steps=passes, kind=loop_kind)


def _check_model(order, hessian):
    """Raise `ValueError` for an `order` other than 1 or 2, an unknown `hessian`, or one other
    than "exact" (the default) without `order=2` (`pronto`'s and `descent_profile`'s check)."""
    if order not in (1, 2):
        raise ValueError(f"`order` must be 1 or 2, got {order!r}.")
    if hessian not in ("sampled", "exact", "bfgs"):
        raise ValueError(f"`hessian` must be 'exact', 'sampled' or 'bfgs', got {hessian!r}.")
    if hessian != "exact" and order != 2:
        raise ValueError(f"`hessian={hessian!r}` sets the second-order model: pass `order=2`.")


def _regulator_and_search(regulator, search):
    """`regulator` and `search`, None made the defaults `Regulator()` and `Armijo()`; `TypeError`
    for any other type (`pronto`'s and `descent_profile`'s check)."""
    regulator = Regulator() if regulator is None else regulator
    search = Armijo() if search is None else search
    if not isinstance(regulator, Regulator):
        raise TypeError(f"`regulator` must be a `jaxsens.Regulator`, got {type(regulator).__name__}.")
    if not isinstance(search, Armijo):
        raise TypeError(f"`search` must be a `jaxsens.Armijo`, got {type(search).__name__}.")
    return regulator, search


OFF_GRID = ("`guess.ts` is not the problem's grid `problem.ts`: pass a Trajectory on that grid "
            "(e.g. `problem.simulate(us)`), or the controls alone.")


# `pronto`'s default tolerance (named, since `_prepare` sees only the arguments passed).
TOL = 1e-8


def _prepare(problem, guess, *, tol=TOL, **options):
    """`pronto`'s arguments as it compiles them (see `_jit.jit`), checked: a `Trajectory` guess,
    where it is concrete, on the problem's grid (to rounding; a traced one is compared at run
    time, `RESULTS.guess_off_grid`), and a concrete guess finite; the guess's states and
    controls arrays in the problem's dtype (a weakly typed guess, as `jnp.full` makes, or a
    list would compile a program of its own), and `tol` an array of that dtype too (one program
    serves every tolerance)."""
    if isinstance(guess, Trajectory) and (jnp.shape(guess.ts) != problem.ts.shape
                                          or not same_grid(guess.ts, problem.ts)):
        raise ValueError(OFF_GRID)
    arrays = (guess.xs, guess.us) if isinstance(guess, Trajectory) else (guess,)
    if is_concrete(*arrays) and not all(np.all(np.isfinite(np.asarray(a))) for a in arrays):
        raise ValueError("`guess` holds nan or inf values: pass finite controls (or a finite Trajectory).")
    if not isinstance(tol, (numbers.Real, jax.Array, np.ndarray)):
        raise TypeError(f"`tol` must be a number, got {type(tol).__name__}.")
    if is_concrete(tol) and not np.all(np.asarray(tol) >= 0):
        raise ValueError(f"`tol` must be >= 0 (0 iterates until `max_steps` or the line search stops), got {tol}.")
    as_array = lambda a: jnp.asarray(a, problem.x0.dtype)
    if isinstance(guess, Trajectory):
        guess = eqx.tree_at(lambda g: (g.xs, g.us), guess, (as_array(guess.xs), as_array(guess.us)))
    else:
        guess = as_array(guess)
    return (problem, guess), dict(options, tol=as_array(tol))


@jit(prepare=_prepare)
def pronto(
    problem: Problem,
    guess,
    *,
    order: int = 1,
    metric: str = "cost",
    hessian: str = "exact",
    hessian_every: int = 1,
    descent: str = "discrete",
    regulator: Regulator | None = None,
    search: Armijo | None = None,
    max_steps: int = 100,
    first_order_steps: int = 0,
    tol: float = TOL,
    throw: bool = True,
    verbose: bool = False,
    adjoint: AbstractAdjoint = ImplicitAdjoint(),
) -> Solution:
    """Solve `problem` with PRONTO from `guess`; every iterate is a feasible trajectory.

    **Arguments:**
    - `problem`: a `Problem`.
    - `guess`: a `Trajectory` on the problem's grid (any curve: it is projected first; a
      feasible one is its own projection) or a control sequence of shape (N, m), which is
      the curve (x0 held at every grid point, the controls) projected: the regulator along
      that curve pulls the state towards x0, so a control guess starts from neither its own
      open-loop rollout nor, in general, near it. To start from that rollout, pass
      `problem.simulate(us)`: better where the open loop is stable (the vehicle's sensitivity
      problem from its standard optimum), far worse where it is not (a pendulum swing-up).
    - `order`: 1 (the paper's first-order step) or 2 (Newton's step; where its model is not
      positive definite, the largest fraction tau of its curvature that is, down to tau = 0,
      the first-order step; `Solution.stats.curvature` records tau). Where the line search
      along a step with tau > 0 fails, the first-order step is taken from the same iterate
      instead (its entry in `Stats` replaces the failed search's), and the solve ends with
      `line_search_failed` only where that step's search fails too.
    - `metric`: the first-order model: `"cost"` (the cost's curvature: `QuadraticCost`'s Q, R
      and P; for a cost that is not `convex`, shifted to semidefinite where it is not, see
      `AbstractCost`) or `"identity"`.
    - `hessian`: the second-order model, with `order=2`:
      - `"exact"` (the default): the discrete problem's own Hessian, so exact Newton steps and
        quadratic convergence;
      - `"sampled"`: continuous PRONTO's Hessian of l + lambda' f at the grid points, which
        needs no second derivatives through the integrator's stages but converges linearly;
      - `"bfgs"`: no second derivatives at all. Each interval's block of the Lagrangian
        Hessian is estimated from the change of its gradient between iterates by a damped
        BFGS update (`_quasi_newton`), starting from the first-order metric's weights, so the
        first step is the first-order one. The model is convex where those weights are
        positive definite and the terminal cost's Hessian semidefinite (the paper's Q, R, P),
        so it needs no damping; convergence is superlinear at best. Where the BFGS step's
        decrement falls below `tol` the first-order step is taken and the blocks restart, so
        the solve stops on the first-order decrement. Derivatives of the solution
        (`ImplicitAdjoint`) still use the exact Hessian at the optimum. A method for warm
        starts where the exact Hessian is expensive (third derivatives of the dynamics, as
        on the vehicle's sensitivity problem: README, "Second order"); from cold starts it
        can end in worse minima than Newton's.
    - `hessian_every`: with `order=2`, compute the Lagrangian Hessian at every this many
      Newton iterations and reuse it in between (the linearization, gradient and regulator
      stay fresh at each: Shamanskii's chord steps, superlinear near a minimum). It pays where
      the Hessian is most of an iteration (the vehicle's sensitivity problem: 2 made its solve
      1.4x faster); from cold starts it can take more iterations to worse minima.
    - `descent`: how the first-order LQ problem is solved: `"discrete"` (its exact
      discretization, a Riccati recursion) or `"continuous"` (the continuous-time Riccati,
      affine and z ODEs integrated by diffrax, mapped onto the discrete trajectories' tangents
      by the projection's derivative; `order=1` only). The continuous direction differs from
      the discrete one by O(dt), so near the optimum it no longer decreases the discrete cost,
      or too little for its line search: where its decrement -Dh.zeta falls below `tol`, and
      after its first failed line search, the step is the discrete one, and the solve stops on
      the discrete decrement, at the discrete problem's optimum.
    - `regulator`: the projection's LQR weights (`Regulator`; None: `Regulator()`).
    - `search`: the line search (`Armijo`; None: `Armijo()`, backtracking from gamma = 1;
      `Armijo(max_step=4)` also extrapolates after a full step, for steps whose model
      overstates the curvature along them, as `hessian="bfgs"`'s blocks do on the vehicle's
      sensitivity problem: see `Armijo`).
    - `max_steps`: the most descent iterations (0: only project the guess; as for any solve
      stopped by `max_steps`, the result is then `pronto_max_steps_reached`: pass `throw=False`).
      Sensitivity problems and swing-ups from far can need more than the default 100.
    - `first_order_steps`: with `order=2`, take this many first-order iterations before the
      Newton ones (a hybrid schedule: cheap steps far from the minimum).
    - `tol`: stop when -Dh(xi).zeta < tol (a number or a scalar array, taken in the problem's
      dtype: one compiled solve serves every value). It is not differentiated: derivatives of
      the solution with respect to `tol` are zero.
    - `throw`: raise at the end unless the solve succeeded (else read `Solution.result`). The
      error is equinox's `EquinoxRuntimeError` with the `RESULTS` message, also inside your
      own `equinox.filter_jit`; inside a plain `jax.jit` JAX reports it as a `JaxRuntimeError`
      from a callback: use `equinox.filter_jit`, or `throw=False` and `Solution.status`.
    - `verbose`: print each iteration from inside jit.
    - `adjoint`: how derivatives of the solution are computed: `ImplicitAdjoint()` (the
      default: the implicit function theorem at the optimum, one LQ solve per direction) or
      `UnrolledAdjoint()` (through the iterations).

    **Returns:** a `Solution`.

    **Raises:** `ValueError` for a guess of the wrong shape, off the problem's grid or (where
    concrete) not finite, dynamics or a running cost of the wrong output shape or dtype,
    references of the wrong size, regulator weights of the wrong shape, or a bad `order`,
    `metric`, `hessian` (or one other than "exact" without `order=2`), `hessian_every`,
    `descent`, `max_steps`, `first_order_steps` or `tol`; `TypeError` for a `regulator`,
    `search`, `adjoint` or `tol` of the wrong type; with `throw=True`, an error naming the
    `RESULTS` code. A traced guess off the grid (under your jit) is found at run time: the
    result is then `guess_off_grid`.

    **Warns:** `UserWarning` (when it compiles) if the dynamics are `augment_sensitivity`'s and
    do not depend on a parameter that they differentiate by, or if it solves in float32 with
    JAX's float64 disabled (its default).
    """
    if not isinstance(max_steps, numbers.Integral) or max_steps < 0:
        raise ValueError(f"`max_steps` must be a non-negative Python int (0 projects the guess), got {max_steps!r}.")
    _check_model(order, hessian)
    if metric not in ("cost", "identity"):
        raise ValueError(f"`metric` must be 'cost' or 'identity', got {metric!r}.")
    if descent not in ("discrete", "continuous"):
        raise ValueError(f"`descent` must be 'discrete' or 'continuous', got {descent!r}.")
    if descent == "continuous" and order != 1:
        raise ValueError("`descent='continuous'` is a first-order method: pass `order=1`.")
    regulator, search = _regulator_and_search(regulator, search)
    if not isinstance(adjoint, AbstractAdjoint):
        raise TypeError(f"`adjoint` must be `jaxsens.ImplicitAdjoint()` or `jaxsens.UnrolledAdjoint()`, "
                        f"got {type(adjoint).__name__}.")
    if not isinstance(first_order_steps, numbers.Integral) or first_order_steps < 0:
        raise ValueError(f"`first_order_steps` must be a non-negative Python int, got {first_order_steps!r}.")
    if first_order_steps > 0 and order != 2:
        raise ValueError("`first_order_steps` schedules first-order steps before Newton's: pass `order=2`.")
    if not isinstance(hessian_every, numbers.Integral) or hessian_every < 1:
        raise ValueError(f"`hessian_every` must be a positive Python int, got {hessian_every!r}.")
    if hessian_every > 1 and order != 2:
        raise ValueError("`hessian_every` reuses Newton's Hessian: pass `order=2`.")
    if hessian_every > 1 and hessian == "bfgs":
        raise ValueError("`hessian_every` sets how often Newton's Hessian is computed, and `hessian='bfgs'` "
                         "never computes it: leave `hessian_every` at 1.")
    # traced grids are compared here, in the solve (`RESULTS.guess_off_grid`: no host callback,
    # which would keep the solve out of JAX's persistent cache)
    off = isinstance(guess, Trajectory) and off_grid(guess.ts, problem.ts, jnp)
    guess = _as_guess(problem, guess)
    problem.check_functions(guess.m)
    warn_unused_parameters(problem, guess.m)
    if problem.x0.dtype == jnp.float32 and not jax.config.jax_enable_x64:
        warn("pronto is solving in float32, JAX's default: its Riccati equations and line search lose "
             "digits (a sensitivity solve can end in `line_search_failed`); enable float64 at startup, "
             "`jax.config.update('jax_enable_x64', True)`, or filter this warning if float32 is meant.")
    regulator.check_shapes(problem.n, guess.m)
    problem = with_closed_over_tracers_as_leaves(problem, guess.m)

    solve = jtu.Partial(_iterate, order=order, metric=metric, hessian=hessian,
                        hessian_every=int(hessian_every), descent=descent,
                        regulator=regulator, search=search, max_steps=max_steps,
                        first_order_steps=first_order_steps, tol=tol, verbose=verbose)
    final = adjoint.apply(solve, problem, guess)
    result = RESULTS.where(final.done, final.result, RESULTS.pronto_max_steps_reached)
    result = RESULTS.where(off, RESULTS.guess_off_grid, result)
    # The loop's last gains, differentiated as the gains along the final trajectory: their
    # value is that (unless the solve stopped at max_steps), without tracing it again.
    gains = carried(final.gains, problem, final.trajectory.xs, final.trajectory.us, regulator, fn=_gains_along)
    sol = Solution(final.trajectory, gains, final.cost, result, final.stats)
    if throw:
        sol = result.error_if(sol, result != RESULTS.successful)
    return sol
