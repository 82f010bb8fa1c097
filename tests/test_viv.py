"""The variable-inertia vehicle and the Lagrangian helper."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import viv_closed_form

import jaxsens as js
from jaxsens.models import viv

FIELDS = ("mu", "m_b", "J_b", "m_m", "a", "b", "g", "c_lat", "c_lon")


def test_accelerations_match_hand_derived_closed_form():
    rng = np.random.default_rng(0)
    for _ in range(20):
        x = rng.normal(size=8)
        x[3] *= 0.05  # the mass stays within the wheelbase
        u = rng.normal(size=3) * np.array([10.0, 0.5, 1.0])
        p = {k: v * rng.uniform(0.7, 1.3) for k, v in viv_closed_form.DEFAULTS.items()}
        ours = viv.dynamics(0.0, jnp.asarray(x), jnp.asarray(u), viv.Params(**p))
        np.testing.assert_allclose(ours, viv_closed_form.dynamics(x, u, p), rtol=1e-12, atol=1e-12)


def _integrate(f, x0, T, steps):
    traj = js.Trajectory(
        jnp.linspace(0.0, T, steps + 1),
        jnp.broadcast_to(x0, (steps + 1, x0.shape[0])),
        jnp.zeros((steps + 1, 3 if x0.shape[0] == 8 else 1)),
    )
    return js.rollout(f, traj, None, None, substeps=4).xs


def test_frictionless_vehicle_conserves_energy_and_momentum():
    p = viv.Params(mu=0.0)
    f = lambda t, x, u, _: viv.dynamics(t, x, u, p)
    x0 = jnp.array([0.0, 0.0, 0.3, 0.04, 0.5, -0.2, 1.5, 0.0])
    xs = _integrate(f, x0, 20.0, 2000)
    energy = jax.vmap(lambda x: viv.lagrangian(x[:4], x[4:], p))(xs)
    # linear momentum: dL/d(x', y')
    momentum = jax.vmap(lambda x: jax.grad(viv.lagrangian, argnums=1)(x[:4], x[4:], p)[:2])(xs)
    np.testing.assert_allclose(energy, energy[0], rtol=1e-9)
    np.testing.assert_allclose(momentum, jnp.broadcast_to(momentum[0], momentum.shape), atol=1e-9)
    assert np.ptp(np.asarray(xs[:, 2])) > 1.0  # it did rotate


@pytest.mark.parametrize("scalar_coordinates", [False, True])
def test_double_pendulum_matches_textbook_equations(scalar_coordinates):
    m1, m2, l1, l2, g = 1.0, 0.7, 1.2, 0.8, 9.81

    def L(q, qd, p):
        a, b = q
        ad, bd = qd
        T = 0.5 * (m1 + m2) * l1**2 * ad**2 + 0.5 * m2 * l2**2 * bd**2 + m2 * l1 * l2 * ad * bd * jnp.cos(a - b)
        V = -(m1 + m2) * g * l1 * jnp.cos(a) - m2 * g * l2 * jnp.cos(b)
        return T - V

    f = js.lagrangian_dynamics(L, lambda t, q, qd, u, p: jnp.zeros(2), scalar_coordinates=scalar_coordinates)
    rng = np.random.default_rng(1)
    for _ in range(10):
        a, b, ad, bd = rng.normal(size=4)
        d = a - b
        den = 2 * m1 + m2 - m2 * np.cos(2 * d)
        add = (
            -g * (2 * m1 + m2) * np.sin(a)
            - m2 * g * np.sin(a - 2 * b)
            - 2 * np.sin(d) * m2 * (bd**2 * l2 + ad**2 * l1 * np.cos(d))
        ) / (l1 * den)
        bdd = (2 * np.sin(d) * (ad**2 * l1 * (m1 + m2) + g * (m1 + m2) * np.cos(a) + bd**2 * l2 * m2 * np.cos(d))) / (
            l2 * den
        )
        x = jnp.array([a, b, ad, bd])
        out = f(0.0, x, jnp.zeros(0), None)
        np.testing.assert_allclose(out[2:], [add, bdd], rtol=1e-11)
        # With scalar coordinates a JVP evaluates the scalar form (f's values are the array form's).
        out, _ = jax.jvp(lambda x: f(0.0, x, jnp.zeros(0), None), (x,), (jnp.ones(4),))
        np.testing.assert_allclose(out[2:], [add, bdd], rtol=1e-11)


def test_lagrangian_dynamics_refuses_bad_shapes():
    """A force of the wrong size (which would broadcast over the coordinates), a bad
    n_kinematic, a state that is not [q, q'] (also with scalar coordinates, where the tuples
    were built first and an odd length gave an IndexError), missing kinematic controls and a
    Lagrangian that is not a scalar (a dot_general error from its derivatives) raise by name."""
    L = lambda q, qd, p: 0.5 * qd @ qd - jnp.cos(q[0])
    zeros = lambda t, q, qd, u, p: jnp.zeros(2 - p)
    cases = [
        (lambda: js.lagrangian_dynamics(L, lambda t, q, qd, u, p: u[:1])(0.0, jnp.ones(4), jnp.ones(1), None), "force"),
        (lambda: js.lagrangian_dynamics(L, zeros, n_kinematic=-1), "n_kinematic"),
        (lambda: js.lagrangian_dynamics(L, zeros)(0.0, jnp.ones(3), jnp.ones(0), 0), "x"),
        (
            lambda: js.lagrangian_dynamics(
                lambda q, qd, p: 0.5 * qd[0] ** 2 - jnp.cos(q[0]), zeros, scalar_coordinates=True
            )(0.0, jnp.ones(3), jnp.ones(0), 0),
            "x",
        ),
        (lambda: js.lagrangian_dynamics(L, zeros, n_kinematic=2)(0.0, jnp.ones(4), jnp.ones(2), 2), "x"),
        (lambda: js.lagrangian_dynamics(L, zeros, n_kinematic=1)(0.0, jnp.ones(4), jnp.ones(0), 1), "controls"),
        *[
            (
                lambda s=s: js.lagrangian_dynamics(
                    lambda q, qd, p: jnp.stack([qd[0] ** 2, qd[1] ** 2]), zeros, scalar_coordinates=s
                )(0.0, jnp.ones(4), jnp.ones(0), 0),
                r"must return a scalar, the Lagrangian; got shape \(2,\)",
            )
            for s in (False, True)
        ],
    ]
    for make, match in cases:
        with pytest.raises(ValueError, match=match):
            make()
    np.testing.assert_allclose(
        js.lagrangian_dynamics(L, zeros, n_kinematic=1)(0.0, jnp.ones(4), jnp.ones(1), 1),
        [1, 1, np.sin(1), 1],
        rtol=1e-14,
    )  # q0'' = dL/dq0
    # a list, or integer states, in either form (they raised AttributeError and TypeError)
    indexed = lambda q, qd, p: 0.5 * (qd[0] ** 2 + qd[1] ** 2) - jnp.cos(q[0])  # for both forms
    for scalar_coordinates in (False, True):
        f = js.lagrangian_dynamics(indexed, zeros, n_kinematic=1, scalar_coordinates=scalar_coordinates)
        np.testing.assert_allclose(f(0.0, [1, 1, 1, 1], [1.0], 1), [1, 1, np.sin(1), 1], rtol=1e-14)


def test_conservative_system_keeps_energy():
    def L(q, qd, p):
        return 0.5 * qd @ qd - 0.5 * p * jnp.sum(q**2) - 0.1 * q[0] ** 4

    f = js.lagrangian_dynamics(L, lambda t, q, qd, u, p: jnp.zeros(2))
    H = lambda x: 0.5 * x[2:] @ x[2:] + 0.5 * 2.0 * jnp.sum(x[:2] ** 2) + 0.1 * x[0] ** 4
    traj = js.Trajectory(jnp.linspace(0, 50.0, 5001), jnp.zeros((5001, 4)), jnp.zeros((5001, 1)))
    xs = js.rollout(f, traj, None, jnp.array(2.0), x0=jnp.array([1.0, 0.0, 0.0, 0.7]), substeps=2).xs
    energy = jax.vmap(H)(xs)
    np.testing.assert_allclose(energy, energy[0], rtol=1e-8)
    scalar = js.lagrangian_dynamics(L, lambda t, q, qd, u, p: jnp.zeros(2), scalar_coordinates=True)
    with pytest.raises(TypeError, match="scalar_coordinates=False"):
        scalar(0.0, jnp.ones(4), jnp.zeros(0), 2.0)
    with pytest.raises(TypeError, match="scalar_coordinates=False"):  # derivatives only
        jax.jvp(lambda x: scalar(0.0, x, jnp.zeros(0), 2.0), (jnp.ones(4),), (jnp.ones(4),))


def test_scalar_coordinates_give_the_same_derivatives():
    """The vehicle's dynamics (scalar coordinates) and the array form, with the Jacobian and
    the Hessian of lambda' f that PRONTO's steps use."""
    array_form = js.lagrangian_dynamics(viv.lagrangian, viv.generalized_force, n_kinematic=1)
    p = viv.Params()
    lam = jnp.linspace(-1.0, 1.0, 8)
    rng = np.random.default_rng(2)
    xu = jnp.asarray(np.concatenate([rng.normal(size=(5, 8)) * 0.5, rng.normal(size=(5, 3))], axis=1))
    forms = [lambda xu, f=f: f(0.0, xu[:8], xu[8:], p) for f in (viv.dynamics, array_form)]
    for derivative in (lambda F: F, jax.jacfwd, lambda F: jax.hessian(lambda xu: lam @ F(xu))):
        a, b = (jax.jit(jax.vmap(derivative(F)), compiler_options=js.compiler_options())(xu) for F in forms)
        np.testing.assert_allclose(a, b, rtol=1e-11, atol=1e-11)


def test_desired_path_at_and_between_corners():
    d = jax.jit(viv.desired_state)
    T1, T2, T3, T4 = viv.CORNERS
    np.testing.assert_allclose(viv.CORNERS, (20 / 7, 25 / 7, 45 / 7, 50 / 7))
    cases = {
        0.0: [0, 0, 0, 0, 0.7, 0, 0, 0],
        T1 / 2: [1.0, 0, 0, 0, 0.7, 0, 0, 0],
        T1: [2.0, 0, np.pi / 2, 0, 0, 0.7, 0, 0],
        (T1 + T2) / 2: [2.0, 0.25, np.pi / 2, 0, 0, 0.7, 0, 0],
        T2: [2.0, 0.5, np.pi, 0, -0.7, 0, 0, 0],
        (T2 + T3) / 2: [1.0, 0.5, np.pi, 0, -0.7, 0, 0, 0],
        T3: [0.0, 0.5, np.pi / 2, 0, 0, 0.7, 0, 0],
        T4: [0.0, 1.0, 0, 0, 0.7, 0, 0, 0],
        10.0: [2.0, 1.0, 0, 0, 0.7, 0, 0, 0],
    }
    for t, want in cases.items():
        np.testing.assert_allclose(d(t), want, atol=1e-12, err_msg=f"t = {t}")
    # the position is continuous across each corner; the heading jumps (the path is infeasible)
    for Tc in viv.CORNERS:
        np.testing.assert_allclose(d(Tc - 1e-9)[:2], d(Tc)[:2], atol=1e-8)


@pytest.mark.parametrize("n_intervals", [14, 140, 700])
def test_every_interval_sees_its_own_segment(n_intervals):
    """`viv.grid` puts each corner on a grid point to the float, so that with RK4's stages
    (`_integrate.interval_flow`: t_k, ..., just below t_{k+1}) the interval that starts at a
    corner takes the next segment's heading and the one that ends there its own."""
    ts = np.asarray(viv.grid(n_intervals))
    assert ts.shape == (n_intervals + 1,) and ts[0] == 0.0 and ts[-1] == viv.T_FINAL
    np.testing.assert_allclose(np.diff(ts), viv.T_FINAL / n_intervals, rtol=1e-12)
    heading = lambda t: float(viv.desired_state(t)[2])
    headings = (0.0, np.pi / 2, np.pi, np.pi / 2, 0.0)
    for i, corner in enumerate(viv.CORNERS):
        k = int(np.flatnonzero(ts == corner)[0])  # raises if the corner is not a grid point
        assert heading(ts[k]) == headings[i + 1]
        assert heading(np.nextafter(ts[k], ts[k - 1])) == headings[i]


def test_dynamics_vmap_over_mu_and_grad_every_field():
    x = jnp.array([0.1, 0.2, 0.3, 0.02, 0.7, 0.1, 0.4, 0.05])
    u = jnp.array([5.0, 0.1, 0.3])
    mus = jnp.linspace(0.3, 1.2, 7)
    jit = lambda fn: jax.jit(fn, compiler_options=js.compiler_options())  # op by op: 5.6x longer
    dynamics = jit(viv.dynamics)
    batched = jax.vmap(lambda mu: dynamics(0.0, x, u, viv.Params(mu=mu)))(mus)
    loop = jnp.stack([dynamics(0.0, x, u, viv.Params(mu=mu)) for mu in mus])
    np.testing.assert_allclose(batched, loop, rtol=1e-13)
    grads = jit(jax.grad(lambda p: jnp.sum(viv.dynamics(0.0, x, u, p) ** 2)))(viv.Params())
    for name in FIELDS:
        assert np.isfinite(getattr(grads, name)) and getattr(grads, name) != 0, name


def test_params_of_any_number_type_share_one_compiled_function():
    """`viv.Params` stores every field in JAX's default float dtype, strongly typed: a Python
    float, a numpy float, a JAX float64 or float32 scalar and an int for mu trace a jitted
    function of the parameters once (a weakly typed 0.7 and a strong float64 compiled twice)."""
    x, u = jnp.full(8, 0.1), jnp.array([5.0, 0.1, 0.3])
    dynamics = jax.jit(eqx.debug.assert_max_traces(lambda p: viv.dynamics(0.0, x, u, p), max_traces=1))
    for mu in (0.7, np.float64(0.8), jnp.float64(0.9), jnp.float32(0.5), 1):
        dynamics(viv.Params(mu=mu))


def test_vehicle_sensitivity_to_mu_matches_finite_differences():
    problem = viv.problem(sensitivity=True, n_intervals=700)
    ts = problem.ts
    us = jnp.stack([8.0 * jnp.sin(ts), 0.05 * jnp.cos(2 * ts), 0.3 * jnp.sin(3 * ts)], axis=-1)
    guess = js.Trajectory(ts, jnp.broadcast_to(problem.x0, (ts.shape[0], 16)), us)
    S = js.rollout(problem.dynamics, guess, None, problem.params).xs[:, 8:]

    def run(mu):
        plain = js.Trajectory(ts, guess.xs[:, :8], us)
        return js.rollout(viv.dynamics, plain, None, viv.Params(mu=mu)).xs

    eps = 1e-6
    S_fd = (run(0.7 + eps) - run(0.7 - eps)) / (2 * eps)
    scale = float(jnp.max(jnp.abs(S_fd)))
    assert scale > 0.1
    np.testing.assert_allclose(S, S_fd, atol=1e-6 * scale)


def test_problem_builder():
    std = viv.problem(n_intervals=14)
    sen = viv.problem(sensitivity=True, n_intervals=14)
    assert std.x0.shape == (8,) and sen.x0.shape == (16,)
    np.testing.assert_allclose(sen.cost.weight, np.eye(8))
    np.testing.assert_allclose(sen.cost.terminal_weight, np.zeros((8, 8)))
    np.testing.assert_allclose(std.cost.Q, viv.Q)
    assert np.allclose(np.min(np.abs(np.asarray(std.ts)[:, None] - np.asarray(viv.CORNERS)), axis=0), 0)


def test_reference_is_the_desired_path_plus_the_mass_guide():
    ts = jnp.linspace(0.0, viv.T_FINAL, 1401)
    np.testing.assert_array_equal(jax.vmap(viv.Reference())(ts), viv.desired_state(ts))
    guide = viv.Reference((0.3, -0.2))
    xs, plain = jax.vmap(guide)(ts), viv.desired_state(ts)
    others = np.array([0, 1, 2, 4, 5, 6])
    np.testing.assert_array_equal(xs[:, others], plain[:, others])
    for t, shift in zip(viv.HAIRPIN_TIMES, (0.3, -0.2)):
        np.testing.assert_allclose(guide(t)[3], shift, rtol=1e-12)
        np.testing.assert_allclose(guide(t)[7], 0.0, atol=1e-12)
    np.testing.assert_allclose(xs[:, 7], jax.vmap(jax.grad(lambda t: guide(t)[3]))(ts), atol=1e-12)
    assert abs(float(guide(0.0)[3])) < 1e-12 and abs(float(guide(viv.T_FINAL)[3])) < 1e-12
    with pytest.raises(ValueError, match="mass_shift"):
        viv.Reference((0.3,))


def test_spd_solve_derivatives_match_lapack_solve_to_third_order():
    from jaxsens._linalg import spd_solve

    rng = np.random.default_rng(3)
    G, H = jnp.asarray(rng.normal(size=(2, 3, 3)))
    b0, b1 = jnp.asarray(rng.normal(size=(2, 3)))

    def system(theta):  # an SPD matrix and a right-hand side, both nonlinear in theta
        A = G + jnp.sin(theta[0]) * H
        return A @ A.T + (1.0 + theta[1] ** 2) * jnp.eye(3), b0 * jnp.cos(theta[1]) + b1 * theta[0] ** 2

    ours = lambda theta: spd_solve(*system(theta))
    lapack = lambda theta: jnp.linalg.solve(*system(theta))
    theta = jnp.array([0.3, -0.7])
    third = lambda f: jax.jacfwd(jax.jacrev(jax.jacfwd(f)))
    for derivative in (lambda f: f, jax.jacfwd, jax.jacrev, third):
        got, want = (jax.jit(derivative(f))(theta) for f in (ours, lapack))  # op by op: 2.3x longer
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12)
