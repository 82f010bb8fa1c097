"""Descents: the `AbstractDescent` extension point (a descent written outside the package),
`FirstOrder`, the `order` shorthands, and `descent_profile`."""

import inspect
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from systems import pendulum_problem
from test_lq import problem as lq_problem

import jaxsens as js


@pytest.fixture(scope="module")
def problem():
    return pendulum_problem()


class GradientDescent(js.AbstractDescent):
    """Steepest descent in the controls, with the fixed metric dt_k I: v_k = -scale g_k / dt_k,
    g_k = dh/du_k the reduced gradient (from the open-loop costate lambda_k = q_k + A_k'
    lambda_{k+1}), and z the linearization's response to v, so that zeta is a tangent of the
    feasible trajectories."""

    scale: float = 1.0

    def init(self, problem, trajectory):
        return None

    def step(self, problem, iterate, state):
        lin = iterate.linearization

        def back(lam, stage):
            A, B, q, r = stage
            return q + A.T @ lam, r + B.T @ lam

        _, g = jax.lax.scan(back, lin.p, (lin.A, lin.B, lin.q, lin.r), reverse=True)
        v = -self.scale * g / jnp.diff(iterate.trajectory.ts)[:, None]

        def forward(z, stage):
            A, B, v = stage
            return A @ z + B @ v, z

        z_last, z = jax.lax.scan(forward, jnp.zeros_like(lin.p), (lin.A, lin.B, v))
        z = jnp.concatenate([z, z_last[None]])
        return js.Direction(z, v, jnp.array(True), jnp.zeros((), v.dtype), jnp.array(True)), state


def test_a_descent_of_your_own_reaches_the_optimum():
    """`GradientDescent`, defined here, passed as `pronto(descent=...)`: its first Dh.zeta is
    -sum_k |dh/du_k|^2 / dt_k with the gradient from `jax.grad` of the rollout's cost, and the
    solve ends at the LQ problem's optimum (Newton's, in one step), more slowly."""
    lq = lq_problem(51)
    newton = js.pronto(lq, jnp.zeros((51, 1)), order=2)
    start = lq.simulate(jnp.zeros((51, 1)))
    grad = jax.grad(lambda us: lq.cost_of(lq.simulate(us)))(start.us)[:-1]
    first = js.pronto(lq, start, descent=GradientDescent(), max_steps=1, throw=False)
    expected = -jnp.sum(grad**2 / jnp.diff(lq.ts)[:, None])
    np.testing.assert_allclose(float(first.stats.dh_zeta[0]), float(expected), rtol=1e-10)
    sol = js.pronto(lq, jnp.zeros((51, 1)), descent=GradientDescent(), max_steps=500, tol=1e-10)
    assert int(sol.stats.iterations) > 10 * int(newton.stats.iterations)
    np.testing.assert_allclose(float(sol.cost), float(newton.cost), rtol=1e-9)


def test_order_is_a_shorthand_and_the_descents_fields_left_pronto(problem):
    """`order=1` and `order=2` are `FirstOrder()` and `Newton()` (the same iterates); `pronto`'s
    signature has `descent` and `search` and none of the descents' fields, which raise a
    `TypeError` that says where they went."""
    parameters = inspect.signature(js.pronto).parameters
    assert {"descent", "search", "regulator", "adjoint", "order"} <= parameters.keys()
    assert not {"metric", "hessian", "hessian_every", "first_order_steps"} & parameters.keys()
    guess = jnp.zeros((201, 1))
    for order, descent in ((1, js.FirstOrder()), (2, js.Newton())):
        a = js.pronto(problem, guess, order=order, max_steps=3, throw=False)
        b = js.pronto(problem, guess, descent=descent, max_steps=3, throw=False)
        np.testing.assert_array_equal(a.stats.cost, b.stats.cost)
    moved = {
        "metric": "FirstOrder(metric=",
        "hessian": "BFGS()",
        "hessian_every": "Newton(hessian_every=",
        "first_order_steps": "Newton(first_order_steps=",
    }
    for name, where in moved.items():
        with pytest.raises(TypeError, match=rf"takes no `{name}`.*{re.escape(where)}"):
            js.pronto(problem, guess, **{name: 2})
        with pytest.raises(TypeError, match=name):
            js.descent_profile(problem, problem.simulate(guess), jnp.array([0.5]), **{name: 2})
    cases = [
        (lambda: js.pronto(problem, guess, descent="continuous"), TypeError, "ContinuousFirstOrder"),
        (lambda: js.pronto(problem, guess, descent=js.Armijo()), TypeError, "AbstractDescent"),
        (lambda: js.pronto(problem, guess, order=2, descent=js.Newton()), ValueError, "not both"),
        (lambda: js.pronto(problem, guess, order=3), ValueError, "order"),
        (lambda: js.FirstOrder(metric="hessian"), ValueError, "FirstOrder"),
    ]
    for make, error, match in cases:
        with pytest.raises(error, match=match):
            make()


def test_descent_profile_matches_model_to_first_order(problem, tmp_path):
    """phi(gamma) - m(gamma) = O(gamma^2), and O(gamma^3) for the exact Newton model."""
    start = js.pronto(problem, jnp.zeros((201, 1)), max_steps=3, throw=False).trajectory
    gammas = jnp.array([1e-3, 2e-3])
    for descent, power in ((js.FirstOrder(), 2), (js.Newton(), 3)):
        prof = js.descent_profile(problem, start, gammas, descent=descent)
        gap = np.abs(np.asarray(prof.cost - prof.model))
        assert 2 ** (power - 0.5) < gap[1] / gap[0] < 2 ** (power + 0.5), (descent, gap)
    from jaxsens import plotting

    plotting.descent(tmp_path / "descent.png", js.descent_profile(problem, start, jnp.linspace(0, 1, 41)))
    assert (tmp_path / "descent.png").stat().st_size > 0


def test_projecting_with_the_descents_gains_needs_a_descent_that_has_them(problem):
    """`Regulator(projection="descent")` refuses a descent whose directions carry no LQ gains
    (one of your own, as `GradientDescent`; `ContinuousFirstOrder`, also in `descent_profile`), and a
    projection it does not know, naming what to pass."""
    lean = js.Regulator(projection="descent")
    us = jnp.zeros((problem.ts.shape[0], 1))
    with pytest.raises(ValueError, match=re.escape("`GradientDescent`'s directions carry none (`Direction.gains`)")):
        js.pronto(problem, us, descent=GradientDescent(), regulator=lean, max_steps=1, throw=False)
    with pytest.raises(ValueError, match="`ContinuousFirstOrder` solves a continuous one"):
        js.pronto(problem, us, descent=js.ContinuousFirstOrder(), regulator=lean, max_steps=1, throw=False)
    with pytest.raises(ValueError, match="`ContinuousFirstOrder` solves a continuous one"):  # and its profile
        js.descent_profile(
            problem, problem.simulate(us), jnp.array([0.5]), descent=js.ContinuousFirstOrder(), regulator=lean
        )
    with pytest.raises(ValueError, match=re.escape("`Regulator(projection=...)` must be 'regulator' or 'descent'")):
        js.Regulator(projection="ddp")
