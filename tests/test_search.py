"""Line searches: `Armijo`'s backtracking and extrapolation, and a search of your own."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from strategies import Scaled
from systems import pendulum_problem

import jaxsens as js

SEARCH = js.Armijo()


@pytest.fixture(scope="module")
def problem():
    return pendulum_problem()


def test_extrapolating_search_takes_the_quadratic_fits_minimizer():
    """`Armijo(max_step=...)`: after a full step is accepted at once, one trial at the
    minimizer of the quadratic through h(0), Dh.zeta and h(1) (clipped to `max_step`), kept
    only if lower; none after a backtrack, and none with the default `max_step=1`."""

    def search(a, max_step, blowup_beyond=np.inf):
        # h(gamma) = 10 - gamma + a gamma^2 along a direction with Dh.zeta = -1; the trial's
        # "trajectory" is gamma itself, so the result shows which trial was kept
        h = lambda g: jnp.where(g > blowup_beyond, jnp.inf, 10.0 - g + a * g**2)
        found = js.Armijo(max_step=max_step)(lambda g: (g, h(g)), jnp.array(10.0), jnp.array(-1.0))
        assert float(found.trajectory) == float(found.step) and float(found.cost) == float(h(found.step))
        return float(found.step), int(found.backtracks)

    assert search(0.25, 4.0) == (2.0, 0)  # the minimizer 1 / (2 a)
    assert search(0.25, 1.5) == (1.5, 0)  # clipped
    assert search(0.25, 1.0) == (1.0, 0)  # backtracking only
    assert search(-0.05, 3.0) == (3.0, 0)  # concave: max_step
    assert search(0.25, 4.0, blowup_beyond=1.5) == (1.0, 0)  # a non-finite trial is not kept
    assert search(0.48, 4.0) == (1.0, 0)  # minimizer 1.04: not worth a trial
    assert search(0.9, 4.0)[0] < 1.0  # gamma = 1 fails Armijo: backtracking, no extrapolation
    steps = jax.vmap(lambda a: js.Armijo(max_step=4.0)(lambda g: (g, 10.0 - g + a * g**2), 10.0, -1.0).step)(
        jnp.array([0.25, 0.48, 0.125])
    )
    np.testing.assert_array_equal(steps, [2.0, 1.0, 4.0])
    # none from an infinite cost (PRONTO's first pass projects the guess) or along Dh.zeta = 0
    assert float(js.Armijo(max_step=4.0)(lambda g: (g, 5.0 - g), jnp.array(jnp.inf), jnp.array(0.0)).step) == 1.0
    assert float(js.Armijo(max_step=4.0)(lambda g: (g, 5.0 - g), jnp.array(5.0), jnp.array(0.0)).step) == 1.0
    # reverse mode where the fit's curvature is zero (h linear: gamma = max_step, h = 10 + 4 s)
    slope = jax.grad(lambda s: js.Armijo(max_step=4.0)(lambda g: (g, 10.0 + s * g), 10.0, s, "bounded").cost)
    assert float(slope(-1.0)) == 4.0


def test_a_trial_of_no_decrease_fails_the_search_below_the_costs_rounding():
    """In float32 the predicted decrease alpha gamma Dh.zeta (here at most 4e-9) is below the
    rounding of a cost of 10: added to the cost it added nothing, so a trial that did not lower
    the cost passed (a float32 sensitivity solve took such steps, of no decrease, until
    `max_steps`). A decrease as large as predicted still passes."""
    f32 = lambda v: jnp.asarray(v, jnp.float32)
    flat = js.Armijo()(lambda g: (g, f32(10.0)), f32(10.0), f32(-1e-8))
    assert not bool(flat.accepted) and int(flat.backtracks) == 25
    lower = js.Armijo()(lambda g: (g, f32(10.0) - f32(1e-6) * g), f32(10.0), f32(-1e-6))
    assert bool(lower.accepted) and float(lower.step) == 1.0


def test_extrapolating_search_makes_up_for_overstated_curvature(problem):
    """BFGS steps a quarter of their length (a model that overstates the curvature, as BFGS's
    blocks did on the vehicle's sensitivity problem): with `max_step=4` the solve takes steps
    above 1 and reaches the same swing-up in fewer iterations than backtracking alone."""
    newton = js.pronto(problem, jnp.zeros((201, 1)), order=2)
    sols = {
        ms: js.pronto(
            problem,
            jnp.zeros((201, 1)),
            descent=Scaled(js.BFGS(), 0.25),
            max_steps=300,
            tol=1e-10,
            search=js.Armijo(max_step=ms),
        )
        for ms in (1.0, 4.0)
    }
    for sol in sols.values():
        np.testing.assert_allclose(sol.cost, newton.cost, rtol=1e-8)
        n = int(sol.stats.iterations)
        c, dh, step = (np.asarray(a) for a in (sol.stats.cost[: n + 1], sol.stats.dh_zeta[:n], sol.stats.step[:n]))
        # every step decreases the cost at least as Armijo asks of the step it extrapolated from
        assert np.all(c[1:] <= c[:-1] + SEARCH.alpha * np.minimum(step, 1.0) * dh)
    assert np.max(np.asarray(sols[1.0].stats.step)) <= 1.0 < np.max(np.asarray(sols[4.0].stats.step))
    assert int(sols[4.0].stats.iterations) < int(sols[1.0].stats.iterations)


class FixedStep(js.AbstractSearch):
    """A search of your own: always the step `gamma`, accepted where the cost is finite."""

    gamma: float

    def __call__(self, trial, cost, dh_zeta, loop_kind="lax", skip=False):
        trajectory, c = trial(jnp.asarray(self.gamma, jnp.result_type(cost)))
        return js.SearchResult(trajectory, c, jnp.asarray(self.gamma), jnp.array(0), ~skip & jnp.isfinite(c))


def test_a_search_of_your_own_sets_every_step():
    """`pronto(search=FixedStep(0.5))` on an LQ problem, whose Newton model is exact and whose
    projection of a tangent step is the step itself: each half step halves the distance to the
    optimum, so the decrement -Dh.zeta falls by exactly 4 per iteration, every recorded step is
    0.5, and the solve ends at the optimum that full Newton steps reach in one."""
    from test_lq import problem as lq_problem

    lq = lq_problem(201)
    exact = js.pronto(lq, jnp.zeros((201, 1)), order=2)
    half = js.pronto(lq, jnp.zeros((201, 1)), order=2, search=FixedStep(0.5), tol=1e-12, max_steps=40)
    n = int(half.stats.iterations)
    dh = np.asarray(half.stats.dh_zeta[: n + 1])
    assert half.converged and n > 10
    np.testing.assert_allclose(dh[1:] / dh[:-1], 0.25, rtol=1e-6)
    np.testing.assert_array_equal(np.asarray(half.stats.step[:n]), 0.5)
    np.testing.assert_allclose(float(half.cost), float(exact.cost), rtol=1e-12)
    with pytest.raises(TypeError, match="AbstractSearch"):
        js.pronto(lq, jnp.zeros((201, 1)), search=lambda *args: None)
