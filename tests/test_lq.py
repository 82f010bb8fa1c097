"""PRONTO and tvlqr on linear-quadratic problems, against the exact continuous-time optimum; the
discrete LQ solve against its dense KKT solution."""

import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import jaxsens as js

A = np.array([[0.0, 1.0], [-2.0, -0.3]])
B = np.array([[0.0], [1.0]])
Q = np.diag([3.0, 0.5])
R = np.array([[0.2]])
P = np.diag([2.0, 1.0])
X0 = np.array([1.0, -0.5])
T = 2.0


def x_ref(t):
    return jnp.array([jnp.sin(2 * t), 2 * jnp.cos(2 * t)])


def linear(t, x, u, p):
    return jnp.asarray(A) @ x + jnp.asarray(B) @ u


def exact_optimum():
    """J* = 1/2 x0' P(0) x0 + s(0)' x0 + c(0) from the Riccati, affine and scalar ODEs."""
    Rinv = np.linalg.inv(R)

    def rhs(t, y):
        Pm, s = y[:4].reshape(2, 2), y[4:6]
        r = np.asarray(x_ref(t))
        dP = -(A.T @ Pm + Pm @ A - Pm @ B @ Rinv @ B.T @ Pm + Q)
        ds = -(A.T @ s - Pm @ B @ Rinv @ B.T @ s - Q @ r)
        dc = -(0.5 * r @ Q @ r - 0.5 * s @ B @ Rinv @ B.T @ s)
        return np.concatenate([dP.ravel(), ds, [dc]])

    rT = np.asarray(x_ref(T))
    yT = np.concatenate([P.ravel(), -P @ rT, [0.5 * rT @ P @ rT]])
    sol = solve_ivp(rhs, (T, 0.0), yT, rtol=1e-12, atol=1e-12, dense_output=True)
    y0 = sol.y[:, -1]
    P0, s0, c0 = y0[:4].reshape(2, 2), y0[4:6], y0[6]
    return 0.5 * X0 @ P0 @ X0 + s0 @ X0 + c0, sol


def problem(N):
    cost = js.QuadraticCost(Q, R, P, x_ref=x_ref)
    return js.Problem(linear, cost, X0, jnp.linspace(0.0, T, N), None)


def test_pronto_reaches_exact_lq_optimum():
    J_exact, _ = exact_optimum()
    sol = js.pronto(problem(4001), jnp.zeros((4001, 1)))
    assert sol.converged
    assert abs(float(sol.cost) - J_exact) / J_exact < 1e-5


def test_discretization_error_shrinks_quadratically():
    """Held controls: the optimum's cost error is O(dt^2), so halving dt quarters it."""
    J_exact, _ = exact_optimum()
    errors = [abs(float(js.pronto(problem(N), jnp.zeros((N, 1))).cost) - J_exact) for N in (201, 401)]
    assert 3.0 < errors[0] / errors[1] < 5.0


def test_newton_step_solves_lq_in_one_step():
    """On an LQ problem the second-order model is exact: one full step reaches the optimum."""
    sol = js.pronto(problem(201), jnp.zeros((201, 1)), order=2)
    assert int(sol.stats.iterations) == 1
    assert float(sol.stats.step[0]) == 1.0 and float(sol.stats.curvature[0]) == 1.0
    assert abs(float(sol.stats.dh_zeta[1])) < 1e-20


@pytest.mark.parametrize("order", [1, 2])
def test_sampled_model_step_is_nearly_exact_on_lq(order):
    """The first-order and the sampled Newton model take Q dt, R dt at the nodes: exact up to O(dt^2)."""
    sol = js.pronto(problem(201), jnp.zeros((201, 1)), order=order)
    c = np.asarray(sol.stats.cost)
    assert float(sol.stats.step[0]) == 1.0
    assert (c[1] - float(sol.cost)) / float(sol.cost) < 1e-4


def test_tvlqr_continuous_matches_scipy_riccati():
    _, ref = exact_optimum()
    ts = jnp.linspace(0.0, T, 101)
    traj = js.Trajectory(ts, jnp.zeros((101, 2)), jnp.zeros((101, 1)))
    K = js.tvlqr(linear, traj, Q, R, P, method="continuous")
    P_ref = np.stack([ref.sol(float(t))[:4].reshape(2, 2) for t in ts])
    K_ref = np.linalg.inv(R) @ B.T @ P_ref
    np.testing.assert_allclose(K, K_ref, rtol=1e-6, atol=1e-8)


def test_tvlqr_discrete_converges_to_continuous():
    _, ref = exact_optimum()
    errs = []
    for N in (101, 201):
        ts = jnp.linspace(0.0, T, N)
        traj = js.Trajectory(ts, jnp.zeros((N, 2)), jnp.zeros((N, 1)))
        K = np.asarray(js.tvlqr(linear, traj, Q, R, P))
        K_ref = np.stack([np.linalg.inv(R) @ B.T @ ref.sol(float(t))[:4].reshape(2, 2) for t in ts])
        errs.append(np.max(np.abs(K[:-1] - K_ref[:-1])))
    assert errs[1] < 0.6 * errs[0] and errs[1] < 0.05 * np.max(np.abs(K_ref))


def test_continuous_regulator_projection_reaches_the_same_optimum():
    """The projection's gains only shape the path: diffrax's continuous Riccati gains give the
    same optimum as the discrete ones."""
    reg = js.Regulator(Q, R, P, method="continuous")
    sol = js.pronto(problem(201), jnp.zeros((201, 1)), regulator=reg)
    ref = js.pronto(problem(201), jnp.zeros((201, 1)))
    np.testing.assert_allclose(float(sol.cost), float(ref.cost), rtol=1e-9)
    K = js.tvlqr(linear, sol.trajectory, Q, R, P, method="continuous")
    np.testing.assert_allclose(sol.gains, K, rtol=1e-10)


def test_continuous_descent_step_is_accurate_to_dt2_and_the_solve_ends_at_the_discrete_optimum():
    """`ContinuousFirstOrder()` (diffrax's Riccati, affine and z ODEs): its first step from zero
    controls lands within O(dt^2) of the exact continuous optimum, below 1e-5 on fine grids.
    Its direction is the discrete one's to O(dt) only, so near the optimum it stops decreasing
    the discrete cost (Dh.zeta > 0), 4e-7 above the discrete optimum on 2001 points; the
    discrete step then takes over, and the solve ends at that optimum."""
    J_exact, _ = exact_optimum()
    errors = []
    for N in (1001, 2001):
        sol = js.pronto(problem(N), jnp.zeros((N, 1)), descent=js.ContinuousFirstOrder())
        errors.append(abs(float(sol.stats.cost[1]) - J_exact) / J_exact)
        discrete = js.pronto(problem(N), jnp.zeros((N, 1)))
        np.testing.assert_allclose(float(sol.cost), float(discrete.cost), rtol=1e-12)
        assert np.all(np.asarray(sol.stats.dh_zeta[: int(sol.stats.iterations) + 1]) < 0)
    assert errors[1] < 1e-5 and 3.0 < errors[0] / errors[1] < 5.0


def test_discrete_lq_solve_equals_the_dense_kkt_solution():
    """`lq_solve` on random time-varying data with cross terms, offsets e and a start z0, against
    the same equality-constrained quadratic program solved densely (its KKT system): the
    Riccati and affine passes give the exact discrete optimum."""
    from jaxsens._riccati import lq_solve

    rng = np.random.default_rng(0)
    K, n, m = 6, 3, 2
    A = rng.normal(size=(K, n, n))
    B = rng.normal(size=(K, n, m))
    M = rng.normal(size=(K, n + m, n + m))
    W = M @ M.transpose(0, 2, 1) + 0.5 * np.eye(n + m)
    MP = rng.normal(size=(n, n))
    WP = MP @ MP.T + np.eye(n)
    q, r, p = rng.normal(size=(K, n)), rng.normal(size=(K, m)), rng.normal(size=n)
    e, z0 = rng.normal(size=(K, n)), rng.normal(size=n)
    sol = lq_solve(*map(jnp.asarray, (A, B, W, WP, q, r, p, e, z0)))
    assert bool(sol.ok)

    # Variables w = (z_0, v_0, z_1, v_1, ..., z_{K-1}, v_{K-1}, z_K); constraints z_0 = z0 and
    # z_{k+1} = A_k z_k + B_k v_k + e_k.
    size = K * (n + m) + n
    H, g = np.zeros((size, size)), np.zeros(size)
    C, d = [], []
    at = lambda k: k * (n + m)
    for k in range(K):
        H[at(k) : at(k + 1), at(k) : at(k + 1)] = W[k]
        g[at(k) : at(k) + n], g[at(k) + n : at(k + 1)] = q[k], r[k]
        row = np.zeros((n, size))
        row[:, at(k + 1) : at(k + 1) + n] = np.eye(n)
        row[:, at(k) : at(k) + n], row[:, at(k) + n : at(k + 1)] = -A[k], -B[k]
        C.append(row)
        d.append(e[k])
    H[at(K) :, at(K) :], g[at(K) :] = WP, p
    start = np.zeros((n, size))
    start[:, :n] = np.eye(n)
    C, d = np.vstack([start] + C), np.concatenate([z0] + d)
    kkt = np.block([[H, C.T], [C, np.zeros((len(d), len(d)))]])
    w = np.linalg.solve(kkt, np.concatenate([-g, d]))[:size]
    z = np.stack([w[at(k) : at(k) + n] for k in range(K + 1)])
    v = np.stack([w[at(k) + n : at(k + 1)] for k in range(K)])
    np.testing.assert_allclose(sol.z, z, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(sol.v, v, rtol=1e-10, atol=1e-10)
