"""`BFGS`: second-order steps from damped BFGS estimates of the Lagrangian's blocks."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from strategies import StiffBlocks, once_differentiable_sin
from systems import pendulum_problem

import jaxsens as js


@pytest.fixture(scope="module")
def problem():
    return pendulum_problem()


def _pendulum_once_differentiable(t, x, u, p):
    """The pendulum, whose second derivatives raise `ValueError`."""
    return jnp.array([x[1], -p["g"] * once_differentiable_sin(x[0]) - p["c"] * x[1] + u[0]])


def test_bfgs_reaches_the_newton_swing_up_without_second_derivatives():
    """`BFGS()`: the exact Newton optimum (to the tolerance's 1e-9) with no second derivative of
    the dynamics taken (its sin, computed by numpy, raises on one), a convex model (tau = 1) at every iteration; its
    first step is order 1's (the blocks start as the first-order metric), its second is not (they
    were updated), also after first-order steps and under vmap; where its blocks overstate the
    curvature, the first-order decrement decides when to stop; `descent_profile` of it is refused."""
    small = pendulum_problem(101)
    newton = js.pronto(small, jnp.zeros((101, 1)), order=2)
    first = js.pronto(small, jnp.zeros((101, 1)), order=1)
    once = eqx.tree_at(lambda p: p.dynamics, small, jax.tree_util.Partial(_pendulum_once_differentiable))
    with pytest.raises(ValueError, match="Pure callbacks do not support JVP"):  # Newton's Hessian
        js.pronto(once, jnp.zeros((101, 1)), order=2)
    solve = lambda prob, descent=js.BFGS(), **kwargs: js.pronto(prob, jnp.zeros((101, 1)), descent=descent, **kwargs)
    # the dynamics computed by numpy (slow to call) for the plain BFGS solve, the usual ones for its variants
    for kwargs in ({}, {"first_order_steps": 2}, {"metric": "identity"}):
        sol = solve(once if kwargs == {} else small, js.BFGS(**kwargs))
        n = int(sol.stats.iterations)
        np.testing.assert_allclose(sol.cost, newton.cost, rtol=1e-9, err_msg=str(kwargs))
        assert np.all(np.asarray(sol.stats.curvature[kwargs.get("first_order_steps", 0) : n]) == 1.0), kwargs
        if kwargs == {}:
            np.testing.assert_allclose(float(sol.stats.cost[1]), float(first.stats.cost[1]), rtol=1e-14)
            assert float(sol.stats.cost[2]) != float(first.stats.cost[2])
        assert not np.array_equal(sol.stats.cost, first.stats.cost, equal_nan=True), kwargs
    x0s = jnp.array([[0.0, 0.0], [0.3, 0.0], [-0.2, 0.5]])
    batched = jax.vmap(lambda x0: solve(eqx.tree_at(lambda p: p.x0, small, x0), throw=False))(x0s)
    for x0, cost in zip(x0s, batched.cost):
        np.testing.assert_allclose(cost, solve(eqx.tree_at(lambda p: p.x0, small, x0)).cost, rtol=1e-12)
    # Blocks that overstate the curvature a millionfold make tiny steps whose decrement is below
    # tol at once: the first-order test must keep the solve going, to the same optimum.
    stiff = solve(small, StiffBlocks(js.BFGS()), max_steps=99)
    np.testing.assert_allclose(stiff.cost, newton.cost, rtol=1e-9)
    assert np.any(np.asarray(stiff.stats.curvature[1 : int(stiff.stats.iterations)]) == 0.0)
    for bad, match in (({"first_order_steps": -1}, "first_order_steps"), ({"metric": "hessian"}, "metric")):
        with pytest.raises(ValueError, match=match):
            js.BFGS(**bad)
    with pytest.raises(ValueError, match="BFGS"):
        js.descent_profile(small, newton.trajectory, jnp.array([0.1]), descent=js.BFGS())


def test_lagrangian_gradients_from_the_linearization_equal_autodiff(problem):
    """The BFGS secant's gradients, q_k + A_k' lambda_{k+1} and r_k + B_k' lambda_{k+1}, equal
    `jax.grad` of each interval's discrete Lagrangian term, on the sensitivity-augmented swing-up
    (4 states) at a trajectory off the optimum and a random costate."""
    from jaxsens._linearize import discrete_lagrangian, lagrangian_gradients, linearize, stacked

    augmented = js.with_sensitivity(problem, 1.0, wrt=lambda p: p["c"])
    xi = augmented.simulate(0.3 * jnp.sin(jnp.linspace(0.0, 6.0, 201))[:, None])
    lam = jnp.asarray(np.random.default_rng(0).standard_normal((200, 4)))
    lagrangian = discrete_lagrangian(augmented, 4)
    expected = jax.vmap(jax.grad(lambda k, xu, l: lagrangian(k, xu, l)[0], argnums=1))(
        jnp.arange(200), stacked(xi), lam
    )
    np.testing.assert_allclose(lagrangian_gradients(linearize(augmented, xi), lam), expected, rtol=1e-12, atol=1e-12)


def test_damped_bfgs_meets_the_secant_equation_and_stays_positive_definite():
    """Each block: W+ s = y where s'y >= 0.2 s'Ws (the plain BFGS update); otherwise Powell's
    damped y, W+ s = r with s'r = 0.2 s'Ws, and W+ positive definite although s'y < 0; a
    block whose iterate did not move (s = 0) is kept; all against numpy's formula."""
    from jaxsens._bfgs import damped_bfgs

    rng = np.random.default_rng(0)
    d = 5
    M = rng.standard_normal((3, d, d))
    W = np.einsum("kij,klj->kil", M, M) + d * np.eye(d)
    s = rng.standard_normal((3, d))
    s[2] = 0.0
    y = np.stack([W[0] @ s[0] + 0.3 * s[0], -s[1], rng.standard_normal(d)])
    assert s[0] @ y[0] >= 0.2 * s[0] @ W[0] @ s[0] and s[1] @ y[1] < 0
    Wn = np.asarray(damped_bfgs(jnp.asarray(W), jnp.asarray(s), jnp.asarray(y)))
    np.testing.assert_allclose(Wn[0] @ s[0], y[0], rtol=1e-12)
    sWs = s[1] @ W[1] @ s[1]
    theta = 0.8 * sWs / (sWs - s[1] @ y[1])
    r = theta * y[1] + (1 - theta) * W[1] @ s[1]
    np.testing.assert_allclose(Wn[1] @ s[1], r, rtol=1e-12)
    np.testing.assert_allclose(s[1] @ r, 0.2 * sWs, rtol=1e-12)
    Ws = W[1] @ s[1]
    np.testing.assert_allclose(Wn[1], W[1] - np.outer(Ws, Ws) / sWs + np.outer(r, r) / (s[1] @ r), rtol=1e-12)
    assert np.all(np.linalg.eigvalsh(Wn[:2]) > 0)
    np.testing.assert_array_equal(Wn[2], W[2])
