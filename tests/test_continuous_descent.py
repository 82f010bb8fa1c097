"""`ContinuousFirstOrder`: the first-order step of the continuous-time LQ problem."""

import jax.numpy as jnp
import numpy as np
import pytest
from systems import CART_PENDULUM_PARAMS, cart_pendulum

import jaxsens as js


def test_continuous_descent_slope_is_the_projected_costs_and_it_ends_at_the_discrete_optimum():
    """`ContinuousFirstOrder()` on a nonlinear system (a pendulum on a cart whose acceleration is
    the control, 81 points): the direction's Dh.zeta is the slope of the projected cost along
    it (the z ODE without the projection's derivative gives a slope 2.5% off here, on which
    the solve ends in `line_search_failed`), and the solve ends at the discrete optimum, near
    which the continuous direction is mostly its O(dt) error."""
    cost = js.QuadraticCost(
        Q=np.diag([1.0, 0.5, 0.1, 0.1]),
        R=np.array([[0.05]]),
        P=np.diag([20.0, 5.0, 2.0, 2.0]),
        x_ref=lambda t: jnp.array([1.0, 0.0, 0.0, 0.0]),
    )
    problem = js.Problem(cart_pendulum, cost, jnp.zeros(4), jnp.linspace(0.0, 2.0, 81), CART_PENDULUM_PARAMS)
    discrete = js.pronto(problem, jnp.zeros((81, 1)), tol=1e-12)
    start = problem.simulate(0.5 * discrete.trajectory.us)
    g = 1e-6
    profile = js.descent_profile(problem, start, jnp.array([g, -g]), descent=js.ContinuousFirstOrder())
    slope = (profile.cost[0] - profile.cost[1]) / (2 * g)
    np.testing.assert_allclose(float(profile.dh_zeta), float(slope), rtol=1e-4)
    sol = js.pronto(problem, jnp.zeros((81, 1)), descent=js.ContinuousFirstOrder())
    np.testing.assert_allclose(float(sol.cost), float(discrete.cost), rtol=1e-8)
    with pytest.raises(ValueError, match="metric"):
        js.ContinuousFirstOrder(metric="hessian")
