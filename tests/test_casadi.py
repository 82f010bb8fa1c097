"""Against an independent solver: CasADi + IPOPT on the same discretization (multiple shooting)."""

import sys
from pathlib import Path

import casadi as ca
import jax.numpy as jnp
import numpy as np
import pytest
from systems import obstacle_problem, pendulum_problem

import jaxsens as js

sys.path.insert(0, str(Path(__file__).parents[1] / "benchmarks"))
import casadi_reference  # noqa: E402


def _pendulum_ipopt(ts):
    f = lambda x, u: ca.vertcat(x[1], -9.81 * ca.sin(x[0]) - 0.1 * x[1] + u[0])
    l = lambda t, x, u: 0.5 * ((x[0] - np.pi) ** 2 + 0.1 * x[1] ** 2 + 0.01 * u[0] ** 2)
    m = lambda x: 0.5 * (10 * (x[0] - np.pi) ** 2 + x[1] ** 2)
    return casadi_reference.solve_ms(
        f, l, m, np.zeros(2), ts, np.zeros((len(ts) - 1, 1)), ipopt_options={"print_level": 0}
    )


@pytest.mark.parametrize("order", [1, 2])
def test_pendulum_swing_up_matches_ipopt(order):
    problem = pendulum_problem()
    sol = js.pronto(problem, jnp.zeros((201, 1)), order=order)
    ref = _pendulum_ipopt(np.asarray(problem.ts))
    assert ref["status"] == "Solve_Succeeded"
    assert float(sol.cost) <= ref["cost"] * (1 + 5e-3)
    np.testing.assert_allclose(float(sol.cost), ref["cost"], rtol=1e-6)
    np.testing.assert_allclose(sol.trajectory.us[:-1], ref["us"], atol=1e-3 * np.max(np.abs(ref["us"])))


def test_casadi_vehicle_equals_the_library_vehicle():
    """The hand-derived vehicle of the IPOPT reference (and of the numpy benchmark peers)."""
    import jax

    from jaxsens.models import viv

    xs, us = ca.SX.sym("x", 8), ca.SX.sym("u", 3)
    f = ca.Function("f", [xs, us], [casadi_reference.viv_dynamics(xs, us, casadi_reference.VIV_PARAMS)])
    rng = np.random.default_rng(3)
    for _ in range(20):
        x, u = rng.normal(size=8) * 0.3, rng.normal(size=3) * np.array([10.0, 0.3, 1.0])
        ours = jax.jit(viv.dynamics)(0.0, jnp.asarray(x), jnp.asarray(u), viv.Params())
        np.testing.assert_allclose(np.asarray(f(x, u)).ravel(), ours, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("sensitivity", [False, True])
def test_casadi_vehicle_cost_equals_the_librarys(sensitivity):
    """The IPOPT reference's discretization of the vehicle model's problem is the library's: the same
    grid (`viv_grid`, corners on grid points) and, for any controls, the same discrete cost.
    The desired heading jumps at the corners; the cost agrees only because both take RK4's
    last stage just below the interval's end (at the end itself, 3e-6 apart on this grid)."""
    from jaxsens.models import viv

    ts = casadi_reference.viv_grid(140)
    np.testing.assert_array_equal(ts, viv.grid(140))
    us = np.random.default_rng(0).normal(size=(140, 3)) * np.array([5.0, 0.1, 0.05])
    ref = casadi_reference.discrete_cost(*casadi_reference.viv_problem(ts, sensitivity), ts, us)
    problem = viv.problem(sensitivity=sensitivity, n_intervals=140)
    ours = problem.cost_of(problem.simulate(jnp.vstack([us, us[-1:]])))
    np.testing.assert_allclose(float(ours), ref, rtol=1e-13)


def test_a_non_convex_cost_matches_ipopt():
    """The unicycle past an obstacle (`systems.obstacle_problem`), whose cost's curvature is
    indefinite, solved from zero controls with the default metric and regulator (its curvature
    shifted to semidefinite) and by IPOPT from a straight drive at unit speed (from zero controls
    IPOPT ends in a worse minimum, 0.877 against 0.7347)."""
    problem = obstacle_problem()
    sol = js.pronto(problem, jnp.zeros((101, 2)), order=2, tol=1e-12)
    f = lambda x, u: ca.vertcat(u[0] * ca.cos(x[2]), u[0] * ca.sin(x[2]), u[1])
    l = lambda t, x, u: (
        10 * ca.exp(-((x[0] - 2.5) ** 2 + (x[1] - 0.15) ** 2 - 0.64) / 0.1) + 0.1 * (u[0] ** 2 + u[1] ** 2)
    )
    m = lambda x: 25 * ((x[0] - 5) ** 2 + x[1] ** 2) + 2.5 * x[2] ** 2
    ref = casadi_reference.solve_ms(
        f,
        l,
        m,
        np.zeros(3),
        np.asarray(problem.ts),
        np.tile([1.0, 0.0], (100, 1)),
        ipopt_options={"print_level": 0, "tol": 1e-12},
    )
    assert ref["status"] == "Solve_Succeeded"
    np.testing.assert_allclose(float(sol.cost), ref["cost"], rtol=1e-9)
    np.testing.assert_allclose(sol.trajectory.us[:-1], ref["us"], atol=1e-5)
