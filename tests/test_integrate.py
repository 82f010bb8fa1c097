"""The interval integrator: `RK4` as a diffrax solver, and its derivatives."""

import math

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxsens import RK4

# Every test runs both forms of the stages: one `lax.scan` (PRONTO's) and unrolled (rollout's).
pytestmark = pytest.mark.parametrize("unroll", [False, True])


def _step(f, t0, t1, y0, unroll):
    term = diffrax.ODETerm(lambda t, y, args: f(t, y))
    solver = RK4(unroll=unroll)
    y1, *_ = solver.step(term, t0, t1, y0, None, solver.init(term, t0, t1, y0, None), made_jump=False)
    return y1


def test_one_step_on_a_linear_ode_is_the_fourth_order_taylor_polynomial(unroll):
    a, h = -1.3, 0.4
    z = a * h
    y1 = _step(lambda t, y: a * y, 0.0, h, jnp.array(2.0), unroll)
    assert abs(float(y1) - 2.0 * (1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24)) < 1e-15


def test_fourth_order_convergence_in_diffeqsolve_on_a_pytree_state(unroll):
    # y' = -2 t y, w' = y (a tuple state), y(0) = 1, w(0) = 0: y = exp(-t^2), w = sqrt(pi)/2 erf(t)
    def vf(t, state, args):
        y, w = state
        return -2 * t * y, y

    exact = np.array([np.exp(-4.0), np.sqrt(np.pi) / 2 * math.erf(2.0)])

    def error(dt):
        sol = diffrax.diffeqsolve(
            diffrax.ODETerm(vf), RK4(unroll=unroll), 0.0, 2.0, dt, (jnp.array(1.0), jnp.array(0.0))
        )
        return np.abs(np.array([sol.ys[0][-1], sol.ys[1][-1]]) - exact)

    ratio = error(0.025) / error(0.0125)
    assert np.all((15 < ratio) & (ratio < 18)), ratio  # 2^4


def test_hessian_through_the_stages_matches_finite_differences_of_the_gradient(unroll):
    f = lambda t, y: jnp.array([y[0] * y[1] + t, -jnp.sin(y[0]) * y[1]])
    w = jnp.array([0.7, -1.1])
    value = lambda y0: w @ _step(f, 0.1, 0.35, y0, unroll)
    y0 = jnp.array([0.4, 1.2])
    H = jax.hessian(value)(y0)
    eps = 1e-6
    fd = jnp.stack([(jax.grad(value)(y0 + eps * e) - jax.grad(value)(y0 - eps * e)) / (2 * eps) for e in jnp.eye(2)])
    assert jnp.max(jnp.abs(H - fd)) < 1e-8
    assert jnp.max(jnp.abs(H - H.T)) < 1e-14
    J_fwd = jax.jacfwd(lambda y: _step(f, 0.1, 0.35, y, unroll))(y0)
    J_rev = jax.jacrev(lambda y: _step(f, 0.1, 0.35, y, unroll))(y0)
    assert jnp.max(jnp.abs(J_fwd - J_rev)) < 1e-14
    # both forms of the stages give the same step
    other = _step(f, 0.1, 0.35, y0, not unroll)
    assert jnp.max(jnp.abs(_step(f, 0.1, 0.35, y0, unroll) - other)) < 1e-15


def test_a_float32_state_with_a_float64_time_dependence_stays_float32(unroll):
    # time from the float64 tableau, state float32: the step keeps the state's dtype
    f = lambda t, y: -t * y
    y1 = _step(f, jnp.float32(0.0), jnp.float32(0.1), jnp.ones(2, jnp.float32), unroll)
    assert y1.dtype == jnp.float32
    assert jnp.max(jnp.abs(y1 - np.exp(-0.005))) < 1e-6
