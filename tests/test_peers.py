"""Crocoddyl's own problems stated natively in jaxsens's discrete form (`benchmarks/peer_problems.py`):
the unicycle and the LQR action models. The same controls cost the same in both libraries (to
rounding), and both solvers reach the same optimum."""

import sys
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

import jaxsens as js

crocoddyl = pytest.importorskip("crocoddyl")
sys.path.insert(0, str(Path(__file__).parents[1] / "benchmarks"))
from peer_problems import UNICYCLE_X0, crocoddyl_cost, crocoddyl_problem, lqr_problem, unicycle_problem  # noqa: E402


def _random_controls(n_steps, m, seed):
    return 0.3 * np.random.default_rng(seed).standard_normal((n_steps + 1, m))


def test_the_unicycle_costs_and_solves_as_crocoddyls():
    n_steps = 100
    ours, theirs = unicycle_problem(n_steps), crocoddyl_problem(crocoddyl.ActionModelUnicycle(), n_steps, UNICYCLE_X0)
    for seed in range(3):
        us = _random_controls(n_steps, 2, seed)
        cost = ours.cost_of(ours.simulate(jnp.asarray(us)))
        np.testing.assert_allclose(float(cost), crocoddyl_cost(theirs, us), rtol=1e-12)
    fddp = crocoddyl.SolverFDDP(theirs)
    fddp.th_stop = 1e-18
    fddp.solve([], [], 200)
    sol = js.pronto(ours, jnp.zeros((n_steps + 1, 2)), order=2, tol=1e-14)
    np.testing.assert_allclose(float(sol.cost), fddp.cost, rtol=1e-9)


def test_the_lqr_with_drift_cross_and_linear_terms_costs_and_solves_as_crocoddyls():
    model = crocoddyl.ActionModelLQR.Random(10, 4)
    x0, n_steps = np.random.default_rng(3).standard_normal(10), 200
    ours, theirs = lqr_problem(model, n_steps, x0), crocoddyl_problem(model, n_steps, x0)
    for seed in range(3):
        us = _random_controls(n_steps, 4, seed)
        cost = ours.cost_of(ours.simulate(jnp.asarray(us)))
        np.testing.assert_allclose(float(cost), crocoddyl_cost(theirs, us), rtol=1e-12)
    ddp = crocoddyl.SolverDDP(theirs)
    ddp.solve([], [], 10)
    sol = js.pronto(ours, jnp.zeros((n_steps + 1, 4)), order=2, tol=1e-14)
    assert int(sol.stats.iterations) == 1  # an LQ problem: one Newton step
    np.testing.assert_allclose(float(sol.cost), ddp.cost, rtol=1e-9)
