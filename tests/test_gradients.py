"""pronto as a differentiable module: implicit and unrolled derivatives, batched solves."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from strategies import Scaled, Traced
from systems import pendulum, pendulum_problem
from test_lq import X0, exact_optimum, problem

import jaxsens as js


@pytest.mark.parametrize(
    "adjoint, mode",
    [
        (js.ImplicitAdjoint(), jax.grad),
        (js.ImplicitAdjoint(), jax.jacfwd),
        (js.UnrolledAdjoint(), jax.grad),
    ],
)
def test_gradient_of_lq_optimal_cost_equals_riccati(adjoint, mode):
    """d J*/d x0 = P(0) x0 + s(0), the exact Riccati and affine solutions at t = 0; and the
    derivative in `tol` is zero (not an error)."""
    _, ref = exact_optimum()
    P0, s0 = ref.sol(0.0)[:4].reshape(2, 2), ref.sol(0.0)[4:6]
    prob = problem(2001)

    def optimal_cost(x0, tol):
        p = eqx.tree_at(lambda p: p.x0, prob, x0)
        return js.pronto(p, jnp.zeros((2001, 1)), order=2, adjoint=adjoint, tol=tol).cost

    d_x0, d_tol = mode(optimal_cost, argnums=(0, 1))(jnp.asarray(X0), 1e-8)
    np.testing.assert_allclose(d_x0, P0 @ X0 + s0, rtol=2e-6)
    assert d_tol == 0.0


def _swing_up(theta, guess):
    """The pendulum swing-up with theta = (g, c, Q[0, 0], theta'(0)): functionals of the
    optimal controls and of the regulator gains along the optimum (so the tangents of the
    trajectory and of `Solution.gains` are tested, not only the cost's), and the cost."""
    prob = pendulum_problem(201)
    prob = eqx.tree_at(
        lambda p: (p.params["g"], p.params["c"], p.cost.Q, p.x0),
        prob,
        (theta[0], theta[1], prob.cost.Q.at[0, 0].set(theta[2]), prob.x0.at[1].set(theta[3])),
    )
    sol = js.pronto(prob, guess, order=2, tol=1e-22, max_steps=30, throw=False)
    weights = jnp.linspace(0.0, 1.0, 201)
    return jnp.stack([weights @ sol.trajectory.us[:, 0], weights @ sol.gains[:, 0, 0], sol.cost])


def test_implicit_gradients_match_finite_differences_of_resolved_problems():
    """Derivatives in dynamics parameters, a cost weight and x0, by `jax.jacrev` through the
    implicit adjoint, equal central differences of problems solved again (relative 1e-4)."""
    guess = js.pronto(pendulum_problem(201), jnp.zeros((201, 1)), order=2).trajectory
    theta = jnp.array([9.81, 0.1, 1.0, 0.2])
    F = jax.jit(_swing_up)
    J = jax.jacrev(_swing_up)(theta, guess)
    h = 1e-3 * jnp.maximum(jnp.abs(theta), 1.0)
    for i in range(theta.size):
        step = jnp.zeros_like(theta).at[i].set(h[i])
        fd = (F(theta + step, guess) - F(theta - step, guess)) / (2 * h[i])
        np.testing.assert_allclose(J[:, i], fd, rtol=1e-4, err_msg=f"theta[{i}]")


def test_unrolled_gradient_through_damped_newton_steps_equals_finite_differences():
    """Reverse mode through the iterations (`UnrolledAdjoint`) of Newton steps whose model was
    indefinite (the swing-up's second step takes tau = 0.25): the candidates that failed hold
    nans, and must not reach the gradient."""
    base = pendulum_problem(101)

    @jax.jit
    def cost(g):
        prob = eqx.tree_at(lambda p: p.params["g"], base, g)
        sol = js.pronto(prob, jnp.zeros((101, 1)), order=2, max_steps=2, throw=False, adjoint=js.UnrolledAdjoint())
        return sol.cost, sol.stats.curvature

    g, h = 9.81, 1e-5
    assert 0 < float(cost(g)[1][1]) < 1  # a damped step was taken
    grad = jax.grad(lambda g: cost(g)[0])(g)
    fd = (cost(g + h)[0] - cost(g - h)[0]) / (2 * h)
    np.testing.assert_allclose(grad, fd, rtol=1e-6)


def test_unrolled_gradient_through_bfgs_updates_and_extrapolated_steps_equals_finite_differences():
    """Reverse mode through six iterations of `BFGS()` (five damped BFGS updates of the blocks,
    each depending on g, their steps here a quarter long, as from blocks that overstate the
    curvature), some of them extrapolated by `Armijo(max_step=4)` (the step then depends on the
    costs of the trials), equals central differences of the same truncated solve."""
    base = pendulum_problem(101)

    @jax.jit
    def cost(g):
        prob = eqx.tree_at(lambda p: p.params["g"], base, g)
        sol = js.pronto(
            prob,
            jnp.zeros((101, 1)),
            descent=Scaled(js.BFGS(), 0.25),
            max_steps=6,
            throw=False,
            search=js.Armijo(max_step=4.0),
            adjoint=js.UnrolledAdjoint(),
        )
        return sol.cost, sol.stats.step

    g, h = 9.81, 1e-5
    assert np.sum(np.asarray(cost(g)[1]) > 1) >= 2
    fd = (cost(g + h)[0] - cost(g - h)[0]) / (2 * h)
    np.testing.assert_allclose(jax.grad(lambda g: cost(g)[0])(g), fd, rtol=1e-6)


def test_second_derivatives_equal_differences_of_first_derivatives():
    """d^2/d theta^2 of the optimal cost and of a functional of the optimal controls in
    theta = (g, c, theta'(0)) (dynamics parameters and x0), reverse over reverse (the rule's
    primal is the custom JVP again, so the optimum moves by it, not through the while loop)
    and forward over reverse, equal central differences of `jax.jacrev` of re-solves."""
    base = pendulum_problem(51)
    guess = js.pronto(base, jnp.zeros((51, 1)), order=2, tol=1e-20, max_steps=40, throw=False).trajectory
    weights = jnp.linspace(0.0, 1.0, 51)

    def outputs(theta):
        prob = eqx.tree_at(
            lambda p: (p.params["g"], p.params["c"], p.x0), base, (theta[0], theta[1], base.x0.at[1].set(theta[2]))
        )
        sol = js.pronto(prob, guess, order=2, tol=1e-20, max_steps=40, throw=False)
        return jnp.stack([sol.cost, weights @ sol.trajectory.us[:, 0]])

    theta, h = jnp.array([9.81, 0.1, 0.0]), 1e-4
    first = jax.jit(jax.jacrev(outputs))
    fd = np.stack([(first(theta + h * e) - first(theta - h * e)) / (2 * h) for e in np.eye(3)], axis=-1)
    both = jax.jit(lambda theta: (jax.jacrev(jax.jacrev(outputs))(theta), jax.jacfwd(jax.jacrev(outputs))(theta)))
    for hessians in both(theta):
        np.testing.assert_allclose(hessians, fd, rtol=1e-4, atol=1e-7)  # the differences' own error
        np.testing.assert_allclose(hessians, np.swapaxes(hessians, 1, 2), rtol=1e-9, atol=1e-12)


def test_unrolled_adjoint_started_at_the_optimum_differentiates_its_projection():
    """Warm-started at the optimum, the unrolled solve takes no step: its derivatives are the
    projection's, the controls held (`UnrolledAdjoint`'s docstring). The cost's is the optimal
    cost's (the cost is stationary there); the controls' is not. From away it converges."""
    base = pendulum_problem(101)
    weights = jnp.linspace(0.0, 1.0, 101)

    def outputs(g, guess):
        prob = eqx.tree_at(lambda p: p.params["g"], base, g)
        sol = js.pronto(prob, guess, order=2, adjoint=js.UnrolledAdjoint(), throw=False)
        return jnp.stack([sol.cost, weights @ sol.trajectory.us[:, 0]]), sol.trajectory

    derivatives = jax.jit(jax.jacrev(outputs, has_aux=True))
    from_away, optimum = derivatives(9.81, base.simulate(jnp.zeros((101, 1))))
    at_optimum = derivatives(9.81, optimum)[0]
    np.testing.assert_allclose(at_optimum[0], from_away[0], rtol=1e-5)
    assert abs(at_optimum[1] - from_away[1]) > 0.5 * abs(from_away[1])


def test_the_regulator_weights_move_the_gains_not_the_optimum():
    """Derivatives in the projection regulator's R (implicit adjoint): zero for the optimal
    controls and cost, which do not depend on it, and those of the gains along the optimum
    equal central differences of re-solved problems."""
    prob = pendulum_problem(201)
    guess = js.pronto(prob, jnp.zeros((201, 1)), order=2).trajectory
    weights = jnp.linspace(0.0, 1.0, 201)

    def solve(r):
        regulator = js.Regulator(jnp.diag(jnp.array([1.0, 0.1])), r * jnp.eye(1))
        sol = js.pronto(prob, guess, order=2, regulator=regulator, tol=1e-22, max_steps=30, throw=False)
        return jnp.stack([weights @ sol.trajectory.us[:, 0], weights @ sol.gains[:, 0, 0], sol.cost])

    d_us, d_gains, d_cost = jax.jacfwd(solve)(0.5)
    assert d_us == 0.0 and d_cost == 0.0 and d_gains != 0.0
    h = 1e-3
    fd = (jax.jit(solve)(0.5 + h) - jax.jit(solve)(0.5 - h)) / (2 * h)
    np.testing.assert_allclose(d_gains, fd[1], rtol=1e-5)


def test_a_differentiated_solve_traces_its_iterations_once():
    """Under `jax.grad` (implicit adjoint) the solve's iterations, its longest trace, are
    traced once: the primal and the JVP rule evaluate the one traced program."""
    traced = []
    descent = Traced(js.FirstOrder(), lambda: traced.append(1))
    prob = pendulum_problem(51)
    solve = lambda g: js.pronto(eqx.tree_at(lambda p: p.params["g"], prob, g), jnp.zeros((51, 1)), descent=descent).cost
    jax.jit(jax.grad(solve)).trace(9.81)
    assert len(traced) == 1


def test_vmap_over_problems_equals_loop_with_one_trace():
    """`jax.vmap(pronto)` over 8 problems (x0, parameters and reference weights differ) equals
    solving them one by one, and traces once."""
    base = pendulum_problem(101)
    g = jnp.linspace(8.0, 11.0, 8)
    x0 = jnp.stack([jnp.zeros(8), jnp.linspace(-0.3, 0.3, 8)], axis=1)
    q = jnp.linspace(0.5, 2.0, 8)

    def make(g, x0, q):
        return eqx.tree_at(lambda p: (p.params["g"], p.x0, p.cost.Q), base, (g, x0, base.cost.Q.at[0, 0].set(q)))

    @eqx.debug.assert_max_traces(max_traces=1)
    def solve(prob):
        return js.pronto(prob, jnp.zeros((101, 1)), order=2, throw=False)

    batch = jax.vmap(make)(g, x0, q)
    batched = eqx.filter_jit(eqx.filter_vmap(solve))(batch)
    for i in range(8):
        one = js.pronto(make(g[i], x0[i], q[i]), jnp.zeros((101, 1)), order=2)
        np.testing.assert_allclose(batched.cost[i], one.cost, rtol=1e-10)
        np.testing.assert_allclose(batched.trajectory.us[i], one.trajectory.us, atol=1e-8)
    assert bool(jnp.all(batched.converged))


@pytest.mark.parametrize("adjoint", ["implicit", "unrolled"])
def test_values_captured_by_closures_are_differentiated(adjoint):
    """A value of the caller's transformation captured by a Python closure (the dynamics'
    damping c, the reference's target angle a) is differentiated like a leaf of the problem:
    the same derivatives as the same values passed as parameters and as a `Trajectory`, with
    and without an outer jit. The implicit derivative under jit(grad) and grad (its forward
    mode is the LQ gradient test's `jacfwd`), the unrolled one under grad."""
    base = pendulum_problem(101)
    Q, R, P = base.cost.Q, base.cost.R, base.cost.P
    # the derivative at a few first-order iterations (both ways alike), which is cheaper to
    # compile than Newton's (the derivatives through Newton's steps and at Newton's optimum have
    # their own tests): 3 unrolled (whose compile grows with them), 6 for the implicit rule
    # (which needs a positive definite Lagrangian Hessian, not yet there after 3)
    unrolled = adjoint == "unrolled"
    options = dict(
        adjoint=js.UnrolledAdjoint() if unrolled else js.ImplicitAdjoint(), order=1, max_steps=3 if unrolled else 6
    )

    def solve(problem):
        return js.pronto(problem, jnp.zeros((101, 1)), throw=False, **options).cost

    def captured(theta):
        c, a = theta
        dynamics = lambda t, x, u, p: pendulum(t, x, u, {"g": p["g"], "c": c})
        cost = js.QuadraticCost(Q, R, P, x_ref=lambda t: jnp.stack([a, 0.0 * a]))
        return solve(js.Problem(dynamics, cost, base.x0, base.ts, base.params))

    def as_leaves(theta):
        c, a = theta
        x_ref = js.Trajectory(base.ts, jnp.stack([jnp.full(101, a), jnp.zeros(101)], -1), jnp.zeros((101, 1)))
        cost = js.QuadraticCost(Q, R, P, x_ref=x_ref)
        return solve(js.Problem(pendulum, cost, base.x0, base.ts, {**base.params, "c": c}))

    theta = jnp.array([0.1, jnp.pi])
    expected = jax.grad(as_leaves)(theta)
    assert np.all(np.abs(expected) > 1e-3)
    derivatives = {"grad": jax.grad} if unrolled else {"jit(grad)": lambda f: jax.jit(jax.grad(f)), "grad": jax.grad}
    for name, derivative in derivatives.items():
        np.testing.assert_allclose(derivative(captured)(theta), expected, rtol=1e-8, err_msg=name)


class _DoubleWell(js.AbstractCost):
    """(x^2 - 1)^2 + 0.1 u^2: x = 0 is a maximum of the running cost, so from x0 = 0 the zero
    controls are a stationary point that is not a minimum."""

    def running(self, t, x, u):
        return (x[0] ** 2 - 1.0) ** 2 + 0.1 * u[0] ** 2

    def terminal(self, x):
        return 0.0 * x[0]


def test_a_saddle_is_reported_not_differentiable_instead_of_nan_derivatives():
    """A first-order solve stops at once at a saddle (zero gradient), successfully; its implicit
    derivative does not exist (the tangent LQ problem is indefinite): differentiated, the solve
    says so, and `throw=True` raises instead of returning nan."""
    ts = jnp.linspace(0.0, 1.0, 51)

    def solve(a, throw):
        problem = js.Problem(
            lambda t, x, u, p: jnp.array([p["a"] * x[0] + u[0]]), _DoubleWell(), jnp.zeros(1), ts, {"a": a}
        )
        return js.pronto(
            problem,
            jnp.zeros((51, 1)),
            descent=js.FirstOrder(metric="identity"),
            regulator=js.Regulator(Q=np.eye(1), R=np.eye(1)),
            throw=throw,
        )

    assert solve(0.5, throw=False).status == "successful"
    primal, tangent = jax.jvp(lambda a: solve(a, throw=False), (0.5,), (1.0,))
    assert primal.status == "not_differentiable" and np.isnan(tangent.cost)
    with pytest.raises(Exception, match="implicit derivative does not exist"):
        jax.grad(lambda a: solve(a, throw=True).cost)(0.5)
