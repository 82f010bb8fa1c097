"""Constraints by PRONTO's barrier method, against independent answers: CasADi + IPOPT on the
same discretization, the Bryson-Denham problem's analytic optimum and its derivative in the
bound, finite differences of re-solves; a batch under vmap; bad input named."""

import sys
from pathlib import Path

import casadi as ca
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from systems import pendulum_problem

import jaxsens as js

sys.path.insert(0, str(Path(__file__).parents[1] / "benchmarks"))
import casadi_reference  # noqa: E402

N = 101
TS = np.linspace(0.0, 1.0, N)
TRACES = []


def double_integrator(t, x, u, p):
    TRACES.append(None)
    return jnp.array([x[1], u[0]])


def bryson_denham(bound=1 / 9, u_max=100.0):
    """x'' = u from (x, x') = (0, 1) to (0, -1) at T = 1 (a terminal weight of 1e6 in place of
    the hard end conditions), min 1/2 integral u^2, subject to x <= `bound` and |u| <= `u_max`.
    For bound <= 1/6 the optimum rides the bound, at cost 4 / (9 bound): 4 for 1/9. The control
    bound (far from active at 100) keeps one compiled solve for every case."""
    cost = js.QuadraticCost(np.zeros((2, 2)), np.eye(1), 1e6 * np.eye(2), x_ref=jnp.array([0.0, -1.0]))
    bounds = js.Bounds(u_min=[-u_max], u_max=[u_max], x_max=[bound, np.inf])
    return js.Problem(double_integrator, cost, jnp.array([0.0, 1.0]), TS, constraints=[bounds])


def _ipopt_bryson_denham(bound=1 / 9):
    ref = casadi_reference.solve_ms(
        lambda x, u: ca.vertcat(x[1], u[0]),
        lambda t, x, u: 0.5 * u[0] ** 2,
        lambda x: 0.5e6 * (x[0] ** 2 + (x[1] + 1) ** 2),
        np.array([0.0, 1.0]),
        TS,
        np.zeros((N - 1, 1)),
        x_bounds=([-np.inf, -np.inf], [bound, np.inf]),
    )
    assert ref["status"] == "Solve_Succeeded"
    return ref


@eqx.filter_jit
def _solve(problem):
    return js.pronto(problem, jnp.zeros((N, 1)), order=2, throw=False)


def test_bryson_denham_from_an_infeasible_start_reaches_the_analytic_optimum():
    """Zero controls cross the bound (x = t reaches 1/9 at t = 1/9); the solve ends on the bound,
    feasible, at the analytic cost within 1% and at IPOPT's on the same grid within 1e-5."""
    problem = bryson_denham()
    assert np.max(np.asarray(problem.simulate(jnp.zeros((N, 1))).xs[:, 0])) > 0.5  # far outside
    sol = _solve(problem)
    assert sol.status == "successful" and float(sol.max_violation) <= 1e-6
    assert abs(float(sol.cost) - 4.0) < 0.01 * 4.0
    x = np.asarray(sol.trajectory.xs[:, 0])
    assert np.max(x) <= 1 / 9 + 1e-6 and np.max(x) > 1 / 9 - 1e-4  # on the bound
    np.testing.assert_allclose(float(sol.cost), _ipopt_bryson_denham()["cost"], rtol=1e-5)
    newton_steps = int(np.sum(sol.stage_iterations))
    assert newton_steps < 60, sol.stage_iterations  # tens of Newton steps over all stages


def test_the_derivative_in_the_bound_is_the_analytic_one_and_the_differences_of_re_solves():
    """d cost / d bound through the constrained solve (`ImplicitAdjoint` at the last stage),
    against -4 / (9 bound^2) (the continuous problem's, -36 at 1/9) and central differences of
    re-solved problems."""
    problem = bryson_denham()

    def cost(bound):
        moved = eqx.tree_at(lambda p: p.constraints[0].x_max, problem, jnp.array([bound, jnp.inf]))
        return _solve(moved).cost

    bound, h = 1 / 9, 1e-4
    grad = float(jax.jit(jax.grad(cost))(bound))
    fd = (float(cost(bound + h)) - float(cost(bound - h))) / (2 * h)
    np.testing.assert_allclose(grad, fd, rtol=1e-3)
    np.testing.assert_allclose(grad, -4 / (9 * bound**2), rtol=0.02)


def test_a_batch_of_bounds_under_vmap_equals_the_loop_and_compiles_once():
    bounds = jnp.array([0.1, 1 / 9, 0.13])

    def cost(bound):
        moved = eqx.tree_at(lambda p: p.constraints[0].x_max, bryson_denham(), jnp.array([bound, jnp.inf]))
        sol = js.pronto(moved, jnp.zeros((N, 1)), order=2, throw=False)
        return sol.cost, sol.max_violation, sol.converged

    batched = jax.jit(jax.vmap(cost))
    before = len(TRACES)
    costs, worst, converged = batched(bounds)
    traced = len(TRACES) - before
    assert bool(jnp.all(converged)) and float(jnp.max(worst)) <= 1e-6
    batched(bounds + 0.001)  # other values: no new trace
    assert len(TRACES) - before == traced
    for b, c in zip(bounds, costs):
        np.testing.assert_allclose(c, _solve(bryson_denham(float(b))).cost, rtol=1e-9)
    np.testing.assert_allclose(costs, 4 / (9 * bounds), rtol=0.01)  # every bound <= 1/6 is ridden


def test_no_feasible_trajectory_is_reported_as_infeasible_not_as_an_optimum():
    """With |u| <= 1 the state cannot turn from x' = 1 before x = 1/2 > 1/9: no trajectory is
    feasible, and the solve says so."""
    sol = _solve(bryson_denham(u_max=1.0))
    assert sol.status == "infeasible" and not bool(sol.converged)
    assert float(sol.max_violation) > 0.1


def test_an_input_bound_active_over_most_of_the_swing_up_matches_ipopt():
    """The pendulum swing-up with |u| <= 2, where the unconstrained optimum needs 29: the bound
    is active at almost every interval, and the cost is IPOPT's on the same discretization."""
    base = pendulum_problem(N=N, T=4.0)
    problem = js.Problem(
        base.dynamics, base.cost, base.x0, base.ts, base.params, constraints=[js.Bounds([-2.0], [2.0])]
    )
    sol = js.pronto(problem, jnp.zeros((N, 1)), order=2)
    assert sol.converged and float(sol.max_violation) <= 1e-6
    us = np.asarray(sol.trajectory.us[:-1, 0])
    assert np.max(np.abs(us)) <= 2 + 1e-6 and np.mean(np.abs(us) > 2 - 1e-3) > 0.9
    f = lambda x, u: ca.vertcat(x[1], -9.81 * ca.sin(x[0]) - 0.1 * x[1] + u[0])
    l = lambda t, x, u: 0.5 * ((x[0] - np.pi) ** 2 + 0.1 * x[1] ** 2 + 0.01 * u[0] ** 2)
    m = lambda x: 0.5 * (10 * (x[0] - np.pi) ** 2 + x[1] ** 2)
    ref = casadi_reference.solve_ms(
        f, l, m, np.zeros(2), np.asarray(base.ts), np.zeros((N - 1, 1)), u_bounds=([-2.0], [2.0])
    )
    assert ref["status"] == "Solve_Succeeded"
    np.testing.assert_allclose(float(sol.cost), ref["cost"], rtol=5e-3)
    assert int(np.sum(sol.stage_iterations)) < 100, sol.stage_iterations


def test_without_constraints_the_solution_reports_no_violation_and_no_stages():
    sol = js.pronto(pendulum_problem(N=21), jnp.zeros((21, 1)), max_steps=2, throw=False)
    assert sol.violation is None and sol.stage_iterations is None and float(sol.max_violation) == 0.0


def test_bad_constraints_are_named():
    with pytest.raises(ValueError, match=r"`u_min\[1\]` = 2.0 exceeds `u_max\[1\]` = 1.0"):
        js.Bounds(u_min=[0.0, 2.0], u_max=[1.0, 1.0])
    with pytest.raises(ValueError, match=r"`x_max\[0\]` is NaN"):
        js.Bounds(x_max=[np.nan, 1.0])
    with pytest.raises(ValueError, match="`u_min` must be a vector"):
        js.Bounds(u_min=1.0)
    with pytest.raises(
        ValueError, match="initial state itself is infeasible: `x0\\[0\\]` = 0.0 is outside `Bounds.x_min"
    ):
        js.Problem(
            double_integrator, bryson_denham().cost, jnp.zeros(2), TS, constraints=[js.Bounds(x_min=[0.5, -1.0])]
        )
    with pytest.raises(TypeError, match="Inequality"):
        js.Problem(double_integrator, bryson_denham().cost, jnp.zeros(2), TS, constraints=[lambda t, x, u, p: x])
    guess = jnp.zeros((N, 1))

    def with_constraint(c):
        return js.Problem(double_integrator, bryson_denham().cost, jnp.array([0.0, 1.0]), TS, constraints=[c])

    with pytest.raises(ValueError, match="`Bounds.u_max` has 2 entries but the problem has 1 controls"):
        js.pronto(with_constraint(js.Bounds(u_max=[1.0, 1.0])), guess)
    with pytest.raises(ValueError, match="`Bounds.x_max` has 1 entries but the problem has 2 states"):
        js.pronto(with_constraint(js.Bounds(x_max=[1.0])), guess)
    with pytest.raises(ValueError, match="must return a 1-D array"):
        js.pronto(with_constraint(js.Inequality(lambda t, x, u, p: x[0] - 1.0)), guess)
    with pytest.raises(ValueError, match="not finite at the guess's grid point 0"):
        js.pronto(with_constraint(js.Inequality(lambda t, x, u, p: jnp.log(x[:1]))), guess)
    with pytest.raises(ValueError, match=r"Barrier\(shrink=...\)"):
        js.Barrier(shrink=1.0)


def pushed(t, x, u, p):
    """The double integrator pushed by a constant force w (nominal 0): x'' = u + w."""
    return jnp.array([x[1], u[0] + p["w"]])


def test_tightening_by_the_sensitivity_keeps_the_trajectory_feasible_across_the_parameter_range():
    """Bryson-Denham under an unknown push |w| <= 0.2. `with_sensitivity(tighten=0.2)` imposes
    x + |S_x| 0.2 <= 1/9 (S = dx/dw); the states are affine in w, so the tightened optimum's
    controls keep x <= 1/9 at both ends of the range, replayed open loop (exactly) and tracked
    by TV-LQR, where the untightened optimum's (`tighten=0`, the same compiled solve) cross it."""
    nominal_problem = eqx.tree_at(
        lambda p: (p.dynamics, p.params),
        bryson_denham(),
        (pushed, {"w": jnp.asarray(0.0)}),
        is_leaf=lambda x: x is None,
    )
    wrt = lambda p: p["w"]

    def solve(spread):
        problem = js.with_sensitivity(nominal_problem, 0.0, wrt=wrt, tighten=spread)
        sol = _solve(problem)
        assert sol.converged and float(sol.max_violation) <= 1e-6
        return js.nominal(problem, sol.trajectory)

    peak = {}
    for spread in (0.0, 0.2):
        trajectory = solve(spread)
        gains = js.tvlqr(pushed, trajectory, np.diag([100.0, 1.0]), np.eye(1), np.eye(2), {"w": 0.0})
        peak[spread] = {
            (w, name): float(jnp.max(js.rollout(pushed, trajectory, K, {"w": jnp.asarray(w)}).xs[:, 0]))
            for w in (-0.2, 0.2)
            for name, K in (("open loop", None), ("TV-LQR", gains))
        }
    for case, x in peak[0.2].items():
        assert x <= 1 / 9 + 1e-6, case
    assert peak[0.0][(0.2, "open loop")] > 1 / 9 + 0.01 and peak[0.0][(0.2, "TV-LQR")] > 1 / 9 + 1e-3
    with pytest.raises(ValueError, match="`tighten` must be a scalar or a vector of the 1 parameters"):
        js.with_sensitivity(nominal_problem, 0.0, wrt=wrt, tighten=[0.1, 0.2])
    with pytest.raises(ValueError, match="it has none"):
        js.with_sensitivity(pendulum_problem(N=21), 0.0, wrt=lambda p: p["c"], tighten=0.1)


def test_a_discrete_problem_with_an_input_bound_is_the_quadratic_programs_optimum():
    """A discrete double integrator steered to rest with |u| <= 0.5 (active over the first
    steps): the cost and controls of the box-constrained QP, solved by IPOPT, the cost above it
    by no more than the log barrier's duality gap on a convex problem, (constraints) x eps."""
    A, B = np.array([[1.0, 0.1], [0.0, 1.0]]), np.array([[0.005], [0.1]])
    Q, R, P, steps = np.eye(2), np.array([[0.1]]), 10 * np.eye(2), 30
    step = lambda k, x, u, p: jnp.asarray(A) @ x + jnp.asarray(B) @ u
    cost = js.QuadraticCost(Q, R, P)
    problem = js.DiscreteProblem(step, cost, jnp.array([1.0, 0.0]), steps, constraints=[js.Bounds([-0.5], [0.5])])
    sol = js.pronto(problem, jnp.zeros((steps + 1, 1)), order=2)
    opti = ca.Opti()
    X, U = opti.variable(2, steps + 1), opti.variable(1, steps)
    opti.subject_to(X[:, 0] == np.array([1.0, 0.0]))
    for k in range(steps):
        opti.subject_to(X[:, k + 1] == A @ X[:, k] + B @ U[:, k])
    opti.subject_to(opti.bounded(-0.5, U, 0.5))
    stage = sum(0.5 * ca.bilin(Q, X[:, k]) + 0.5 * ca.bilin(R, U[:, k]) for k in range(steps))
    opti.minimize(stage + 0.5 * ca.bilin(P, X[:, steps]))
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "tol": 1e-12})
    ref = opti.solve()
    us = np.asarray(sol.trajectory.us[:-1, 0])
    assert np.sum(np.abs(us) > 0.5 - 1e-3) >= 3 and float(sol.max_violation) <= 1e-6  # the bound is active
    barrier = js.Barrier()
    gap = 2 * steps * barrier.weight * barrier.shrink ** (barrier.stages - 1)  # 60 entries x the last eps
    assert -1e-9 <= float(sol.cost) - ref.value(opti.f) <= gap
    np.testing.assert_allclose(us, np.asarray(ref.value(U)).ravel(), atol=1e-3)
