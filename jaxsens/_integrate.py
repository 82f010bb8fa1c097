"""Integration of the dynamics over one grid interval, with diffrax's Runge-Kutta steps.

Over an interval [t_k, t_{k+1}) the control is held at u_k, so the right-hand side is smooth and
a fixed number of explicit Runge-Kutta steps (`substeps`, default one) is accurate; the kinks of
the control sit exactly on the step boundaries. Together with the state, the same steps
integrate the running cost as a quadrature state:

    x' = f(t, x, u_k, p),   c' = l(t, x, u_k),   x(t_k) = x_k,  c(t_k) = 0,

giving the interval map (x_{k+1}, c_k) = Phi_k(x_k, u_k). Its exact Jacobians (by `jax.jacfwd`)
are the discrete linearization that PRONTO's LQ subproblems use. A stage at t_{k+1} (RK4's last)
is evaluated at the float just below t_{k+1}, so that a time dependence that jumps at grid
points takes its interval's value on all of [t_k, t_{k+1}): a `Trajectory` reference's held
controls, and the vehicle's desired heading at its corners (which `viv.grid` places exactly on
grid points). The IPOPT reference, `benchmarks/casadi_reference.py`, takes the same convention.

The solver is an explicit one-step Runge-Kutta method (`check_solver`): each interval is
integrated by fresh steps, so a multistep or otherwise stateful method would silently run as
its starting step.
"""

import abc
import operator
from collections.abc import Callable
from typing import ClassVar

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np


class RK4(diffrax.AbstractSolver):
    """The classical fourth-order Runge-Kutta method, as a diffrax solver (fixed steps only):

        k_i = f(t0 + c_i h, y0 + h sum_{j<i} a_ij k_j),   y1 = y0 + h sum_i b_i k_i,

    c = (0, 1/2, 1/2, 1), a_21 = a_32 = 1/2, a_43 = 1, b = (1, 2, 2, 1) / 6. By default its four
    stages run in one `jax.lax.scan` over the stage index, which JAX differentiates in both
    modes: on the vehicle's sensitivity problem the exact Newton Hessian traces in under half
    the time it takes through diffrax's `AbstractERK` stage loop (a bounded `while_loop`), to a
    program of about the same size and the same values. With `unroll=True` the stages are
    written out one after the other (the dynamics traced four times, no loop): the faster
    choice for simulation (`rollout`'s default; 1000 rollouts of the scalarized vehicle take
    0.65 instead of 0.95 s), where the program stays small; in PRONTO's derivatives it triples
    the compile of the sensitivity Hessian. Other diffrax
    Runge-Kutta solvers work with jaxsens too when built with `scan_kind="bounded"` (forward-
    and reverse-mode autodiff). Dense output is linear between the step's ends.
    """

    unroll: bool = eqx.field(static=True, default=False)

    term_structure: ClassVar = diffrax.AbstractTerm
    interpolation_cls: ClassVar = diffrax.LocalLinearInterpolation

    a: ClassVar = np.array([[0, 0, 0, 0], [0.5, 0, 0, 0], [0, 0.5, 0, 0], [0, 0, 1, 0]])
    b: ClassVar = np.array([1, 2, 2, 1]) / 6
    c: ClassVar = np.array([0, 0.5, 0.5, 1])

    def order(self, terms):
        return 4

    def init(self, terms, t0, t1, y0, args):
        return None

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        del solver_state, made_jump
        control = terms.contr(t0, t1)
        h = t1 - t0
        # k_i = h f(t0 + c_i h, y_i): `vf_prod` with the control h, in the dtypes of y0
        k = lambda c, y: jax.tree.map(
            lambda y, dy: dy.astype(jnp.result_type(y)), y0, terms.vf_prod(t0 + c * h, y, args, control)
        )
        # Classical RK4's a is zero but for a_{i,i-1} = c_i, so each stage needs only the one
        # before it, y_i = y0 + c_i k_{i-1}: the stages carry k_{i-1} and the running sum of
        # b_j k_j, not a buffer of all the k_j (with which the vehicle's exact Hessians run
        # about 1.3x slower).
        assert np.array_equal(self.a, np.diag(self.c[1:], -1)), "a_{i,i-1} = c_i must be a's only entries"
        scale = lambda w, i, x: jnp.asarray(w, x.dtype)[i] * x

        def stage(carry, i):
            k_before, total = carry
            k_i = k(
                jnp.asarray(self.c, jnp.result_type(h))[i],
                jax.tree.map(lambda y, kb: y + scale(self.c, i, kb), y0, k_before),
            )
            return (k_i, jax.tree.map(lambda s, ki: s + scale(self.b, i, ki), total, k_i)), None

        zeros = jax.tree.map(jnp.zeros_like, y0)
        carry = (zeros, zeros)
        if self.unroll:
            for i in range(len(self.b)):
                carry, _ = stage(carry, i)
        else:
            carry, _ = jax.lax.scan(stage, carry, jnp.arange(len(self.b)))
        y1 = jax.tree.map(operator.add, y0, carry[1])
        return y1, None, dict(y0=y0, y1=y1), None, diffrax.RESULTS.successful

    def func(self, terms, t0, y0, args):
        return terms.vf(t0, y0, args)


def check_solver(solver):
    """Raise `TypeError` unless `solver` is an explicit one-step Runge-Kutta method that jaxsens
    can differentiate through: `RK4`, `diffrax.Euler` or a diffrax `AbstractERK` built with
    `scan_kind="bounded"`."""
    if isinstance(solver, diffrax.AbstractERK):
        if getattr(solver, "scan_kind", None) != "bounded":
            raise TypeError(
                f"`solver={type(solver).__name__}()` must be built with `scan_kind='bounded'` "
                f"(e.g. `diffrax.{type(solver).__name__}(scan_kind='bounded')`): its default stage "
                f"loop has no forward-mode derivatives, which PRONTO's linearization takes."
            )
    elif not isinstance(solver, (RK4, diffrax.Euler)):
        raise TypeError(
            f"`solver` must be an explicit one-step Runge-Kutta method: `jaxsens.RK4()`, "
            f"`diffrax.Euler()` or an explicit diffrax Runge-Kutta solver built with "
            f"`scan_kind='bounded'` (e.g. `diffrax.Tsit5(scan_kind='bounded')`); got "
            f"{type(solver).__name__} (each interval is integrated by fresh steps, so a multistep, "
            f"implicit or stochastic solver does not apply)."
        )


class DiscreteMap(eqx.Module):
    """A discrete-time system x_{k+1} = step(k, x, u, params), k the step index, in the place of
    continuous dynamics (`DiscreteProblem`, `rollout`, `tvlqr`): each interval of the grid is
    one step of the map, and its running cost is the stage cost l(t_k, x_k, u_k), summed, not
    integrated."""

    step: Callable

    def __call__(self, k, x, u, params):
        return self.step(k, x, u, params)


class SampledData(eqx.Module):
    """Continuous dynamics whose input over each grid interval is computed once, at the
    interval's start, from the state and the control there, as a sampled-data law computes
    it: over interval k `interval_flow` integrates `self(t, x, self.hold(k, x_k, u_k), params)`.
    Called with a plain control u, `self(t, x, u, params)` is the law sampled continuously."""

    @abc.abstractmethod
    def hold(self, k, x, u):
        """The input held over interval k, from the state x_k and the control u_k at its start."""

    @abc.abstractmethod
    def __call__(self, t, x, u, params):
        """x' at (t, x), with u held (`hold`'s) or a plain control."""


def first_argument(dynamics, t0):
    """What `dynamics`' first argument is at the grid's start t0: t0, or step 0 of a `DiscreteMap`."""
    return jnp.zeros((), int) if isinstance(dynamics, DiscreteMap) else t0


def interval_flow(dynamics, solver, substeps, k, t0, t1, x, u, params, running=None):
    """Integrate x' = f(t, x, u, params) (and c' = running(t, x, u)) from t0 to t1, u held, over
    interval k; for a `DiscreteMap`, take its step k (and the stage cost at t0). `SampledData`
    dynamics take what their `hold(k, x, u)` computes at t0 in u's place (the cost still u).

    **Returns:** `(x1, c)`: the state at t1 and the integral of `running` (0 if it is None),
    which may return a scalar or an array (integrated element by element).
    """
    if isinstance(dynamics, DiscreteMap):
        c = jnp.zeros((), x.dtype) if running is None else running(t0, x, u)
        return dynamics.step(k, x, u, params), jnp.asarray(c, x.dtype)

    # The last stage's time is the float just below t1 (with t1's derivative), not t1: a time
    # dependence that jumps at t1 takes its value on [t0, t1), the interval's own.
    s0, s1 = jax.lax.stop_gradient((t0, t1))  # nextafter has no derivative rule
    t_end = t1 + (jnp.nextafter(s1, s0) - s1)
    held = dynamics.hold(k, x, u) if isinstance(dynamics, SampledData) else u

    def rhs(t, y, args):
        t = jnp.minimum(t, t_end)
        x, c = y
        dc = jnp.zeros_like(c) if running is None else running(t, x, u)
        return dynamics(t, x, held, params), dc

    term = diffrax.ODETerm(rhs)
    h = (t1 - t0) / substeps
    shape = () if running is None else jax.eval_shape(running, t0, x, u).shape
    y = (x, jnp.zeros(shape, x.dtype))
    for i in range(substeps):
        ta, tb = t0 + i * h, t0 + (i + 1) * h
        state = solver.init(term, ta, tb, y, None)
        y, *_ = solver.step(term, ta, tb, y, None, state, made_jump=False)
    return y
