"""`Newton`: exact Newton steps, their damping towards the first-order step, the first-order
fallback after a failed search, a first-order schedule and reused Hessians."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from strategies import Scaled
from systems import CountedTerminalHessian, pendulum_problem

import jaxsens as js


@pytest.fixture(scope="module")
def problem():
    return pendulum_problem()


def test_newton_checks_its_fields():
    for bad, match in (
        ({"hessian_every": 0}, "hessian_every"),
        ({"hessian_every": 1.5}, "hessian_every"),
        ({"first_order_steps": -1}, "first_order_steps"),
        ({"hessian": "bfgs"}, "BFGS"),
        ({"metric": "euclid"}, "metric"),
    ):
        with pytest.raises(ValueError, match=match):
            js.Newton(**bad)
    assert js.Newton(hessian_every=np.int64(2)).hessian_every == 2


def test_exact_newton_converges_quadratically(problem):
    """Near the optimum each exact Newton step squares the decrement: |Dh_{i+1}| <= C |Dh_i|^2,
    over the last two steps; the first-order method's linear rate fails the same test."""

    def last_ratios(sol):
        n = int(sol.stats.iterations)
        dh = np.abs(np.asarray(sol.stats.dh_zeta[: n + 1]))
        return dh[n] / dh[n - 1] ** 2, dh[n - 1] / dh[n - 2] ** 2

    newton = js.pronto(problem, jnp.zeros((201, 1)), descent=js.Newton(hessian="exact"), tol=1e-13)
    n = int(newton.stats.iterations)
    assert np.all(np.asarray(newton.stats.curvature[n - 2 : n + 1]) == 1.0)  # full Newton steps
    assert max(last_ratios(newton)) < 10.0
    first = js.pronto(problem, jnp.zeros((201, 1)), order=1, tol=1e-13)
    assert max(last_ratios(first)) > 1e3


def test_first_order_schedule_before_newton(problem):
    sol = js.pronto(problem, jnp.zeros((201, 1)), descent=js.Newton(first_order_steps=3))
    assert np.all(np.asarray(sol.stats.curvature[:3]) == 0.0)
    assert float(sol.stats.curvature[int(sol.stats.iterations) - 1]) == 1.0


def test_reused_hessians_reach_the_same_swing_up_by_another_path(problem):
    """`hessian_every=k` computes Newton's Hessian at every k-th Newton iteration only: other
    iterates (so the option acts), the same optimum (to the tolerance's 1e-9), also after
    first-order steps and under vmap; bad values are refused."""

    def solve(prob, descent=js.Newton()):
        return js.pronto(prob, jnp.zeros((201, 1)), descent=descent, throw=False)

    fresh = solve(problem)
    for kwargs in ({"hessian_every": 2}, {"hessian_every": 2, "first_order_steps": 2}):
        sol = solve(problem, descent=js.Newton(**kwargs))
        assert sol.status == "successful", kwargs
        np.testing.assert_allclose(sol.cost, fresh.cost, rtol=1e-9, err_msg=str(kwargs))
        assert not np.array_equal(sol.stats.cost, fresh.stats.cost, equal_nan=True), kwargs
    x0s = jnp.array([[0.0, 0.0], [0.3, 0.0], [-0.2, 0.5]])
    every2 = js.Newton(hessian_every=2)
    batched = jax.vmap(lambda x0: solve(eqx.tree_at(lambda p: p.x0, problem, x0), every2))(x0s)
    for x0, cost in zip(x0s, batched.cost):
        np.testing.assert_allclose(cost, solve(eqx.tree_at(lambda p: p.x0, problem, x0), every2).cost, rtol=1e-12)


def test_reused_hessians_are_skipped_under_vmap_too(problem):
    """Under `jax.vmap` of the solver the Hessian is computed only where some member needs it
    (a batched `lax.cond` would compute it at every iteration): counted at run time by the
    terminal cost's second derivative, which only Newton's weights take here (the metric is the
    identity and the regulator's weights are fixed)."""
    calls = []
    counted = eqx.tree_at(lambda p: p.cost, problem, CountedTerminalHessian(problem.cost, lambda: calls.append(1)))
    regulator = js.Regulator(np.diag([1.0, 0.1]), np.array([[0.01]]), np.diag([10.0, 1.0]))
    x0s = jnp.array([[0.0, 0.0], [0.3, 0.0], [-0.2, 0.5]])
    counts = {}
    for k in (1, 2):
        calls.clear()
        descent = js.Newton(hessian_every=k, metric="identity")
        sols = jax.vmap(
            lambda x0: js.pronto(
                eqx.tree_at(lambda p: p.x0, counted, x0),
                jnp.zeros((201, 1)),
                descent=descent,
                regulator=regulator,
                max_steps=57,
                throw=False,
            )
        )(x0s)
        jax.block_until_ready(sols.cost)
        counts[k] = (len(calls), int(jnp.max(sols.stats.iterations)))
    assert counts[1][0] == counts[1][1] + 2, counts  # every pass but the projection, and the converged check
    assert counts[2][0] < counts[1][0], counts


def test_damped_newton_step_takes_the_largest_convex_fraction(problem):
    """`Newton().step` picks what trying each tau in turn would: the largest tau of
    NEWTON_DAMPING whose model is positive definite and gives descent, and that tau's step."""
    from jaxsens._linearize import costate, lagrangian_weights, linearize, metric_weights
    from jaxsens._newton import NEWTON_DAMPING
    from jaxsens._riccati import lq_solve

    @eqx.filter_jit
    def search_and_each_tau(xi):
        lin = linearize(problem, xi)
        gains = js.Regulator().gains(problem, xi, lin)
        iterate = js.Iterate(xi, lin, gains, jnp.array(0), jnp.array(False), jnp.array(1e-8))
        direction, _ = js.Newton().step(problem, iterate, None)
        W1, WP1 = metric_weights(problem, xi, "cost")
        W2, WP2 = lagrangian_weights(problem, xi, costate(lin, gains)[1:], "exact")
        each = [
            lq_solve(lin.A, lin.B, W1 + c * (W2 - W1), WP1 + c * (WP2 - WP1), lin.q, lin.r, lin.p)
            for c in NEWTON_DAMPING
        ]
        dh = [jnp.sum(lin.q * d.z[:-1]) + jnp.sum(lin.r * d.v) + lin.p @ d.z[-1] for d in each]
        good = [d.ok & jnp.isfinite(g) & (g < 0) for d, g in zip(each, dh)]
        return direction.curvature, direction.v, jnp.stack(good), jnp.stack([d.v for d in each])

    step = eqx.filter_jit(lambda xi: js.pronto(problem, xi, order=2, max_steps=1, throw=False).trajectory)
    xi = js.pronto(problem, jnp.zeros((201, 1)), max_steps=0, throw=False).trajectory
    chosen = []
    for _ in range(8):  # the first iterates of a Newton solve of the swing-up
        tau, v, good, vs = search_and_each_tau(xi)
        first = int(np.argmax(np.asarray(good))) if np.any(good) else len(NEWTON_DAMPING) - 1
        assert float(tau) == NEWTON_DAMPING[first]  # the sequential search's choice
        np.testing.assert_allclose(v, vs[first], rtol=1e-10, atol=1e-12)
        chosen.append(float(tau))
        xi = step(xi)
    assert any(0 < c < 1 for c in chosen) and 1.0 in chosen, chosen  # both branches were taken


def test_a_failed_second_order_search_falls_back_to_a_first_order_step(problem, capfd):
    """Where the line search along a second-order step fails, the next pass takes the
    first-order step from the same iterate instead of ending the solve. Here every Newton step
    (tau > 0) is made a million times too long (still a descent direction, but 25 backtracks do
    not bring it back: so a cart-pendulum swing-up's damped Newton step at tau = 0.9 ended its
    solve 43% above the optimum, where one first-order step and Newton's after it reached it):
    the solve then takes exactly order 1's iterates. Where the first-order step is too long as
    well, the solve ends with `line_search_failed`, at either order."""
    guess = jnp.zeros((problem.ts.shape[0], 1))
    solve = lambda descent, steps, **kwargs: js.pronto(
        problem, guess, descent=descent, max_steps=steps, throw=False, **kwargs
    )
    too_long = lambda descent: Scaled(descent, 1e6, second_order_only=True)
    capfd.readouterr()
    sabotaged, first = solve(too_long(js.Newton()), 6, verbose=True), solve(js.FirstOrder(), 6)
    assert capfd.readouterr().out.count("line search failed") == 6
    # BFGS's blocks restart after a failed step (its first step, with the first blocks, is first-order)
    bfgs = solve(too_long(js.BFGS(first_order_steps=1)), 6)
    for sol in (sabotaged, bfgs):
        assert sol.status == first.status == "pronto_max_steps_reached", (sol.status, first.status)
        np.testing.assert_allclose(sol.stats.cost, first.stats.cost, rtol=1e-12)
        np.testing.assert_array_equal(sol.stats.curvature, 0.0)
    for descent in (js.FirstOrder(), js.Newton()):
        failed = solve(Scaled(descent, 1e6), 5)
        assert failed.status == "line_search_failed" and int(failed.stats.iterations) == 0, (descent, failed.status)
