"""The discrete form (`DiscreteProblem`, `DiscreteMap`) and the full quadratic cost, against
answers that do not come from jaxsens: numpy's discrete Riccati recursion, rollouts and
differences written here, and the same problem stated in continuous form."""

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxsens as js

RNG = np.random.default_rng(0)
n, m, N = 4, 2, 30
A = np.eye(n) + 0.1 * RNG.standard_normal((n, n))
B = 0.5 * RNG.standard_normal((n, m))
DRIFT = 0.05 * RNG.standard_normal(n)
_M = RNG.standard_normal((n + m, n + m))
JOINT = _M @ _M.T / (n + m) + 0.1 * np.eye(n + m)  # [[Q, N], [N', R]], positive definite
Q, CROSS, R = JOINT[:n, :n], JOINT[:n, n:], JOINT[n:, n:]
q, r = RNG.standard_normal(n), RNG.standard_normal(m)
P = np.diag([2.0, 1.0, 1.0, 0.5])
X0 = RNG.standard_normal(n)


def linear_map(k, x, u, p):
    return jnp.asarray(A) @ x + jnp.asarray(B) @ u + p["drift"]


def lq_problem(x0=X0, drift=DRIFT, cost=None):
    cost = js.QuadraticCost(Q, R, P, N=CROSS, q=q, r=r) if cost is None else cost
    return js.DiscreteProblem(linear_map, cost, x0, N, {"drift": jnp.asarray(drift)})


def riccati_optimum(x0=X0):
    """The discrete LQ optimum by numpy: backward Riccati and affine recursion, forward rollout."""
    Pk, s = P.copy(), np.zeros(n)
    gains = []
    for _ in range(N):
        H_uu = R + B.T @ Pk @ B
        H_ux = CROSS.T + B.T @ Pk @ A
        h_u = r + B.T @ (Pk @ DRIFT + s)
        K, kappa = -np.linalg.solve(H_uu, H_ux), -np.linalg.solve(H_uu, h_u)
        s = q + A.T @ (Pk @ DRIFT + s) + H_ux.T @ kappa
        Pk = Q + A.T @ Pk @ A + H_ux.T @ K
        gains.append((K, kappa))
    x, us, cost = x0, [], 0.0
    for K, kappa in reversed(gains):
        u = K @ x + kappa
        cost += 0.5 * x @ Q @ x + x @ CROSS @ u + 0.5 * u @ R @ u + q @ x + r @ u
        us.append(u)
        x = A @ x + B @ u + DRIFT
    return cost + 0.5 * x @ P @ x, np.array(us)


def test_a_discrete_lq_problem_with_cross_and_linear_terms_is_solved_exactly_in_one_newton_step():
    cost, us = riccati_optimum()
    sol = js.pronto(lq_problem(), jnp.zeros((N + 1, m)), order=2, tol=1e-14)
    assert sol.converged and int(sol.stats.iterations) == 1
    np.testing.assert_allclose(float(sol.cost), cost, rtol=1e-10)
    np.testing.assert_allclose(sol.trajectory.us[:-1], us, rtol=1e-10, atol=1e-10)
    for descent in (js.FirstOrder(), js.BFGS(), js.Newton(hessian_every=2)):
        other = js.pronto(lq_problem(), jnp.zeros((N + 1, m)), descent=descent, tol=1e-16, max_steps=500)
        np.testing.assert_allclose(float(other.cost), cost, rtol=1e-10, err_msg=str(descent))


def _pendulum_map(k, x, u, p):
    """A discretized damped pendulum, x = (angle, rate), dt = 0.1."""
    return jnp.array([x[0] + 0.1 * x[1], x[1] + 0.1 * (-p["g"] * jnp.sin(x[0]) - p["c"] * x[1] + u[0])])


def _plain_rollout(us, g, c):
    x = np.zeros(2)
    xs = [x]
    for u in us[:-1]:
        x = np.array([x[0] + 0.1 * x[1], x[1] + 0.1 * (-g * np.sin(x[0]) - c * x[1] + u[0])])
        xs.append(x)
    return np.array(xs)


def _swing_up(n_steps=40):
    cost = js.QuadraticCost(
        np.diag([1.0, 0.1]), np.array([[0.01]]), np.diag([10.0, 1.0]), x_ref=jnp.array([jnp.pi, 0.0])
    )
    return js.DiscreteProblem(
        _pendulum_map, cost, jnp.zeros(2), n_steps, {"g": jnp.asarray(9.81), "c": jnp.asarray(0.1)}
    )


def test_the_sensitivity_of_a_nonlinear_map_equals_differences_of_its_rollouts():
    """S_{k+1} = F_x S_k + F_p along controls, against central differences in c of a rollout
    written in numpy, and the sensitivity problem solves and lowers the sensitivity's cost."""
    problem = _swing_up()
    us = 0.8 * np.sin(np.linspace(0.0, 3.0, 41))[:, None]
    robust = js.with_sensitivity(problem, 1.0, wrt=lambda p: p["c"])
    S = robust.simulate(jnp.asarray(us)).xs[:, 2:]
    h = 1e-6
    fd = (_plain_rollout(us, 9.81, 0.1 + h) - _plain_rollout(us, 9.81, 0.1 - h)) / (2 * h)
    np.testing.assert_allclose(S, fd, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(robust.simulate(jnp.asarray(us)).xs[:, :2], _plain_rollout(us, 9.81, 0.1), rtol=1e-12)
    standard = js.pronto(problem, jnp.zeros((41, 1)), order=2, max_steps=200)
    sol = js.pronto(robust, standard.trajectory.us, order=2, max_steps=200)
    assert sol.converged
    sensitivity = lambda xs: float(np.sum(np.asarray(xs[:-1, 2:]) ** 2))
    assert sensitivity(sol.trajectory.xs) < sensitivity(robust.simulate(standard.trajectory.us).xs)


def test_gradients_of_the_optimal_cost_equal_finite_differences():
    """d J*/d x0, d J*/d drift and d J*/d q[0] (a weight), implicit, against central differences
    of re-solves."""

    def optimal(x0, drift, q0):
        cost = js.QuadraticCost(Q, R, P, N=CROSS, q=jnp.asarray(q).at[0].set(q0), r=r)
        return js.pronto(lq_problem(x0, drift, cost), jnp.zeros((N + 1, m)), order=2, tol=1e-14).cost

    args = (jnp.asarray(X0), jnp.asarray(DRIFT), jnp.asarray(q[0]))
    grads = jax.grad(optimal, argnums=(0, 1, 2))(*args)
    h = 1e-5
    for i, grad in enumerate(grads):
        flat = np.ravel(np.asarray(grad))
        for j in range(min(flat.size, 2)):  # two entries of each (re-solves are what the test costs)

            def shifted(d):
                moved = list(args)
                moved[i] = (args[i].ravel().at[j].add(d)).reshape(args[i].shape)
                return float(optimal(*moved))

            np.testing.assert_allclose(flat[j], (shifted(h) - shifted(-h)) / (2 * h), rtol=1e-6, atol=1e-8)


def test_the_continuous_statement_on_a_unit_grid_has_the_same_optimum():
    """x' = F(x, u) - x with Euler steps on ts = 0, 1, ..., N is the map F, and its integrated
    running cost the summed stage cost: the two forms of the swing-up reach the same optimum."""
    discrete = _swing_up()
    continuous = js.Problem(
        lambda t, x, u, p: _pendulum_map(t, x, u, p) - x,
        discrete.cost,
        jnp.zeros(2),
        jnp.arange(41.0),
        discrete.params,
        solver=diffrax.Euler(),
    )
    a = js.pronto(discrete, jnp.zeros((41, 1)), order=2, tol=1e-14, max_steps=200)
    b = js.pronto(continuous, jnp.zeros((41, 1)), order=2, tol=1e-14, max_steps=200)
    np.testing.assert_allclose(float(a.cost), float(b.cost), rtol=1e-12)
    np.testing.assert_allclose(a.trajectory.us, b.trajectory.us, atol=1e-8)


def test_tvlqr_rollout_and_vmap_take_the_discrete_form():
    """`tvlqr(DiscreteMap(step), ...)` gives numpy's discrete LQR gains (weights per step, not
    per unit time, on a grid of other times), `rollout` the map's own closed loop, and
    `jax.vmap(pronto)` over initial states equals solving one by one."""
    ts = jnp.linspace(0.0, 3.0, N + 1)  # times for plotting: they must not scale the weights
    trajectory = js.Trajectory(ts, jnp.zeros((N + 1, n)), jnp.zeros((N + 1, m)))
    gains = js.tvlqr(js.DiscreteMap(linear_map), trajectory, Q, R, P, {"drift": jnp.zeros(n)})
    Pk, expected = P.copy(), []
    for _ in range(N):
        K = np.linalg.solve(R + B.T @ Pk @ B, B.T @ Pk @ A)
        Pk = Q + A.T @ Pk @ (A - B @ K)
        expected.append(K)
    np.testing.assert_allclose(gains[:-1], np.array(expected[::-1]), rtol=1e-10, atol=1e-12)
    x0 = np.ones(n)
    closed = js.rollout(js.DiscreteMap(linear_map), trajectory, gains, {"drift": jnp.asarray(DRIFT)}, x0=x0)
    x = x0
    for k in range(N):
        x = A @ x + B @ (-np.asarray(gains[k]) @ x) + DRIFT
    np.testing.assert_allclose(closed.xs[-1], x, rtol=1e-10)
    # a sweep of closed-loop rollouts over the drift, sharded and chunked, as for a continuous problem
    drifts = jnp.linspace(-1.0, 1.0, 8)[:, None] * jnp.asarray(DRIFT)
    final = js.sweep(
        lambda d, tr, K: js.rollout(js.DiscreteMap(linear_map), tr, K, {"drift": d}, x0=x0).xs[-1],
        drifts,
        (trajectory, gains),
        chunk_size=4,
    )
    for d, x_final in zip(drifts, final):
        x = x0
        for k in range(N):
            x = A @ x + B @ (-np.asarray(gains[k]) @ x) + np.asarray(d)
        np.testing.assert_allclose(x_final, x, rtol=1e-10)
    x0s = jnp.asarray(RNG.standard_normal((3, n)))
    batched = jax.vmap(lambda x0: js.pronto(lq_problem(x0), jnp.zeros((N + 1, m)), order=2).cost)(x0s)
    for x0, cost in zip(x0s, batched):
        np.testing.assert_allclose(cost, js.pronto(lq_problem(x0), jnp.zeros((N + 1, m)), order=2).cost, rtol=1e-12)


def test_bad_input_is_named():
    cost = js.QuadraticCost(Q, R, P)
    guess = jnp.zeros((N + 1, m))
    cases = [
        (lambda: js.pronto(js.DiscreteProblem(lambda k, x, u, p: x[:2], cost, X0, N), guess), "dynamics"),
        (
            lambda: js.pronto(js.DiscreteProblem(lambda k, x, u, p: x / 0.0, cost, X0, N), guess),
            "`step` returned a non-finite",
        ),
        (lambda: js.QuadraticCost(Q, R, N=np.ones((m, n))), r"`N` must have shape \(4, 2\)"),
        (lambda: js.QuadraticCost(Q, R, q=np.ones(m)), r"`q` must have shape \(4,\)"),
        (lambda: js.QuadraticCost(Q, R, N=10 * np.ones((n, m))), "indefinite"),
        (lambda: js.DiscreteProblem(linear_map, cost, X0, 0), "n_steps"),
        (lambda: js.DiscreteProblem(linear_map, cost, X0, 2.5), "n_steps"),
        (lambda: js.DiscreteProblem(linear_map, cost, X0, N, ts=jnp.arange(N)), "ts"),
        (lambda: js.pronto(lq_problem(), guess, descent=js.Newton(hessian="sampled")), "discrete-form"),
        (lambda: js.pronto(lq_problem(), guess, descent=js.ContinuousFirstOrder()), "discrete-form"),
        (lambda: js.pronto(lq_problem(), guess, regulator=js.Regulator(Q, R, method="continuous")), "discrete-form"),
        (
            lambda: js.tvlqr(
                js.DiscreteMap(linear_map),
                lq_problem().simulate(guess),
                Q,
                R,
                P,
                {"drift": jnp.zeros(n)},
                method="continuous",
            ),
            "DiscreteMap",
        ),
    ]
    for make, match in cases:
        with pytest.raises(ValueError, match=match):
            make()


def test_the_augmented_maps_linearization_equals_the_full_jacobian():
    """For a sensitivity-augmented map the linearization takes the s-columns as A (x) I_k and
    dc/ds from l_s along x only, as for continuous problems: the same as `jax.jacfwd` along every
    direction (two parameters, a full W_S)."""
    from jaxsens._linearize import jacobian_linearization, linearize

    problem = js.with_sensitivity(_swing_up(), jnp.asarray(np.diag([1.0, 2.0, 0.5, 3.0])), terminal_weight=0.5)
    trajectory = problem.simulate(0.8 * jnp.sin(jnp.linspace(0.0, 3.0, 41))[:, None])
    lin, full = linearize(problem, trajectory), jacobian_linearization(problem, trajectory)
    for name in ("A", "B", "q", "r", "p"):
        got, want = getattr(lin, name), getattr(full, name)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * float(jnp.max(jnp.abs(want))), err_msg=name)
