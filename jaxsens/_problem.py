"""The optimal control problem: minimize h(xi) subject to x' = f(t, x, u, p), x(T0) = x0."""

import numbers
from collections.abc import Callable

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float, PyTree

from ._constraints import AbstractConstraint, Bounds
from ._cost import AbstractCost, QuadraticCost
from ._integrate import RK4, DiscreteMap, check_solver, interval_flow
from ._jit import jit
from ._misc import as_pytree_callable, check_dynamics, floating, is_concrete
from ._simulate import rollout
from ._trajectory import Trajectory, check_grid


def _with_final_time(cost, T):
    """`cost` with every `QuadraticCost` in it (the cost itself, or a `SensitivityCost`'s base)
    evaluating its terminal reference at the grid's last time T, also one taken from a problem
    on another horizon."""

    def at_T(c):
        return eqx.tree_at(lambda c: c.T, c, T, is_leaf=lambda x: x is None) if isinstance(c, QuadraticCost) else c

    return jax.tree.map(at_T, cost, is_leaf=lambda x: isinstance(x, QuadraticCost))


class Problem(eqx.Module):
    """An optimal control problem on a time grid.

        minimize   h(xi) = integral_{ts[0]}^{ts[-1]} l(t, x, u) dt + m(x(ts[-1]))
        subject to x' = f(t, x, u, params),  x(ts[0]) = x0,

    with the controls held constant over each interval of `ts` (see `Trajectory`).

    **Arguments:**

    - `dynamics`: `f(t, x, u, params) -> x'`, a plain (jit-traceable) JAX function.
    - `cost`: an `AbstractCost` (e.g. `QuadraticCost`) or any object with `running(t, x, u)` and
      `terminal(x)`.
    - `x0`: the initial state, shape (n,).
    - `ts`: the grid that trajectories live on, shape (N,), strictly increasing.
      `x0` and `ts` are brought to one floating-point dtype (their promotion, or JAX's default
      float if both are integers), the problem's dtype: the states, controls and costs of its
      solves have it.
    - `params`: the nominal parameters, any pytree of arrays (vmappable, differentiable).
      Python floats in it are stored as (weakly typed) arrays, so that `pronto` traces them
      and compiles once for all their values; `with_constant_params` compiles them in as
      constants instead.
    - `solver`: the explicit Runge-Kutta solver used on each interval (default `RK4()`;
      `diffrax.Euler()`, or a diffrax one built with `scan_kind="bounded"`, as
      `diffrax.Tsit5(scan_kind="bounded")`).
    - `substeps`: Runge-Kutta steps per grid interval (default 1).
    - `constraints`: path constraints c(t, x, u, params) <= 0 imposed at every grid point, a
      list of `Bounds` and `Inequality` (default none); `pronto` then solves by its barrier
      method (`Barrier`) and reports `Solution.max_violation`.

    **Raises:** `ValueError` if `x0` is not a vector, `ts` is not a finite increasing grid, the
    cost's weights do not match `x0`, or `substeps` is not a positive integer; `TypeError` if
    `cost` has no `running` and `terminal` methods, `solver` is not an explicit one-step
    Runge-Kutta method (`_integrate.check_solver`) or a constraint is not an
    `AbstractConstraint`; `ValueError` if x0 violates the state `Bounds`; `pronto`
    raises if `dynamics` does not return a vector of the state's shape and dtype, the running
    cost a scalar of that dtype, or the terminal cost a scalar.
    """

    dynamics: Callable
    cost: AbstractCost
    x0: Float[Array, " n"]
    ts: Float[Array, " N"]
    params: PyTree
    solver: diffrax.AbstractSolver = eqx.field(static=True, default=RK4())
    substeps: int = eqx.field(static=True, default=1)
    constraints: tuple = ()

    def __init__(
        self,
        dynamics,
        cost,
        x0,
        ts,
        params=None,
        *,
        solver: diffrax.AbstractSolver = RK4(),
        substeps=1,
        constraints=(),
    ):
        self.dynamics = as_pytree_callable(dynamics)
        x0, ts = jnp.asarray(x0), jnp.asarray(ts)
        dtype = floating(jnp.promote_types(x0.dtype, ts.dtype))  # integer states or times: floats
        self.x0, self.ts = x0.astype(dtype), ts.astype(dtype)
        cost = _with_final_time(cost, self.ts[-1])
        if not all(callable(getattr(cost, name, None)) for name in ("running", "terminal")):
            raise TypeError(
                f"`cost` must be a `QuadraticCost`, another `AbstractCost`, or an object with "
                f"`running(t, x, u)` and `terminal(x)` methods; got {type(cost).__name__}."
            )
        check_solver(solver)
        self.cost = cost
        self.params = jax.tree.map(lambda leaf: jnp.asarray(leaf) if type(leaf) is float else leaf, params)
        self.solver = solver
        try:
            whole = int(substeps) == substeps and substeps >= 1
        except (TypeError, ValueError):
            whole = False
        if not whole:
            raise ValueError(f"`substeps` must be a positive integer, got {substeps!r}.")
        self.substeps = int(substeps)
        constraints = (constraints,) if isinstance(constraints, AbstractConstraint) else tuple(constraints)
        for c in constraints:
            if not isinstance(c, AbstractConstraint):
                raise TypeError(
                    f"`constraints` takes `jaxsens.Bounds(...)` and `jaxsens.Inequality(fn)` objects, got a "
                    f"{type(c).__name__}: wrap a function c(t, x, u, params) as `jaxsens.Inequality(c)`."
                )
            if isinstance(c, Bounds):
                c.check_initial_state(self.x0)
        self.constraints = constraints

    def __check_init__(self):
        if self.x0.ndim != 1:
            raise ValueError(f"`x0` must be a vector of shape (n,), got shape {self.x0.shape}.")
        check_grid(self.ts)
        if isinstance(self.cost, QuadraticCost) and self.cost.Q.shape[0] != self.n:
            k = self.cost.Q.shape[0]
            raise ValueError(
                f"the cost's Q is {self.cost.Q.shape} but `x0` has {self.n} states: they must agree, "
                f"and with the dynamics' state: pass an `x0` of shape ({k},) or a ({self.n}, {self.n}) "
                f"Q (and P), whichever is wrong."
            )

    @property
    def n(self) -> int:
        return self.x0.shape[0]

    @property
    def discrete(self) -> bool:
        """Whether the problem is in discrete form: its dynamics a `DiscreteMap` (`DiscreteProblem`)."""
        return isinstance(self.dynamics, DiscreteMap)

    @property
    def stage_weights(self) -> Float[Array, " N-1"]:
        """The weight of each interval's running cost per unit of l: dt_k for a continuous problem
        (the integral of l), 1 for a discrete one (the sum of the stage costs). The first-order
        model and the regulator weigh their Q and R by it."""
        dt = jnp.diff(self.ts)
        return jnp.ones_like(dt) if self.discrete else dt

    def _check_controls(self, m: int, given: str):
        """Raise `ValueError` unless a `QuadraticCost`'s R is (m, m) for the m controls `given`."""
        if isinstance(self.cost, QuadraticCost) and self.cost.R.shape[0] != m:
            k = self.cost.R.shape[0]
            raise ValueError(
                f"{given} has {m} controls but the cost's R is {self.cost.R.shape}: they must agree, and "
                f"with the dynamics' controls: pass controls of shape (N, {k}) or an R of shape ({m}, {m}), "
                f"whichever is wrong."
            )

    def check_functions(self, m: int):
        """Raise `ValueError` unless the dynamics and the cost accept m controls and return
        the problem's shapes and dtype."""
        if isinstance(self.cost, QuadraticCost):
            self._check_controls(m, "the guess")
            self.cost.check_references(self.ts[0], self.n, m)
        u = jnp.zeros(m, self.x0.dtype)
        out = check_dynamics(self.dynamics, self.ts[0], self.x0, u, self.params, "`x0`")
        dtype = self.x0.dtype
        running = jax.eval_shape(self.cost.running, self.ts[0], self.x0, u)
        if not isinstance(running, jax.ShapeDtypeStruct):
            raise ValueError(f"the cost's `running(t, x, u)` must return a scalar array, got {type(running).__name__}.")
        for name, got in (("`dynamics(t, x, u, params)`", out), ("the cost's `running(t, x, u)`", running)):
            if got.dtype != dtype:
                raise ValueError(
                    f"{name} returned {got.dtype} for the problem's {dtype} states (the dtype of "
                    f"`x0` and `ts`): give `params`, the cost's weights and reference, and any "
                    f"constant in the functions in {dtype}, or `x0` and `ts` in {got.dtype}."
                )
        if running.shape != ():
            raise ValueError(f"the cost's `running(t, x, u)` returned shape {running.shape}; it must return a scalar.")
        terminal = jax.eval_shape(self.cost.terminal, self.x0)
        if not isinstance(terminal, jax.ShapeDtypeStruct) or terminal.shape != ():
            raise ValueError(
                f"the cost's `terminal(x)` returned {jax.tree.map(lambda a: a.shape, terminal)}; "
                f"it must return a scalar."
            )

    def interval(self, k, x, u):
        """(x_{k+1}, c_k) = Phi_k(x, u): the state and running cost over interval k."""
        return interval_flow(
            self.dynamics,
            self.solver,
            self.substeps,
            k,
            self.ts[k],
            self.ts[k + 1],
            x,
            u,
            self.params,
            running=self.cost.running,
        )

    def simulate(self, us) -> Trajectory:
        """The feasible trajectory of the controls `us` (N, m) applied open loop from x0,
        x_{k+1} = Phi_k(x_k, u_k), by the problem's integrator: a guess that `pronto` starts
        from as it is (it is its own projection). The last control never acts (the grid's
        intervals end at its last point): the returned `us[-1]` is `us[-2]`, `Trajectory`'s
        convention.

        **Raises:** `ValueError` if `us` is not of shape (N, m) on the problem's grid, with m
        the size of a `QuadraticCost`'s R."""
        us = jnp.asarray(us)
        N = self.ts.shape[0]
        if us.ndim != 2 or us.shape[0] != N:
            raise ValueError(f"`us` must have shape (N, m) = ({N}, m) on the problem's grid, got {us.shape}.")
        self._check_controls(us.shape[1], "`us`")
        curve = Trajectory(self.ts, jnp.broadcast_to(self.x0, (N, self.n)), us)
        return rollout(self.dynamics, curve, None, self.params, x0=self.x0, solver=self.solver, substeps=self.substeps)

    def with_constant_params(self) -> "Problem":
        """This problem with every scalar leaf of `params` a Python number, which `pronto`
        compiles into its program as a constant instead of taking it as an input.

        `pronto` compiles with `equinox.filter_jit`, which traces the array leaves of its
        arguments and treats the others as static, so the arithmetic on these parameters is
        done once, while tracing or by XLA's constant folding (`scalarize` traces its
        arguments, numbers too, so it does not fold them itself), instead of at every
        evaluation of the dynamics. On the vehicle's sensitivity problem (701
        points) a linearization takes 36 instead of 45 ms and the BFGS solve 1.2x less time,
        to the same iterates. The price: a solve compiles
        again for other parameter values (they are part of the program, as under
        `filter_jit` any Python number is), and there are no derivatives with respect to
        them (differentiate the problem as it was). Leaves of other shapes stay arrays, and
        a problem passed through `jax.jit` (which traces every leaf) gains nothing.

        **Raises:** `ValueError` if `params` holds traced values (call it outside `jax.jit`).
        """
        leaves = jax.tree.leaves(self.params)
        if not is_concrete(*leaves):
            raise ValueError(
                "`with_constant_params` needs concrete parameters: call it outside "
                "`jax.jit` and other transformations, on the problem you then solve."
            )
        if not leaves:
            return self

        def constant(leaf):
            scalar = isinstance(leaf, (jax.Array, np.ndarray, np.generic)) and np.shape(leaf) == ()
            return leaf.item() if scalar else leaf

        return eqx.tree_at(lambda p: p.params, self, jax.tree.map(constant, self.params))

    def cost_of(self, trajectory: Trajectory) -> Float[Array, ""]:
        """h(xi) of a feasible trajectory, by the same quadrature as the solver (compiled)."""
        return _cost_of(self, trajectory)


@jit
def _cost_of(problem: Problem, trajectory: Trajectory):
    k = jnp.arange(problem.ts.shape[0] - 1)
    _, c = jax.vmap(problem.interval)(k, trajectory.xs[:-1], trajectory.us[:-1])
    return jnp.sum(c) + problem.cost.terminal(trajectory.xs[-1])


def DiscreteProblem(step, cost, x0, n_steps: int, params=None, *, ts=None, constraints=()) -> Problem:
    """A problem in discrete form, as a `Problem` whose dynamics are a `DiscreteMap`:

        minimize   h = sum_{k=0}^{N-1} l(t_k, x_k, u_k) + m(x_N)
        subject to x_{k+1} = step(k, x_k, u_k, params),  x_0 = x0,

    with N = `n_steps`. Every solver, tool and strategy that applies to the discrete form takes
    it as it takes a continuous problem (`pronto` with `FirstOrder`, `Newton(hessian="exact")`,
    `BFGS`; `with_sensitivity`, whose S_{k+1} = F_x S_k + F_p; `tvlqr`, `rollout`, `sweep` and
    the implicit derivatives); those that need continuous time say so (`Newton(hessian="sampled")`,
    `ContinuousFirstOrder`, `Regulator(method="continuous")`). The running cost's weights act per
    step (`Problem.stage_weights` is 1), so a `QuadraticCost` is the summed stage cost
    1/2 dx' Q dx + dx' N du + 1/2 du' R du + q' dx + r' du.

    **Arguments:**

    - `step`: `step(k, x, u, params) -> x_next`, a plain JAX function; k is the step index (an
      integer array).
    - `cost`: as for `Problem` (its `running(t, x, u)` is the stage cost at t = ts[k]).
    - `x0`: the initial state, shape (n,).
    - `n_steps`: the number of steps N >= 1; trajectories have N + 1 points.
    - `params`: the parameters of `step` (a pytree of arrays; vmappable, differentiable).
    - `ts`: the times of the N + 1 points, for plotting and for time-varying references
      (default 0, 1, ..., N).
    - `constraints`: as for `Problem`, c(t, x_k, u_k, params) <= 0 at every point, t = ts[k]
      (the step index k with the default `ts`).

    **Raises:** `ValueError` for an `n_steps` that is not a positive int, or a `ts` that is not
    of its N + 1 points; as `Problem` does for the rest. `pronto` raises `ValueError` where `step`
    returns another shape than the state's.
    """
    if isinstance(n_steps, bool) or not isinstance(n_steps, numbers.Integral) or n_steps < 1:
        raise ValueError(f"`n_steps` must be a positive int (the number of steps of the map), got {n_steps!r}.")
    if ts is None:
        ts = jnp.arange(n_steps + 1)
    elif jnp.shape(ts) != (n_steps + 1,):
        raise ValueError(
            f"`ts` must hold the n_steps + 1 = {n_steps + 1} times of the points, got shape {jnp.shape(ts)}."
        )
    return Problem(DiscreteMap(as_pytree_callable(step)), cost, x0, ts, params, constraints=constraints)
