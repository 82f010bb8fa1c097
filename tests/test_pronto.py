"""PRONTO on nonlinear problems: feasibility, Armijo decrease, jit/vmap, bad input."""

import os

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from strategies import CountedTrials
from systems import obstacle_problem, pendulum, pendulum_problem

import jaxsens as js

SEARCH = js.Armijo()


@pytest.fixture(scope="module")
def problem():
    return pendulum_problem()


def _scipy_defects(problem, trajectory):
    """Integrate the plain dynamics independently (scipy, tight tolerance) over each interval
    from x_k under the held control u_k, and return the mismatch with x_{k+1}. (Over the whole
    horizon the swing-up is unstable near the top, so tiny per-step errors grow there.)"""
    params = {k: float(v) for k, v in problem.params.items()}
    ts, xs, us = (np.asarray(a) for a in (trajectory.ts, trajectory.xs, trajectory.us))
    defects = []
    for k in range(len(ts) - 1):
        f = lambda t, x: np.asarray(pendulum(t, jnp.asarray(x), jnp.asarray(us[k]), params))
        x_next = solve_ivp(f, (ts[k], ts[k + 1]), xs[k], rtol=1e-12, atol=1e-12).y[:, -1]
        defects.append(x_next - xs[k + 1])
    return np.stack(defects)


def _assert_feasible(problem, trajectory):
    assert np.array_equal(trajectory.xs[0], problem.x0)
    defects = _scipy_defects(problem, trajectory)
    assert np.max(np.abs(defects)) < 1e-6 * np.max(np.abs(trajectory.xs))


def test_an_early_iterate_is_feasible(problem):
    """After 3 iterations, far from the optimum (the converged solve's feasibility is checked
    with its line search below)."""
    _assert_feasible(problem, js.pronto(problem, jnp.zeros((201, 1)), max_steps=3, throw=False).trajectory)


def test_simulate_is_feasible_and_pronto_starts_from_it_unchanged(problem):
    """`Problem.simulate(us)` is the open-loop trajectory of `us` (scipy agrees), and `pronto`
    projects it onto itself, so its first iterate is that trajectory and its cost."""
    us = 0.5 * jnp.sin(problem.ts)[:, None]
    simulated = problem.simulate(us)
    assert np.max(np.abs(_scipy_defects(problem, simulated))) < 1e-6 * np.max(np.abs(simulated.xs))
    start = js.pronto(problem, simulated, max_steps=0, throw=False)
    np.testing.assert_allclose(start.trajectory.xs, simulated.xs, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(start.stats.cost[0], problem.cost_of(simulated), rtol=1e-12)
    with pytest.raises(ValueError, match="us"):
        problem.simulate(us[1:])


def test_armijo_decrease_and_monotone_cost_to_a_feasible_optimum(problem):
    sol = js.pronto(problem, jnp.zeros((201, 1)))
    _assert_feasible(problem, sol.trajectory)
    n = int(sol.stats.iterations)
    c = np.asarray(sol.stats.cost[: n + 1])
    dh, step = np.asarray(sol.stats.dh_zeta[:n]), np.asarray(sol.stats.step[:n])
    assert n > 2 and np.all(np.diff(c) < 0) and sol.status == "successful"
    assert np.all(c[1:] <= c[:-1] + SEARCH.alpha * step * dh)
    assert float(sol.stats.dh_zeta[n]) > -1e-8  # stopped because -Dh.zeta < tol
    np.testing.assert_allclose(float(sol.cost), problem.cost_of(sol.trajectory), rtol=1e-12)


def test_jit_does_not_retrace_and_vmap_equals_loop(problem):
    @eqx.filter_jit
    @eqx.debug.assert_max_traces(max_traces=1)
    def solve(x0, g):
        return js.pronto(eqx.tree_at(lambda p: p.x0, problem, x0), jnp.zeros((201, 1)), throw=False)

    x0s = jnp.array([[0.0, 0.0], [0.3, 0.0], [-0.2, 0.5]])
    loop = [solve(x0, jnp.array(9.81)).cost for x0 in x0s]
    batched = jax.vmap(solve, in_axes=(0, None))(x0s, jnp.array(9.81))
    np.testing.assert_allclose(batched.cost, jnp.stack(loop), rtol=1e-9)
    assert batched.status.tolist() == ["successful"] * 3


def test_python_numbers_are_traced_so_other_values_do_not_compile_again(problem):
    """A `Problem` stores the Python floats of its params as arrays, `pronto` takes a number
    `tol` as an array and a guess in the problem's dtype, strongly typed: another value of g,
    another `tol` (a float, a numpy float32, an int) and a weakly typed guess (`jnp.full`'s)
    each trace only the up-front checks (as static floats, or a weak type, each compiled the
    whole solve again); `with_sensitivity` keeps constant params constant."""
    traces = []

    def counted(t, x, u, p):
        traces.append(None)
        return pendulum(t, x, u, p)

    added, sols = [], []
    zeros = jnp.zeros((201, 1))
    for g, tol, guess in (
        (9.81, 1e-8, zeros),
        (4.0, 1e-8, zeros),
        (4.0, 1e-6, zeros),
        (4.0, np.float32(1e-6), zeros),
        (4.0, 0, zeros),
        (4.0, 1e-6, jnp.full((201, 1), 0.0)),
    ):
        floats = js.Problem(counted, problem.cost, problem.x0, problem.ts, {"g": g, "c": 0.1})
        assert all(eqx.is_array(v) for v in floats.params.values())
        before = len(traces)
        sols.append(js.pronto(floats, guess, max_steps=3, tol=tol, throw=False))
        added.append(len(traces) - before)
    assert max(added[1:]) < added[0] / 4, added
    assert not np.allclose(sols[0].cost, sols[1].cost)  # each solved with its own value
    constant = js.with_sensitivity(problem.with_constant_params(), 1.0, wrt=lambda p: p["c"])
    assert all(type(v) is float for v in constant.params.values())


def test_constant_params_solve_as_traced_ones_at_each_value(problem):
    """`Problem.with_constant_params` turns the scalar parameters into Python numbers, which
    `pronto`'s `filter_jit` compiles in: the same solve as with traced parameters, at each
    value it is given (a value is never left over from an earlier compile)."""
    constant = problem.with_constant_params()
    assert all(type(v) is float for v in constant.params.values())
    assert jax.tree.leaves(eqx.filter(constant.params, eqx.is_array)) == []
    mixed = {"g": np.float64(9.81), "c": jnp.asarray(0.1), "v": jnp.ones(2)}  # numpy scalars fold too
    held = eqx.tree_at(lambda p: p.params, problem, mixed).with_constant_params().params
    assert type(held["g"]) is float and type(held["c"]) is float and eqx.is_array(held["v"])
    guess = jnp.zeros((201, 1))
    for g in (9.81, 4.0):
        traced = eqx.tree_at(lambda p: p.params["g"], problem, jnp.asarray(g))
        a = js.pronto(traced, guess, throw=False)
        b = js.pronto(traced.with_constant_params(), guess, throw=False)
        assert int(b.stats.iterations) == int(a.stats.iterations)
        np.testing.assert_allclose(b.trajectory.us, a.trajectory.us, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(b.cost, a.cost, rtol=1e-12)
    with pytest.raises(ValueError, match="outside"):
        jax.jit(lambda p: p.with_constant_params())(problem)


def test_jax_jit_of_pronto_directly(problem):
    sol = jax.jit(lambda p: js.pronto(p, jnp.zeros((201, 1)), throw=False))(problem)
    assert bool(sol.converged)


def test_verbose_prints_progress(problem, capfd):
    js.pronto(problem, jnp.zeros((201, 1)), max_steps=3, throw=False, verbose=True)
    assert "pronto" in capfd.readouterr().out


def test_a_converged_pass_runs_no_line_search_and_prints_what_stats_record(problem, capfd):
    """The pass that finds -Dh.zeta < tol takes no step, so it tries none (a restart from the
    optimum tried a step along its direction of no decrease), and each verbose line prints the
    step that `Stats` records."""
    sol = js.pronto(problem, jnp.zeros((201, 1)), order=2)
    trials = []
    search = CountedTrials(js.Armijo(), lambda: trials.append(1))
    again = js.pronto(problem, sol.trajectory, order=2, search=search)
    assert int(again.stats.iterations) == 0 and len(trials) == 1  # the guess's projection only
    n = int(sol.stats.iterations)
    assert int(sol.stats.backtracks[n]) == 0 and float(sol.stats.step[n]) == 0.0
    capfd.readouterr()
    js.pronto(problem, jnp.zeros((201, 1)), order=2, verbose=True)
    printed = [
        float(line.split("gamma")[1].split()[0]) for line in capfd.readouterr().out.splitlines() if "gamma" in line
    ]
    np.testing.assert_allclose(printed, np.asarray(sol.stats.step[: n + 1]), rtol=1e-3)


def test_bad_shapes_raise_named_errors(problem):
    with pytest.raises(ValueError, match="guess"):
        js.pronto(problem, jnp.zeros((200, 1)))
    # a count that disagrees with the cost's weight: either may be wrong, so both fixes are named
    with pytest.raises(
        ValueError,
        match=r"the guess has 2 controls but the cost's R is \(1, 1\).*"
        r"controls of shape \(N, 1\) or an R of shape \(2, 2\)",
    ):
        js.pronto(problem, jnp.zeros((201, 2)))
    with pytest.raises(ValueError, match=r"`us` has 2 controls"):  # the dynamics had failed on them
        problem.simulate(jnp.zeros((201, 2)))
    with pytest.raises(ValueError, match=r"an `x0` of shape \(2,\) or a \(3, 3\) Q"):
        js.Problem(pendulum, problem.cost, jnp.zeros(3), problem.ts, problem.params)
    with pytest.raises(ValueError, match="ts"):
        js.Problem(pendulum, problem.cost, jnp.zeros(2), jnp.array([0.0, 2.0, 1.0]), problem.params)
    with pytest.raises(ValueError, match="x0"):
        js.Problem(pendulum, problem.cost, jnp.zeros((2, 1)), problem.ts, problem.params)
    with pytest.raises(ValueError, match="positive definite"):
        js.QuadraticCost(np.eye(2), np.array([[0.0]]))
    with pytest.raises(ValueError, match=r"\(2, 2\)"):
        js.QuadraticCost(np.eye(2), np.eye(1), P=np.eye(3))
    with pytest.raises(ValueError, match="dynamics"):
        bad = js.Problem(lambda t, x, u, p: x[:1], problem.cost, jnp.zeros(2), problem.ts, problem.params)
        js.pronto(bad, jnp.zeros((201, 1)))
    with pytest.raises(ValueError, match="order"):
        js.pronto(problem, jnp.zeros((201, 1)), order=3)
    with pytest.raises(ValueError, match="max_steps"):
        js.pronto(problem, jnp.zeros((201, 1)), max_steps=-1)


class _VectorTerminalCost(js.AbstractCost):
    """A cost whose terminal term is a vector of shape (1,) instead of a scalar."""

    def running(self, t, x, u):
        return x @ x + u @ u

    def terminal(self, x):
        return jnp.array([x @ x])


class _DuckCost(eqx.Module):
    """A cost with `running` and `terminal` that does not derive from `AbstractCost`."""

    def running(self, t, x, u):
        return x @ x + u @ u

    def terminal(self, x):
        return x @ x


def test_bad_values_raise_named_errors(problem):
    """Arguments whose values (not shapes) are wrong are refused up front, naming the argument."""
    guess = jnp.zeros((201, 1))
    cases = [
        (lambda: js.Armijo(max_backtracks=-1), "max_backtracks"),
        (lambda: js.Armijo(max_step=0.5), "max_step"),
        (lambda: js.Regulator(Q=np.eye(2), R=-np.eye(1)), r"Regulator\(R"),
        (lambda: js.Regulator(Q=np.eye(2), R=np.array([0.1])), r"Regulator\(R"),
        (lambda: js.Regulator(Q=np.ones((2, 3)), R=np.eye(1)), r"Regulator\(Q"),
        (lambda: js.Regulator(Q=np.eye(2), R=np.eye(1), P=np.eye(3)), r"Regulator\(P"),
        (lambda: js.pronto(problem, guess, regulator=js.Regulator(Q=np.eye(3), R=np.eye(1))), r"Regulator\(Q"),
        (lambda: js.pronto(problem, guess, tol=-1.0), "tol"),
        (lambda: js.with_sensitivity(problem, weight=-1.0), "`weight` as a scalar .* must be non-negative, got -1.0"),
        (lambda: js.tvlqr(pendulum, problem.simulate(guess), np.eye(2), -np.eye(1), None, problem.params), "R"),
        (lambda: js.pronto(problem, js.Trajectory(2 * problem.ts, jnp.zeros((201, 2)), guess)), "guess.ts"),
        (lambda: js.QuadraticCost(np.eye(2), np.eye(1), x_ref=jnp.zeros(3)), "x_ref"),
        (
            lambda: js.pronto(
                js.Problem(
                    pendulum,
                    js.QuadraticCost(np.eye(2), np.eye(1), x_ref=lambda t: jnp.zeros(3)),
                    problem.x0,
                    problem.ts,
                    problem.params,
                ),
                guess,
            ),
            "x_ref",
        ),
        (
            lambda: js.pronto(
                js.Problem(
                    pendulum,
                    js.QuadraticCost(np.eye(2), np.eye(1), u_ref=lambda t: jnp.zeros(2)),
                    problem.x0,
                    problem.ts,
                    problem.params,
                ),
                guess,
            ),
            "u_ref",
        ),
        (lambda: js.QuadraticCost(np.eye(2), np.eye(1), x_ref="up"), "x_ref"),
        (lambda: js.QuadraticCost(np.eye(2), np.eye(1), P=np.eye(3)), r"Q is \(2, 2\) and P \(3, 3\)"),
        (
            lambda: js.QuadraticCost(np.eye(2), 0.05),
            r"`R` must be a square matrix, got shape \(\)"
            r" \(for a scalar weight w write `\[\[w\]\]`",
        ),
        (lambda: js.QuadraticCost(-np.eye(2), np.eye(1)), r"`Q` .* smallest eigenvalue is -1 \(2 of 2 negative\)"),
        (lambda: js.QuadraticCost(np.eye(2), np.eye(1), P=np.triu(np.ones((2, 2)))), r"`P` .* not symmetric"),
        (
            lambda: js.QuadraticCost(np.eye(2), np.eye(1), x_ref=jnp.zeros((201, 2))),  # not its 402 numbers
            r"^`x_ref` .* got an array of shape \(201, 2\): .* pass a `jaxsens.Trajectory\(ts, xs, us\)`, whose states",
        ),
        (lambda: jax.jit(lambda: js.pronto(problem, guess, max_steps=1, throw=False).status)(), "concrete result"),
        (lambda: js.QuadraticCost(np.eye(2), np.eye(1), x_ref=[2.0]), "x_ref"),  # truncated, not broadcast
        (
            lambda: js.pronto(
                js.Problem(
                    pendulum,
                    js.QuadraticCost(np.eye(2), np.eye(1), x_ref=lambda t: jnp.ones(1)),
                    problem.x0,
                    problem.ts,
                    problem.params,
                ),
                guess,
            ),
            "x_ref",
        ),
        (lambda: js.tvlqr(pendulum, problem.simulate(guess), np.eye(2), np.eye(1), problem.params), "params="),
        (lambda: js.rollout(pendulum, problem.simulate(guess), None, problem.params, x0=jnp.zeros(3)), "x0"),
        (
            lambda: js.pronto(
                js.Problem(lambda t, x, u, p: [x[1], -x[0]], problem.cost, problem.x0, problem.ts, problem.params),
                guess,
            ),
            "one array",
        ),
        (lambda: js.l2_error(problem.simulate(guess), problem.simulate(guess), states=(5,)), "states"),
        (
            lambda: js.l2_error(problem.simulate(guess), js.Trajectory(2 * problem.ts, jnp.zeros((201, 2)), guess)),
            "grid",
        ),
        (
            lambda: js.augment_sensitivity(pendulum)(0.0, jnp.zeros(4), jnp.zeros(1), {"g": 9, "c": 0.1}),
            "floating point",
        ),
        (lambda: js.with_sensitivity(eqx.tree_at(lambda p: p.params, problem, {}), weight=1.0), "no parameters"),
        (lambda: js.with_sensitivity(problem, weight=1.0, wrt=lambda p: 2 * p["c"]), "wrt"),
        (lambda: js.with_sensitivity(problem, weight=1.0, wrt="c"), "wrt"),
        (
            lambda: js.with_sensitivity(problem, weight=1.0, wrt=lambda p: eqx.filter(p, eqx.is_inexact_array)),
            "not by their values",
        ),
        (
            lambda: jax.jit(lambda g: js.pronto(problem, g, max_steps=0, throw=False).cost)(
                js.Trajectory(jnp.linspace(0.0, 4.0, 203), jnp.zeros((203, 2)), jnp.zeros((203, 1)))
            ),
            "guess.ts",
        ),
        (lambda: js.pronto(problem, guess, tol=jnp.asarray(-1.0)), "tol"),
        (lambda: js.augment_sensitivity(pendulum, wrt="c"), "wrt"),
        (lambda: js.with_sensitivity(problem, weight=jnp.ones(3), wrt=lambda p: p["c"]), "n k = 2 entries"),
        (
            lambda: js.tvlqr(
                pendulum,
                js.Trajectory(problem.ts, jnp.zeros((201, 4)), guess),
                np.eye(2),
                np.eye(1),
                None,
                problem.params,
            ),
            "sensitivity-augmented",
        ),
        (
            lambda: js.rollout(pendulum, js.Trajectory(problem.ts, jnp.zeros((201, 4)), guess), None, problem.params),
            r"shape \(4,\) like the trajectory's states",
        ),
        (
            lambda: js.rollout(
                pendulum, js.Trajectory(problem.ts, jnp.zeros((201, 4)), guess), jnp.ones((201, 1, 2)), problem.params
            ),
            r"\(4 = 2 x 2\), pass its nominal part, `jaxsens.nominal",
        ),
        (
            lambda: js.tvlqr(
                pendulum,
                js.Trajectory(problem.ts, jnp.zeros((201, 4)), guess),
                np.eye(4),
                np.eye(1),
                None,
                problem.params,
            ),
            r"shape \(4,\)",
        ),
        (lambda: js.pronto(problem, guess, tol=float("nan")), "tol"),
        (lambda: js.pronto(problem, guess, tol="1e-8"), "tol"),
        (lambda: js.pronto(problem, guess, search="armijo"), "search"),
        (lambda: js.pronto(problem, guess, regulator="lqr"), "regulator"),
        (lambda: js.pronto(problem, guess, adjoint="implicit"), "adjoint"),
        (lambda: js.descent_profile(problem, problem.simulate(guess), jnp.array([0.5]), order=3), "order"),
        (lambda: js.descent_profile(problem, problem.simulate(guess), jnp.array([0.5]), search="armijo"), "search"),
        (
            lambda: js.descent_profile(
                problem, js.Trajectory(problem.ts, jnp.zeros((201, 2)), jnp.ones((201, 1))), jnp.array([0.5])
            ),
            "feasible",
        ),
        (lambda: js.Problem(pendulum, problem.cost, problem.x0, problem.ts, problem.params, substeps=1.5), "substeps"),
        (lambda: js.Problem(pendulum, "cost", problem.x0, problem.ts, problem.params), "cost"),
        (lambda: js.Problem(pendulum, problem.cost, problem.x0, problem.ts, problem.params, solver="rk4"), "solver"),
        (
            lambda: js.Problem(
                pendulum, problem.cost, problem.x0, problem.ts, problem.params, solver=diffrax.LeapfrogMidpoint()
            ),
            "one-step",
        ),  # its state dropped: Euler's steps
        (
            lambda: js.Problem(pendulum, problem.cost, problem.x0, jnp.array([0.0, 1.0, jnp.inf]), problem.params),
            "finite",
        ),
        (
            lambda: js.Problem(pendulum, problem.cost, problem.x0, problem.ts, problem.params, solver=diffrax.Tsit5()),
            "scan_kind='bounded'",
        ),
        (
            lambda: js.rollout(pendulum, problem.simulate(guess), None, problem.params, solver=diffrax.Kvaerno5()),
            "one-step",
        ),
        (
            lambda: js.pronto(
                js.Problem(pendulum, _VectorTerminalCost(), problem.x0, problem.ts, problem.params), guess
            ),
            "terminal",
        ),
        (
            lambda: js.rollout(
                pendulum, problem.simulate(guess), None, problem.params, state_mask=jnp.array([0.5, 1.0])
            ),
            "state_mask",
        ),
    ]
    for make, match in cases:
        with pytest.raises((ValueError, TypeError), match=match):
            make()
    # a guess off the grid and traced (inside your jit) is found at run time, a result code
    off_grid = js.Trajectory(2 * problem.ts, jnp.zeros((201, 2)), guess)
    found = jax.jit(lambda g: js.pronto(problem, g, max_steps=0, throw=False))(off_grid)
    assert found.result == js.RESULTS.guess_off_grid and found.status == "guess_off_grid"
    # and what they must still accept: numpy integers, a float32 copy of the grid, references
    # that broadcast or return a list, `l2_error` under jit with its states traced
    js.Armijo(max_backtracks=np.int64(10))
    js.pronto(problem, guess, regulator=None, search=None, max_steps=2, throw=False)  # the documented defaults
    js.Problem(pendulum, _DuckCost(), problem.x0, problem.ts, problem.params, substeps=2.0)  # not an AbstractCost
    js.Problem(
        pendulum, problem.cost, problem.x0, problem.ts, problem.params, solver=diffrax.Tsit5(scan_kind="bounded")
    )
    js.rollout(pendulum, problem.simulate(guess), None, problem.params, state_mask=jnp.array([True, False]))
    # a mask zeroes the gain's other columns; a traced one is a mask too (nonzero: fed back), not a scale
    curve, gains = problem.simulate(jnp.full((201, 1), 0.5)), jnp.ones((201, 1, 2))
    masked = js.rollout(pendulum, curve, gains, problem.params, x0=jnp.array([0.1, 0.0]), state_mask=jnp.array([1, 0]))
    zeroed = js.rollout(pendulum, curve, gains.at[..., 1].set(0.0), problem.params, x0=jnp.array([0.1, 0.0]))
    np.testing.assert_array_equal(masked.xs, zeroed.xs)
    traced = jax.jit(
        lambda mask: js.rollout(pendulum, curve, gains, problem.params, x0=jnp.array([0.1, 0.0]), state_mask=mask)
    )(jnp.array([0.5, 0.0]))
    np.testing.assert_allclose(traced.xs, masked.xs, rtol=1e-12, atol=1e-15)  # (compiled apart: to rounding)
    f32_grid = js.Trajectory(problem.ts.astype(jnp.float32), jnp.zeros((201, 2)), guess)
    loose_refs = js.QuadraticCost(problem.cost.Q, problem.cost.R, x_ref=lambda t: jnp.pi, u_ref=lambda t: [0.0])
    js.pronto(
        js.Problem(pendulum, loose_refs, problem.x0, problem.ts, problem.params), f32_grid, max_steps=2, throw=False
    )
    sim = problem.simulate(jnp.ones((201, 1)))
    np.testing.assert_allclose(
        jax.jit(js.l2_error)(sim, problem.simulate(guess), (0,)),
        js.l2_error(sim, problem.simulate(guess), states=0),
        rtol=1e-14,
    )


def test_l2_error_squared_has_the_trapezoid_gradient_even_at_zero(problem):
    """E^2 is smooth: its gradient is 0 where E = 0 (not sqrt's infinite slope times 0, nan)."""
    sim, other = problem.simulate(jnp.ones((201, 1))), problem.simulate(jnp.zeros((201, 1)))
    squared = lambda xs, ref: js.l2_error(js.Trajectory(ref.ts, xs, ref.us), ref) ** 2
    np.testing.assert_array_equal(jax.grad(squared)(sim.xs, sim), np.zeros_like(sim.xs))
    dt = np.diff(problem.ts)
    weights = (np.append(dt, 0.0) + np.insert(dt, 0, 0.0)) / 2  # the trapezoidal rule's
    np.testing.assert_allclose(
        jax.grad(squared)(sim.xs, other), 2 * weights[:, None] * (sim.xs - other.xs), rtol=1e-12, atol=1e-15
    )


class _PendulumParams(eqx.Module):
    g: jax.Array
    c: jax.Array


def test_a_failing_dynamics_call_is_told_what_it_was_given(problem):
    """Where the user's dynamics fail when called (wrong signature, a state of another size,
    missing params), the error is theirs, with a note of the shapes jaxsens passed; so for a
    `wrt` that fails on the params."""
    guess = jnp.zeros((201, 1))

    def unpack(t, x, u, p):
        a, b = x
        return jnp.array([b, -a + u[0]])

    branching = js.Problem(
        lambda t, x, u, p: pendulum(t, x, u, p) if p["g"] > 0 else -x,
        problem.cost,
        problem.x0,
        problem.ts,
        {"g": 9.81, "c": 0.1},
    )

    cases = [
        (
            lambda: js.pronto(
                js.Problem(lambda x, u, p: x, problem.cost, problem.x0, problem.ts, problem.params), guess
            ),
            TypeError,
            "x of shape (2,) (`x0`), u of shape (1,)",
        ),
        (
            lambda: js.rollout(unpack, js.Trajectory(problem.ts, jnp.zeros((201, 4)), guess), None, problem.params),
            ValueError,
            "x of shape (4,) (the trajectory's states), u of shape (1,) and params a dict with keys "
            "['c', 'g'], in this order. "
            "If the trajectory is a sensitivity-augmented one, [x, vec(S)], pass its nominal part, `jaxsens.nominal(",
        ),
        (lambda: js.tvlqr(pendulum, problem.simulate(guess), np.eye(2), np.eye(1)), TypeError, "params None"),
        (
            lambda: js.pronto(
                js.Problem(
                    pendulum,
                    js.QuadraticCost(np.eye(2), np.eye(1), x_ref=lambda t: jnp.zeros(2) if t < 1.0 else jnp.ones(2)),
                    problem.x0,
                    problem.ts,
                    problem.params,
                ),
                guess,
            ),
            jax.errors.TracerBoolConversionError,
            "`jnp.where(t < t_switch, a, b)`, not Python's `if`",
        ),
        (
            lambda: js.pronto(
                js.Problem(
                    pendulum,
                    js.QuadraticCost(np.eye(2), np.eye(1), x_ref=lambda t: np.array([np.clip(t, 0.0, 1.0), 0.0])),
                    problem.x0,
                    problem.ts,
                    problem.params,
                ),
                guess,
            ),
            jax.errors.TracerArrayConversionError,
            "called with a traced t, inside jaxsens's jit: compute it with "
            "`jax.numpy` (`jnp.clip`, `jnp.array`), not numpy.",
        ),
        (
            lambda: js.pronto(
                js.Problem(
                    lambda t, x, u, p: jnp.array([x[1], -np.sin(x[0]) + u[0]]),
                    problem.cost,
                    problem.x0,
                    problem.ts,
                    problem.params,
                ),
                guess,
            ),
            jax.errors.TracerArrayConversionError,
            "are traced: compute with `jax.numpy`, not numpy.",
        ),
        (
            lambda: js.pronto(branching, guess),
            jax.errors.TracerBoolConversionError,
            "params are traced: branch with `jnp.where`, not Python's `if`, or hold scalar params as constants "
            "with `Problem.with_constant_params()`.",
        ),
        (
            lambda: js.pronto(
                js.Problem(
                    lambda t, x, u, p: jnp.array([x[1], -p.g * x[0] + u[0]]),
                    problem.cost,
                    problem.x0,
                    problem.ts,
                    np.array([9.81, 0.1]),
                ),
                guess,
            ),
            AttributeError,
            "params an array of shape (2,) (a Module or a dict names its fields)",
        ),
        (
            lambda: js.pronto(
                js.Problem(lambda t, x, u, p: x * p["mass"], problem.cost, problem.x0, problem.ts, problem.params),
                guess,
            ),
            KeyError,
            "and params a dict with keys ['c', 'g'], in this order.",
        ),
        (
            lambda: js.with_sensitivity(problem, 1.0, wrt=lambda p: p["drag"]),
            KeyError,
            "`wrt(params)` with the problem's params, a dict with keys",
        ),
        (
            lambda: js.with_sensitivity(
                js.Problem(
                    lambda t, x, u, p: pendulum(t, x, u, {"g": p.g, "c": p.c}),
                    problem.cost,
                    problem.x0,
                    problem.ts,
                    _PendulumParams(9.81, 0.1),
                ),
                1.0,
                wrt=lambda p: p["g"],
            ),
            TypeError,
            "`wrt(params)` with the problem's params, a _PendulumParams with fields ['g', 'c'].",
        ),
        (
            lambda: js.with_sensitivity(
                js.Problem(lambda t, x, u, p: x * p["mass"], problem.cost, problem.x0, problem.ts, problem.params),
                1.0,
                wrt=lambda p: p["c"],
            ).simulate(guess),
            KeyError,
            "inside `augment_sensitivity`, which called `dynamics` with the nominal state, x of shape (2,)",
        ),
    ]
    for make, error, note in cases:
        with pytest.raises(error) as info:
            make()
        assert any(note in n for n in getattr(info.value, "__notes__", [])), info.value
    # as the note says, with its params held as constants that dynamics solves (its up-front
    # check traces the params as `pronto` does: the arrays only)
    js.pronto(branching.with_constant_params(), guess, max_steps=1, throw=False)


def test_inputs_take_the_problem_dtype(problem):
    """Integer x0 and ts make a floating-point problem; float32 guesses and x0 join a float64
    problem (the same optimum); a cost that computes in another dtype is refused by name."""
    ints = js.Problem(pendulum, problem.cost, np.array([0, 0]), np.arange(201), problem.params)
    assert ints.x0.dtype == ints.ts.dtype == jnp.float64
    ref = js.pronto(problem, jnp.zeros((201, 1)), order=2)
    f32_x0 = js.Problem(pendulum, problem.cost, np.zeros(2, np.float32), problem.ts, problem.params)
    for prob, guess in [
        (problem, np.zeros((201, 1), np.float32)),
        (f32_x0, jnp.zeros((201, 1))),
        (problem, js.Trajectory(problem.ts, jnp.zeros((201, 2), jnp.float32), jnp.zeros((201, 1), jnp.float32))),
    ]:
        sol = js.pronto(prob, guess, order=2)
        assert sol.trajectory.xs.dtype == jnp.float64
        np.testing.assert_allclose(sol.cost, ref.cost, rtol=1e-12)
    f32 = js.Problem(
        pendulum,
        js.QuadraticCost(
            np.eye(2, dtype=np.float32), np.eye(1, dtype=np.float32), x_ref=lambda t: jnp.array([jnp.pi, 0.0])
        ),
        jnp.zeros(2, jnp.float32),
        problem.ts.astype(jnp.float32),
        {"g": 9.81, "c": 0.1},
    )
    with pytest.raises(ValueError, match="running"):
        js.pronto(f32, jnp.zeros((201, 1)))
    # an integer x0 of a rollout and integer regulator weights join the problem's dtype (the
    # rollout's state stood still, and the regulator's recursion failed to trace)
    tr = problem.simulate(jnp.zeros((201, 1)))
    np.testing.assert_array_equal(
        js.rollout(pendulum, tr, None, problem.params, x0=[1, 0]).xs,
        js.rollout(pendulum, tr, None, problem.params, x0=jnp.array([1.0, 0.0])).xs,
    )
    solve = lambda Q, R: (
        js.pronto(problem, jnp.zeros((201, 1)), max_steps=2, throw=False, regulator=js.Regulator(Q, R)).trajectory.xs
    )
    np.testing.assert_array_equal(solve(np.diag([1, 1]), np.array([[1]])), solve(np.eye(2), np.eye(1)))
    # a trajectory with integer states simulates and compares in floating point
    ints = js.Trajectory(np.arange(201), np.tile([1, 0], (201, 1)), np.zeros((201, 1)))
    floats = js.Trajectory(np.arange(201.0), np.tile([1.0, 0.0], (201, 1)), np.zeros((201, 1)))
    np.testing.assert_array_equal(
        js.rollout(pendulum, ints, None, problem.params).xs, js.rollout(pendulum, floats, None, problem.params).xs
    )
    assert float(js.l2_error(ints, ints)) == 0.0
    # float32 weights that are semidefinite to float32's rounding are accepted
    v = np.random.default_rng(0).normal(size=(4, 2)).astype(np.float32)
    js.QuadraticCost(v @ v.T, np.eye(1, dtype=np.float32), v @ v.T)
    # the final time reaches a QuadraticCost inside a cost too (a SensitivityCost built by hand)
    hand = js.SensitivityCost(
        base=js.QuadraticCost(np.eye(2), np.eye(1), np.eye(2)),
        weight=jnp.eye(2),
        terminal_weight=jnp.zeros((2, 2)),
        n=2,
    )
    augmented = js.Problem(
        js.augment_sensitivity(pendulum, wrt=lambda p: p["c"]), hand, jnp.zeros(4), problem.ts, problem.params
    )
    assert float(augmented.cost.base.T) == float(problem.ts[-1])
    # and to a cost taken from a problem on another horizon
    assert float(js.Problem(pendulum, problem.cost, problem.x0, 2 * problem.ts, problem.params).cost.T) == 8.0


def test_constant_reference_and_clamped_evaluation(problem):
    """A constant vector as `x_ref` is the constant function; `Trajectory.evaluate` holds the
    ends outside the grid."""
    constant = js.QuadraticCost(problem.cost.Q, problem.cost.R, problem.cost.P, x_ref=jnp.array([jnp.pi, 0.0]))
    prob = js.Problem(pendulum, constant, problem.x0, problem.ts, problem.params)
    np.testing.assert_allclose(
        js.pronto(prob, jnp.zeros((201, 1)), order=2).cost,
        js.pronto(problem, jnp.zeros((201, 1)), order=2).cost,
        rtol=1e-12,
    )
    tr = problem.simulate(jnp.ones((201, 1)))
    for t, k in ((-1.0, 0), (problem.ts[-1] + 3.0, -1)):
        np.testing.assert_array_equal(tr.evaluate(t)[0], tr.xs[k])


def test_nan_and_blowup_give_result_codes(problem):
    nan_dyn = js.Problem(lambda t, x, u, p: x * jnp.nan, problem.cost, jnp.zeros(2), problem.ts, None)
    sol = js.pronto(nan_dyn, jnp.zeros((201, 1)), throw=False)
    assert sol.result == js.RESULTS.nonfinite and sol.status == "nonfinite"
    with pytest.raises(Exception, match="(?i)nonfinite"):
        js.pronto(nan_dyn, jnp.zeros((201, 1)))
    # Finite-time blow-up past some control level: the search must reject those steps, not hang.
    blow = js.Problem(
        lambda t, x, u, p: jnp.array([x[1], x[0] ** 3 + u[0]]), problem.cost, jnp.zeros(2), problem.ts, None
    )
    sol = js.pronto(blow, jnp.zeros((201, 1)), max_steps=20, throw=False)
    assert bool(jnp.all(jnp.isfinite(sol.trajectory.xs)))
    assert sol.result != js.RESULTS.successful or bool(jnp.isfinite(sol.cost))
    # A concrete guess with a nan is refused by name; a traced R that is not positive definite
    # (which only concrete weights are checked for) breaks the regulator's Riccati recursion.
    with pytest.raises(ValueError, match="`guess` holds nan"):
        js.pronto(problem, jnp.zeros((201, 1)).at[3].set(jnp.nan))

    def with_R(r, regulator=None):
        cost = eqx.tree_at(lambda c: c.R, problem.cost, r * jnp.eye(1))
        return js.pronto(
            eqx.tree_at(lambda p: p.cost, problem, cost),
            jnp.zeros((201, 1)),
            max_steps=3,
            throw=False,
            regulator=regulator,
        )

    # the default regulator takes the cost's R, so its recursion is the one that fails, and the
    # result names it
    assert list(jax.vmap(with_R)(jnp.array([0.01, -0.01])).status) == ["pronto_max_steps_reached", "regulator_failed"]
    # with a regulator of its own only the descent direction's recursion breaks down (its
    # nans made the result "nonfinite" before)
    regulator = js.Regulator(np.diag([1.0, 0.1]), np.array([[0.01]]))
    statuses = jax.vmap(lambda r: with_R(r, regulator))(jnp.array([0.01, -0.5])).status
    assert list(statuses) == ["pronto_max_steps_reached", "riccati_failed"]
    # and a regulator of its own whose R (traced) is not positive definite, under a good cost
    traced = jax.vmap(
        lambda r: js.pronto(
            problem,
            jnp.zeros((201, 1)),
            max_steps=3,
            throw=False,
            regulator=js.Regulator(np.diag([1.0, 0.1]), r * jnp.eye(1)),
        )
    )
    assert list(traced(jnp.array([0.01, -0.5])).status) == ["pronto_max_steps_reached", "regulator_failed"]
    with pytest.raises(Exception, match="projection regulator's Riccati recursion broke down"):
        jax.jit(
            lambda r: js.pronto(
                problem, jnp.zeros((201, 1)), max_steps=3, regulator=js.Regulator(np.diag([1.0, 0.1]), r * jnp.eye(1))
            )
        )(-0.5)


def test_max_steps_is_reported(problem):
    projected = js.pronto(problem, jnp.ones((201, 1)), max_steps=0, throw=False)  # the guess projected
    assert projected.status == "pronto_max_steps_reached" and int(projected.stats.iterations) == 0
    np.testing.assert_allclose(projected.cost, problem.cost_of(projected.trajectory), rtol=1e-12)
    sol = js.pronto(problem, jnp.zeros((201, 1)), max_steps=3, throw=False)
    assert sol.result == js.RESULTS.pronto_max_steps_reached
    assert sol.status == "pronto_max_steps_reached" and not bool(sol.converged)
    # the error's "stack inside of JIT" (equinox's, recorded when the solve was traced) starts
    # at `pronto`: not at the call that compiled the solve, which succeeded
    optimal = js.pronto(problem, jnp.zeros((201, 1)), throw=False).trajectory
    assert js.pronto(problem, optimal, max_steps=3).status == "successful"
    with pytest.raises(Exception, match="max_steps") as info:
        js.pronto(problem, problem.simulate(jnp.zeros((201, 1))), max_steps=3)
    pronto_file = os.path.join(os.path.dirname(js.__file__), "_pronto.py")
    assert f'stack inside of JIT:\n  File "{pronto_file}"' in str(info.value)
    assert __file__ not in str(info.value)


@pytest.mark.parametrize("options", [{"order": 1}, {"descent": js.Newton(hessian_every=2)}, {"descent": js.BFGS()}])
def test_solution_like_reads_a_saved_solution_back(problem, options, tmp_path):
    """`Solution.like` has the structure, shapes and dtypes of what `pronto` returns, whatever
    its options, so a saved solution reads back equal without tracing a solve."""
    guess = jnp.zeros((201, 1))
    sol = js.pronto(problem, guess, max_steps=20, throw=False, **options)
    like = js.Solution.like(problem.ts, problem.n, 1, 20)
    shape = lambda tree: jax.tree.map(lambda a: (a.shape, a.dtype), tree)
    assert (
        shape(like)
        == shape(sol)
        == shape(eqx.filter_eval_shape(lambda: js.pronto(problem, guess, max_steps=20, throw=False, **options)))
    )
    eqx.tree_serialise_leaves(tmp_path / "sol.eqx", sol)
    back = eqx.tree_deserialise_leaves(tmp_path / "sol.eqx", like)
    assert back.status == sol.status and int(back.stats.iterations) == int(sol.stats.iterations)
    for a, b in zip(jax.tree.leaves(back), jax.tree.leaves(sol)):
        np.testing.assert_array_equal(a, b)


def test_a_non_convex_cost_solves_with_the_default_metric_and_regulator():
    """The cost's curvature, PRONTO's default first-order metric and regulator weights, is
    indefinite near an obstacle: taken as it was, both Riccati recursions broke down
    (`riccati_failed` at every order, from every start, in a fresh-user trial). Shifted to
    semidefinite (`semidefinite`), the defaults reach the optimum that the identity metric and
    a regulator of fixed weights reach, which neither depends on."""
    problem = obstacle_problem()
    guess = jnp.zeros((101, 2))
    sol = js.pronto(problem, guess, order=2, max_steps=100, tol=1e-13)
    fixed = js.Regulator(Q=np.eye(3), R=0.1 * np.eye(2), P=np.diag([50.0, 50.0, 5.0]))
    other = js.pronto(problem, guess, descent=js.Newton(metric="identity"), regulator=fixed, max_steps=100, tol=1e-13)
    np.testing.assert_allclose(float(sol.cost), float(other.cost), rtol=1e-12)
    np.testing.assert_allclose(sol.trajectory.xs, other.trajectory.xs, atol=1e-6)
    from jaxsens._linearize import semidefinite

    W = jnp.array([[2.0, 1.0], [1.0, -1.0]])
    assert abs(float(jnp.linalg.eigvalsh(semidefinite(W))[0])) < 1e-14
    psd = jnp.diag(jnp.array([1.0, 0.0]))
    assert bool(jnp.all(semidefinite(psd) == psd))


def test_a_held_control_reference_is_the_intervals_own_at_its_end():
    """A `Trajectory` reference's controls are held over each interval, and `Trajectory`
    evaluated at a grid point gives the next interval's control: RK4's last stage, taken at
    the interval's end, weighed the next reference by 1/6, so that with only R in the cost the
    optimum missed the reference it should equal (by 0.6 on a fresh-user trial's geometric
    grid). `interval_flow` takes that stage just below the end, and the optimum is the
    reference."""
    ts = jnp.linspace(0.0, 2.0, 201) ** 1.5  # a non-uniform grid
    u_ref = jnp.sin(3 * ts)[:, None]
    cost = js.QuadraticCost(np.zeros((2, 2)), np.eye(1), u_ref=js.Trajectory(ts, jnp.zeros((201, 2)), u_ref))
    held = js.Problem(pendulum, cost, jnp.zeros(2), ts, {"g": 9.81, "c": 0.1})
    sol = js.pronto(held, jnp.zeros((201, 1)), order=2)
    np.testing.assert_allclose(sol.trajectory.us[:-1], u_ref[:-1], atol=1e-9)
    assert float(sol.cost) < 1e-15


def test_pronto_warns_when_float64_is_not_enabled():
    with jax.enable_x64(False):
        ts = jnp.linspace(0.0, 1.0, 11)
        problem = js.Problem(pendulum, js.QuadraticCost(np.eye(2), np.eye(1)), jnp.zeros(2), ts, {"g": 9.81, "c": 0.1})
        assert problem.x0.dtype == jnp.float32
        with pytest.warns(UserWarning, match=r"solving in float32.*jax_enable_x64") as record:
            js.pronto(problem, jnp.zeros((11, 1)), max_steps=0, throw=False)
    assert record[0].filename == __file__
