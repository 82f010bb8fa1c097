"""Integration of the dynamics over one grid interval, with diffrax's Runge-Kutta steps.

Over an interval [t_k, t_{k+1}) the control is held at u_k, so the right-hand side is smooth and
a fixed number of explicit Runge-Kutta steps (`substeps`, default one) is accurate; the kinks of
the control sit exactly on the step boundaries. Together with the state, the same steps
integrate the running cost as a quadrature state:

    x' = f(t, x, u_k, p),   c' = l(t, x, u_k),   x(t_k) = x_k,  c(t_k) = 0,

giving the interval map (x_{k+1}, c_k) = Phi_k(x_k, u_k). Its exact Jacobians (by `jax.jacfwd`)
are the discrete linearization that PRONTO's LQ subproblems use.
"""

from typing import ClassVar

import diffrax
import jax.numpy as jnp
import numpy as np


_rk4_tableau = diffrax.ButcherTableau(
    c=np.array([0.5, 0.5, 1.0]),
    b_sol=np.array([1 / 6, 1 / 3, 1 / 3, 1 / 6]),
    b_error=np.zeros(4),
    a_lower=(np.array([0.5]), np.array([0.0, 0.5]), np.array([0.0, 0.0, 1.0])),
)


class RK4(diffrax.AbstractERK):
    """The classical fourth-order Runge-Kutta method, as a diffrax solver (fixed steps only).

    Its stages run in a `"bounded"` loop, which supports forward- and reverse-mode autodiff
    (pass `scan_kind="bounded"` to other diffrax Runge-Kutta solvers used with jaxsens).
    """

    scan_kind: str | None = "bounded"

    tableau: ClassVar[diffrax.ButcherTableau] = _rk4_tableau
    interpolation_cls: ClassVar = diffrax.ThirdOrderHermitePolynomialInterpolation.from_k

    def order(self, terms):
        return 4


def interval_flow(dynamics, solver, substeps, t0, t1, x, u, params, running=None):
    """Integrate x' = f(t, x, u, params) (and c' = running(t, x, u)) from t0 to t1, u held.

    **Returns:** `(x1, c)`: the state at t1 and the integral of `running` (0 if it is None).
    """

    def rhs(t, y, args):
        x, _ = y
        dc = jnp.zeros((), x.dtype) if running is None else running(t, x, u)
        return dynamics(t, x, u, params), dc

    term = diffrax.ODETerm(rhs)
    h = (t1 - t0) / substeps
    y = (x, jnp.zeros((), x.dtype))
    for i in range(substeps):
        ta, tb = t0 + i * h, t0 + (i + 1) * h
        state = solver.init(term, ta, tb, y, None)
        y, *_ = solver.step(term, ta, tb, y, None, state, made_jump=False)
    return y
