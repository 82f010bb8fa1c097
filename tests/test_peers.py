"""Crocoddyl's own problems stated natively in jaxsens's discrete form (`benchmarks/peer_problems.py`):
the unicycle and the LQR action models, and example-robot-data's double pendulum. The same
controls cost the same in both libraries (to rounding), and on the unicycle and the LQR both
solvers reach the same optimum (the pendulum's solves, which take minutes to compile, are
compared in `benchmarks/crocoddyl_solves.py`)."""

import sys
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsens as js

crocoddyl = pytest.importorskip("crocoddyl")
sys.path.insert(0, str(Path(__file__).parents[1] / "benchmarks"))
from peer_problems import (  # noqa: E402
    UNICYCLE_X0,
    crocoddyl_cost,
    crocoddyl_pendulum,
    crocoddyl_problem,
    lqr_problem,
    pendulum_acceleration_gaps,
    pendulum_problem,
    unicycle_problem,
)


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


def test_the_double_pendulum_accelerates_as_pinocchio_and_costs_as_crocoddyls():
    """The Euler-Lagrange equations of the pendulum's links (`lagrangian_dynamics`) give
    pinocchio's articulated-body accelerations, as Crocoddyl's model does; random controls cost
    the same in both problems."""
    pytest.importorskip("example_robot_data")
    assert max(pendulum_acceleration_gaps(samples=10)) < 1e-12
    n_steps = 50
    ours, theirs = pendulum_problem(n_steps), crocoddyl_pendulum(n_steps)
    for seed in range(3):
        us = _random_controls(n_steps, 2, seed)
        cost = ours.cost_of(ours.simulate(jnp.asarray(us)))
        np.testing.assert_allclose(float(cost), crocoddyl_cost(theirs, us), rtol=1e-12)


def test_the_first_order_iteration_is_crocoddyls_ddp_with_either_projection():
    """From the rollout of zero controls, three first-order iterations (the cost's curvature as
    the model: DDP's Gauss-Newton one) land on Crocoddyl's `SolverDDP` iterates, full steps on
    both sides (its regularization of 1e-9 is the difference), whether the projection uses the
    regulator's gains or the descent's (`Regulator(projection="descent")`, DDP's forward pass):
    with these weights the two are the same gains."""
    n_steps = 100
    ours, theirs = unicycle_problem(n_steps), crocoddyl_problem(crocoddyl.ActionModelUnicycle(), n_steps, UNICYCLE_X0)
    start = ours.simulate(jnp.zeros((n_steps + 1, 2)))
    ddp = crocoddyl.SolverDDP(theirs)
    ddp.th_stop = 1e-30
    ddp.solve([np.asarray(x) for x in start.xs], [np.zeros(2)] * n_steps, 3, False, 1e-9)
    assert ddp.iter == 3 and ddp.stepLength == 1.0
    for projection in ("regulator", "descent"):
        sol = js.pronto(ours, start, order=1, max_steps=3, throw=False, regulator=js.Regulator(projection=projection))
        np.testing.assert_array_equal(np.asarray(sol.stats.step[:3]), 1.0)
        np.testing.assert_allclose(np.asarray(sol.trajectory.xs), np.array(ddp.xs), atol=1e-9)
        np.testing.assert_allclose(np.asarray(sol.trajectory.us[:-1]), np.array(ddp.us), atol=1e-8)


def test_newton_projected_by_its_own_gains_reaches_fddps_optimum_in_a_batch():
    """Exact Newton with `Regulator(projection="descent")` (one Riccati recursion per iteration)
    reaches FDDP's optimum from zero controls, vmapped over initial states as in a loop, and
    its `Solution.gains` are the default regulator's along that optimum."""
    n_steps = 100
    ours = unicycle_problem(n_steps)
    lean = js.Regulator(projection="descent")
    x0s = jnp.asarray(UNICYCLE_X0) * jnp.array([[1.0], [0.5]])
    solve = lambda x0: js.pronto(
        eqx.tree_at(lambda p: p.x0, ours, x0), jnp.zeros((n_steps + 1, 2)), order=2, tol=1e-14, regulator=lean
    )
    batch = jax.vmap(solve)(x0s)
    for i, x0 in enumerate(np.asarray(x0s)):
        fddp = crocoddyl.SolverFDDP(crocoddyl_problem(crocoddyl.ActionModelUnicycle(), n_steps, x0))
        fddp.th_stop = 1e-18
        fddp.solve([], [], 200)
        np.testing.assert_allclose(float(batch.cost[i]), fddp.cost, rtol=1e-9)
        assert int(batch.stats.iterations[i]) <= 10
    one = solve(x0s[0])
    np.testing.assert_allclose(np.asarray(one.trajectory.xs), np.asarray(batch.trajectory.xs[0]), atol=1e-12)
    default = js.pronto(ours, jnp.zeros((n_steps + 1, 2)), order=2, tol=1e-14)
    np.testing.assert_allclose(np.asarray(one.gains), np.asarray(default.gains), atol=1e-8)
