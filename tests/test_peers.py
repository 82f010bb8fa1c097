"""Crocoddyl's own problems stated natively in jaxsens's discrete form: the unicycle and the LQR
action models. The same controls cost the same in both libraries (to rounding), and both
solvers reach the same optimum."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsens as js

crocoddyl = pytest.importorskip("crocoddyl")


def unicycle_step(dt):
    """Crocoddyl's `ActionModelUnicycle`: x = (x, y, theta), u = (v, w), one explicit Euler step."""

    def step(k, x, u, p):
        return x + dt * jnp.array([u[0] * jnp.cos(x[2]), u[0] * jnp.sin(x[2]), u[1]])

    return step


def unicycle_problem(n_steps, x0, weights=(10.0, 1.0), dt=0.1):
    """Its cost 1/2 (w_x^2 |x|^2 + w_u^2 |u|^2) per node, the terminal node's 1/2 w_x^2 |x|^2."""
    wx, wu = weights
    cost = js.QuadraticCost(wx**2 * np.eye(3), wu**2 * np.eye(2), wx**2 * np.eye(3))
    return js.DiscreteProblem(unicycle_step(dt), cost, x0, n_steps)


def lqr_problem(model, n_steps, x0):
    """Crocoddyl's `ActionModelLQR`: x_next = A x + B u + f, 1/2 x'Qx + x'Nu + 1/2 u'Ru + q'x + r'u
    (the terminal node's 1/2 x'Qx + q'x: a linear term on the final state, written here as the
    cost's terminal)."""
    A, B, f = (jnp.asarray(a) for a in (model.A, model.B, model.f))
    cost = _LQRCost(js.QuadraticCost(model.Q, model.R, model.Q, N=model.N, q=model.q, r=model.r), jnp.asarray(model.q))
    return js.DiscreteProblem(lambda k, x, u, p: A @ x + B @ u + f, cost, x0, n_steps)


class _LQRCost(js.AbstractCost):
    stage: js.QuadraticCost
    terminal_q: jax.Array
    convex = True

    def running(self, t, x, u):
        return self.stage.running(t, x, u)

    def terminal(self, x):
        return 0.5 * x @ self.stage.Q @ x + self.terminal_q @ x


def _crocoddyl_cost(running, terminal, n_steps, x0, us):
    problem = crocoddyl.ShootingProblem(np.asarray(x0), [running] * n_steps, terminal)
    us = [np.asarray(u) for u in us[:n_steps]]
    xs = problem.rollout(us)
    return problem.calc(xs, us), problem


def _random_controls(n_steps, m, seed):
    return 0.3 * np.random.default_rng(seed).standard_normal((n_steps + 1, m))


def test_the_unicycle_costs_and_solves_as_crocoddyls():
    x0, n_steps = np.array([-1.0, -1.0, 1.0]), 100
    ours = unicycle_problem(n_steps, x0)
    model = crocoddyl.ActionModelUnicycle()
    for seed in range(3):
        us = _random_controls(n_steps, 2, seed)
        theirs, _ = _crocoddyl_cost(model, model, n_steps, x0, us)
        np.testing.assert_allclose(float(ours.cost_of(ours.simulate(jnp.asarray(us)))), theirs, rtol=1e-12)
    _, problem = _crocoddyl_cost(model, model, n_steps, x0, np.zeros((n_steps + 1, 2)))
    fddp = crocoddyl.SolverFDDP(problem)
    fddp.th_stop = 1e-18
    fddp.solve([], [], 200)
    sol = js.pronto(ours, jnp.zeros((n_steps + 1, 2)), order=2, tol=1e-14)
    np.testing.assert_allclose(float(sol.cost), fddp.cost, rtol=1e-9)


def test_the_lqr_with_drift_cross_and_linear_terms_costs_and_solves_as_crocoddyls():
    model = crocoddyl.ActionModelLQR.Random(10, 4)
    x0, n_steps = np.random.default_rng(3).standard_normal(10), 200
    ours = lqr_problem(model, n_steps, x0)
    for seed in range(3):
        us = _random_controls(n_steps, 4, seed)
        theirs, _ = _crocoddyl_cost(model, model, n_steps, x0, us)
        np.testing.assert_allclose(float(ours.cost_of(ours.simulate(jnp.asarray(us)))), theirs, rtol=1e-12)
    _, problem = _crocoddyl_cost(model, model, n_steps, x0, np.zeros((n_steps + 1, 4)))
    ddp = crocoddyl.SolverDDP(problem)
    ddp.solve([], [], 10)
    sol = js.pronto(ours, jnp.zeros((n_steps + 1, 4)), order=2, tol=1e-14)
    assert int(sol.stats.iterations) == 1  # an LQ problem: one Newton step
    np.testing.assert_allclose(float(sol.cost), ddp.cost, rtol=1e-9)
