"""Closed-loop sensitivity (`with_sensitivity(..., feedback=K)`), against answers that do not
come from jaxsens: the closed-form recursion of a linear map, differences of tracked rollouts,
and a stage cost summed in numpy."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from systems import pendulum_problem

import jaxsens as js

RNG = np.random.default_rng(1)
n, m, N = 3, 2, 12
A = np.eye(n) + 0.2 * RNG.standard_normal((n, n))
B = RNG.standard_normal((n, m))
GAINS = 0.3 * RNG.standard_normal((N + 1, m, n))


def linear_map(k, x, u, p):
    return jnp.asarray(A) @ x + jnp.asarray(B) @ u + p["drift"]


def _linear_problem():
    cost = js.QuadraticCost(np.eye(n), np.eye(m), np.eye(n))
    return js.DiscreteProblem(linear_map, cost, np.ones(n), N, {"drift": jnp.zeros(n)})


def test_a_linear_maps_closed_loop_sensitivity_is_its_recursion():
    """x_{k+1} = A x + B u + d under u = u* - K_k (x - x*): dx/dd follows S_{k+1} = (A - B K_k) S_k + I,
    and the cost adds 1/2 |S_k|^2 w + 1/2 |K_k S_k|^2 w_u per stage, 1/2 |S_N|^2 w_T at the end."""
    w, w_u, w_T = 0.7, 0.3, 2.0
    problem = js.with_sensitivity(_linear_problem(), w, w_T, feedback=jnp.asarray(GAINS), input_weight=w_u)
    us = RNG.standard_normal((N + 1, m))
    simulated = problem.simulate(jnp.asarray(us))
    xs = np.asarray(simulated.xs)
    S, stage = np.zeros((n, n)), 0.0
    x = np.ones(n)
    for k in range(N):
        np.testing.assert_allclose(xs[k, n:].reshape(n, n), S, rtol=1e-13, atol=1e-13)
        stage += 0.5 * (x @ x + us[k] @ us[k]) + 0.5 * w * np.sum(S**2) + 0.5 * w_u * np.sum((GAINS[k] @ S) ** 2)
        S = (A - B @ GAINS[k]) @ S + np.eye(n)
        x = A @ x + B @ us[k]
    np.testing.assert_allclose(xs[N, n:].reshape(n, n), S, rtol=1e-13)
    total = stage + 0.5 * x @ x + 0.5 * w_T * np.sum(S**2)
    np.testing.assert_allclose(float(problem.cost_of(simulated)), total, rtol=1e-13)


def _tracked(trajectory, gains, g, c):
    """The pendulum tracked by the held law u_k = u*_k + K_k (x*_k - x_k), in numpy: one
    classical RK4 step per interval with u_k held."""
    ts, xs_ref, us_ref, K = (np.asarray(a) for a in (trajectory.ts, trajectory.xs, trajectory.us, gains))
    f = lambda x, u: np.array([x[1], -g * np.sin(x[0]) - c * x[1] + u[0]])
    x, out = xs_ref[0].copy(), [xs_ref[0].copy()]
    for k in range(len(ts) - 1):
        u, h = us_ref[k] + K[k] @ (xs_ref[k] - x), ts[k + 1] - ts[k]
        k1 = f(x, u)
        k2 = f(x + h / 2 * k1, u)
        k3 = f(x + h / 2 * k2, u)
        k4 = f(x + h * k3, u)
        x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(x)
    return np.array(out)


def test_the_sampled_data_closed_loop_sensitivity_equals_differences_of_tracked_rollouts():
    """S of the pendulum under the held law u_k = u*_k + K_k (x*_k - x_k), with TV-LQR gains,
    against central differences in each parameter of that loop simulated in numpy; with zero
    gains it is the open loop's."""
    problem = pendulum_problem(N=61, T=3.0)
    us = 0.5 * jnp.sin(jnp.linspace(0.0, 3.0, 61))[:, None]
    nominal = problem.simulate(us)
    K = js.tvlqr(problem.dynamics, nominal, jnp.diag(jnp.array([10.0, 1.0])), jnp.array([[0.1]]), params=problem.params)
    S = np.asarray(js.with_sensitivity(problem, 1.0, feedback=K).simulate(us).xs[:, 2:]).reshape(-1, 2, 2)
    h = 1e-6
    g, c = 9.81, 0.1
    for j, (dg, dc) in enumerate(((0.0, h), (h, 0.0))):  # c, g: the flattening order of the dict
        fd = (_tracked(nominal, K, g + dg, c + dc) - _tracked(nominal, K, g - dg, c - dc)) / (2 * h)
        np.testing.assert_allclose(S[:, :, j], fd, rtol=1e-6, atol=1e-8)
    open_loop = js.with_sensitivity(problem, 1.0).simulate(us).xs
    np.testing.assert_array_equal(js.with_sensitivity(problem, 1.0, feedback=0 * K).simulate(us).xs, open_loop)
    assert np.max(np.abs(np.asarray(open_loop[:, 2:]).reshape(-1, 2, 2) - S)) > 1e-2  # the feedback matters


def _objective(problem, us):
    """h of the controls `us` applied open loop."""
    return float(problem.cost_of(problem.simulate(us)))


def _swing_up_and_its_gains():
    """The pendulum's swing-up on 41 points, its standard optimum, and TV-LQR gains along it."""
    problem = pendulum_problem(N=41, T=3.0)
    standard = js.pronto(problem, jnp.zeros((41, 1)), order=2)
    return problem, standard, _tracking_design(problem)(standard.trajectory)


def _tracking_design(problem):
    """TV-LQR gains (Q = diag(10, 1), R = 0.1) along a trajectory of the pendulum `problem`."""
    Q, R = jnp.diag(jnp.array([10.0, 1.0])), jnp.array([[0.1]])
    return lambda trajectory: js.tvlqr(problem.dynamics, trajectory, Q, R, params=problem.params)


def test_pronto_lowers_the_closed_loop_sensitivity_it_is_given():
    """The closed-loop optimum's closed-loop objective is below that of the open-loop
    sensitivity optimum and of the standard optimum; on the linear map, first and second
    order reach the same closed-loop optimum."""
    problem, standard, K = _swing_up_and_its_gains()
    closed = js.with_sensitivity(problem, 5.0, wrt=lambda p: p["c"], feedback=K, input_weight=1.0)
    sol = js.pronto(closed, standard.trajectory.us, order=2)
    open_loop = js.pronto(js.with_sensitivity(problem, 5.0, wrt=lambda p: p["c"]), standard.trajectory.us, order=2)
    assert sol.converged and open_loop.converged
    np.testing.assert_allclose(_objective(closed, sol.trajectory.us), float(sol.cost), rtol=1e-12)
    assert float(sol.cost) < _objective(closed, open_loop.trajectory.us)
    assert float(sol.cost) < _objective(closed, standard.trajectory.us)

    linear = js.with_sensitivity(_linear_problem(), 0.7, feedback=jnp.asarray(GAINS), input_weight=0.3)
    first = js.pronto(linear, jnp.zeros((N + 1, m)), order=1, max_steps=300, tol=1e-12)
    second = js.pronto(linear, jnp.zeros((N + 1, m)), order=2, tol=1e-12)
    assert first.converged and second.converged and int(second.stats.iterations) == 1  # an LQ problem
    np.testing.assert_allclose(float(first.cost), float(second.cost), rtol=1e-10)


def test_the_closed_loop_optimums_derivative_in_the_weight_equals_differences():
    """d h* / d W_S of the closed-loop optimum (implicit differentiation) against central
    differences of re-solved problems."""
    problem, standard, K = _swing_up_and_its_gains()

    def optimal_cost(w):
        closed = js.with_sensitivity(problem, w, wrt=lambda p: p["c"], feedback=K)
        return js.pronto(closed, standard.trajectory.us, order=2, tol=1e-14, max_steps=50, throw=False).cost

    w, h = 5.0, 1e-4
    fd = (optimal_cost(w + h) - optimal_cost(w - h)) / (2 * h)
    np.testing.assert_allclose(jax.grad(optimal_cost)(w), fd, rtol=1e-6)


def test_bad_feedback_is_named():
    problem = _linear_problem()
    no_parameters = js.DiscreteProblem(
        lambda k, x, u, p: x + u[:n], js.QuadraticCost(np.eye(n), np.eye(m), np.eye(n)), np.ones(n), N
    )
    with pytest.raises(ValueError, match="no parameters"):
        js.with_sensitivity(no_parameters, 1.0, feedback=jnp.asarray(GAINS))
    with pytest.raises(ValueError, match=r"\(N, m, n\) = \(13, m, 3\)"):
        js.with_sensitivity(problem, 1.0, feedback=jnp.zeros((N, m, n)))
    with pytest.raises(ValueError, match="R is"):
        js.with_sensitivity(problem, 1.0, feedback=jnp.zeros((N + 1, 1, n)))
    with pytest.raises(ValueError, match="pass the law's gains as `feedback`"):
        js.with_sensitivity(problem, 1.0, input_weight=1.0)
    with pytest.raises(TypeError, match="tracking law will use"):
        js.with_sensitivity(problem, 1.0, feedback=js.Regulator())
    with pytest.raises(ValueError, match="`input_weight`"):
        js.with_sensitivity(problem, 1.0, feedback=jnp.asarray(GAINS), input_weight=-1.0)
    with pytest.raises(ValueError, match="non-finite"):
        js.with_sensitivity(problem, 1.0, feedback=jnp.full((N + 1, m, n), jnp.nan))


def test_closed_loop_sensitivity_is_vmappable_over_gains():
    """A batch of gain scalings in one call equals the calls one by one."""
    problem = _linear_problem()
    us = jnp.asarray(RNG.standard_normal((N + 1, m)))
    sim = lambda c: js.with_sensitivity(problem, 1.0, feedback=c * jnp.asarray(GAINS)).simulate(us).xs
    scales = jnp.array([0.0, 0.5, 1.0])
    np.testing.assert_allclose(jax.vmap(sim)(scales), jnp.stack([sim(c) for c in scales]), rtol=1e-12, atol=1e-14)


def test_the_ensemble_cost_is_the_mean_of_the_members_costs():
    """The ensemble's cost of controls is the mean of the problem's cost under each sample (each
    simulated on its own), each member's states are that sample's trajectory, and its optimum
    serves the samples better than the nominal optimum does."""
    problem = pendulum_problem(N=41, T=3.0)
    samples = {"c": jnp.array([0.05, 0.1, 0.2]), "g": jnp.array([9.0, 9.81, 10.5])}
    us = 0.5 * jnp.sin(jnp.linspace(0.0, 3.0, 41))[:, None]
    members = []
    for i in range(3):
        member = eqx.tree_at(lambda p: p.params, problem, {name: v[i] for name, v in samples.items()})
        members.append(_objective(member, us))
    group = js.ensemble(problem, samples)
    np.testing.assert_allclose(_objective(group, us), np.mean(members), rtol=1e-13)
    xs = group.simulate(us).xs.reshape(41, 3, 2)
    np.testing.assert_allclose(xs[:, 1], problem.simulate(us).xs, rtol=1e-13)
    sol = js.pronto(group, jnp.zeros((41, 1)), order=2)
    standard = js.pronto(problem, jnp.zeros((41, 1)), order=2)
    assert sol.converged and float(sol.cost) < _objective(group, standard.trajectory.us)
    with pytest.raises(ValueError, match="same leading axis"):
        js.ensemble(problem, {"c": jnp.zeros(3), "g": jnp.zeros(2)})
    with pytest.raises(ValueError, match="structure"):
        js.ensemble(problem, {"c": jnp.zeros(3)})


def test_redesigned_gains_reach_a_fixed_point_of_design_and_optimum():
    """`redesign` with TV-LQR gains designed along each round's optimum stops where the gains
    no longer change: its last solution is the closed-loop optimum under its gains, and the
    gains designed anew along that optimum (computed here) equal them to the tolerance."""
    problem, standard, _ = _swing_up_and_its_gains()
    design = _tracking_design(problem)
    lines = []
    out = js.redesign(
        problem,
        5.0,
        design,
        standard.trajectory,
        wrt=lambda p: p["c"],
        rtol=1e-6,
        rounds=20,
        progress=lines.append,
        order=2,
        tol=1e-12,
    )
    assert out.converged and len(out.gain_change) == len(lines) > 1
    assert np.all(np.diff(out.gain_change) < 0)  # the gains settle round by round
    np.testing.assert_allclose(
        design(js.nominal(out.problem, out.solution.trajectory)),
        out.gains,
        rtol=0,
        atol=1e-6 * float(jnp.max(jnp.abs(out.gains))),
    )
    fixed = js.pronto(
        js.with_sensitivity(problem, 5.0, wrt=lambda p: p["c"], feedback=out.gains), out.solution.trajectory.us, order=2
    )
    np.testing.assert_allclose(float(fixed.cost), float(out.solution.cost), rtol=1e-8)  # the solves' tolerance
    with pytest.raises(ValueError, match="rounds"):
        js.redesign(problem, 5.0, design, standard.trajectory, rounds=0)
