"""Sensitivity augmentation: against finite differences and the paper's blocks (10)-(13)."""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.flatten_util import ravel_pytree
from systems import UNICYCLE_PARAMS, pendulum, unicycle

import jaxsens as js

TS = jnp.linspace(0.0, 3.0, 151)


def _open_loop(dynamics, x0, us, params):
    traj = js.Trajectory(TS, jnp.broadcast_to(x0, (TS.shape[0], x0.shape[0])), us)
    return js.rollout(dynamics, traj, None, params, substeps=2).xs


def _fd_sensitivity(dynamics, x0, us, params, wrt, eps=1e-6):
    """Central differences of plain rollouts in each chosen parameter: S[t, i, j]."""
    where = lambda p: tuple(jax.tree.leaves(wrt(p)))  # a dict too, for `eqx.tree_at`
    flat, unravel = ravel_pytree(where(params))
    cols = []
    for j in range(flat.shape[0]):
        e = jnp.zeros_like(flat).at[j].set(eps)
        plus = eqx.tree_at(where, params, unravel(flat + e))
        minus = eqx.tree_at(where, params, unravel(flat - e))
        cols.append((_open_loop(dynamics, x0, us, plus) - _open_loop(dynamics, x0, us, minus)) / (2 * eps))
    return jnp.stack(cols, axis=-1)


CASES = {
    "pendulum, all parameters (dict)": (
        pendulum,
        jnp.array([0.3, 0.0]),
        {"g": jnp.array(9.81), "c": jnp.array(0.1)},
        None,
        1,
    ),
    "unicycle, a nested pytree part": (
        unicycle,
        jnp.array([0.0, 0.0, 0.1, 1.0]),
        jax.tree.map(jnp.asarray, UNICYCLE_PARAMS),
        lambda p: p["drag"],
        2,
    ),
    "unicycle, a dict of leaves (in its keys' order)": (
        unicycle,
        jnp.array([0.0, 0.0, 0.1, 1.0]),
        jax.tree.map(jnp.asarray, UNICYCLE_PARAMS),
        lambda p: {"z": p["k"], "a": p["drag"]["quad"]},
        2,
    ),
    "unicycle, one scalar": (
        unicycle,
        jnp.array([0.0, 0.0, 0.1, 1.0]),
        jax.tree.map(jnp.asarray, UNICYCLE_PARAMS),
        lambda p: p["k"],
        2,
    ),
}


@pytest.mark.parametrize("case", CASES)
def test_sensitivity_matches_finite_differences(case):
    dynamics, x0, params, wrt, m = CASES[case]
    us = jnp.stack([jnp.sin(TS + j) for j in range(m)], axis=-1)
    where = (lambda p: p) if wrt is None else wrt
    k = ravel_pytree(where(params))[0].shape[0]
    n = x0.shape[0]
    fbar = js.augment_sensitivity(dynamics, wrt=wrt)
    xbar = _open_loop(fbar, jnp.concatenate([x0, jnp.zeros(n * k)]), us, params)
    S = xbar[:, n:].reshape(-1, n, k)
    np.testing.assert_allclose(xbar[:, :n], _open_loop(dynamics, x0, us, params), rtol=1e-12)
    S_fd = _fd_sensitivity(dynamics, x0, us, params, where)
    scale = np.max(np.abs(S_fd))
    assert scale > 1e-2
    np.testing.assert_allclose(S, S_fd, atol=1e-6 * scale)


def test_augmented_jacobian_equals_paper_blocks():
    """jacfwd of fbar = [[f_x, 0], [f_xx S + f_xp, I (x) f_x]], [[f_u], [f_xu S + f_pu]]."""
    params = jax.tree.map(jnp.asarray, UNICYCLE_PARAMS)
    wrt = lambda p: p["drag"]
    n, k = 4, 2
    key = jax.random.PRNGKey(0)
    x = jax.random.normal(key, (n,))
    S = jax.random.normal(jax.random.PRNGKey(1), (n, k))
    u = jnp.array([0.4, -0.3])
    fbar = js.augment_sensitivity(unicycle, wrt=wrt)
    Abar, Bbar = jax.jacfwd(fbar, argnums=(1, 2))(0.0, jnp.concatenate([x, S.reshape(-1)]), u, params)

    def f(x, u, drag):
        return unicycle(0.0, x, u, {**params, "drag": {"lin": drag[0], "quad": drag[1]}})

    d = jnp.array([params["drag"]["lin"], params["drag"]["quad"]])
    f_x = jax.jacfwd(f, 0)(x, u, d)
    f_u = jax.jacfwd(f, 1)(x, u, d)
    f_xx = jax.jacfwd(jax.jacfwd(f, 0), 0)(x, u, d)  # [i, a, b] = d2 f_i / dx_a dx_b
    f_xp = jax.jacfwd(jax.jacfwd(f, 0), 2)(x, u, d)  # [i, a, j]
    f_xu = jax.jacfwd(jax.jacfwd(f, 0), 1)(x, u, d)  # [i, a, c]
    f_pu = jax.jacfwd(jax.jacfwd(f, 2), 1)(x, u, d)  # [i, j, c]
    # Row block of vec(S)' = (f_x S + f_p) in row-major vec: index (i, j) -> i * k + j.
    dS_dx = jnp.einsum("iab,aj->ijb", f_xx, S) + jnp.transpose(f_xp, (0, 2, 1))
    dS_dS = jnp.einsum("ia,jl->ijal", f_x, jnp.eye(k))
    dS_du = jnp.einsum("iac,aj->ijc", f_xu, S) + f_pu
    A_paper = jnp.block([[f_x, jnp.zeros((n, n * k))], [dS_dx.reshape(n * k, n), dS_dS.reshape(n * k, n * k)]])
    B_paper = jnp.concatenate([f_u, dS_du.reshape(n * k, 2)])
    np.testing.assert_allclose(Abar, A_paper, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(Bbar, B_paper, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("scalarized", [False, True])
def test_augmented_linearization_equals_the_full_jacobian(scalarized):
    """`linearize` of a sensitivity-augmented problem takes the s-columns of Abar as A (x) I_k
    and dc/ds from a quadrature along x only: the same as `jax.jacfwd` along every direction
    (two parameters, so the Kronecker order matters; two steps per interval; a full W_S), and
    the same derivatives (the quadrature's stop_gradient must not stop them)."""
    from jaxsens._linearize import jacobian_linearization, linearize

    ts = TS[::5]  # 31 points

    params = jax.tree.map(jnp.asarray, UNICYCLE_PARAMS)
    cost = js.QuadraticCost(
        np.diag([1.0, 2.0, 0.5, 0.1]),
        np.diag([0.1, 0.2]),
        np.eye(4),
        x_ref=lambda t: jnp.array([t, jnp.sin(t), 0.0, 1.0]),
    )
    nominal = js.Problem(unicycle, cost, jnp.array([0.0, 0.0, 0.1, 1.0]), ts, params, substeps=2)
    G = jax.random.normal(jax.random.PRNGKey(2), (8, 8))
    problem = js.with_sensitivity(nominal, G @ G.T / 8, terminal_weight=0.5, wrt=lambda p: p["drag"])
    if scalarized:
        problem = eqx.tree_at(lambda p: p.dynamics, problem, js.scalarize(problem.dynamics))
    trajectory = problem.simulate(jnp.stack([jnp.sin(ts), 0.5 * jnp.cos(2 * ts)], axis=-1))
    assert np.max(np.abs(trajectory.xs[:, 4:])) > 0.1  # a sensitivity that is not small
    # compiled, as `pronto` runs them (op by op the test took 1.9x longer)
    jit = lambda fn: jax.jit(fn, compiler_options=js.compiler_options())
    lin, full = (jit(lambda: fn(problem, trajectory))() for fn in (linearize, jacobian_linearization))
    for name in ("A", "B", "q", "r", "p"):
        got, want = getattr(lin, name), getattr(full, name)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * float(jnp.max(jnp.abs(want))), err_msg=name)

    if scalarized:  # the derivatives below follow the same rule; scalarized, they only take longer to build
        return

    def scalar(fn, xs, drag):  # of every entry of the linearization
        p = eqx.tree_at(lambda p: p.params["drag"], problem, drag)
        lin = fn(p, js.Trajectory(ts, xs, trajectory.us))
        return sum(jnp.sum(jnp.sin(getattr(lin, name))) for name in ("A", "B", "q", "r", "p"))

    # reverse mode transposes the rule, so this checks forward mode's tangents too
    args = (trajectory.xs, problem.params["drag"])
    got, want = (
        jit(jax.grad(lambda *a: scalar(fn, *a), argnums=(0, 1)))(*args) for fn in (linearize, jacobian_linearization)
    )
    for g, w in zip(jax.tree.leaves(got), jax.tree.leaves(want)):
        np.testing.assert_allclose(g, w, rtol=0, atol=1e-10 * float(jnp.max(jnp.abs(w))))


def test_with_sensitivity_pads_state_and_cost():
    from systems import pendulum_problem

    nominal = pendulum_problem(N=51)
    aug = js.with_sensitivity(nominal, weight=2.0, wrt=lambda p: p["c"])
    assert aug.x0.shape == (4,) and np.all(aug.x0[2:] == 0)
    xbar = jnp.array([0.1, 0.2, 0.3, -0.4])
    u = jnp.array([0.5])
    extra = 0.5 * 2.0 * (0.3**2 + 0.4**2)
    np.testing.assert_allclose(aug.cost.running(0.5, xbar, u), nominal.cost.running(0.5, xbar[:2], u) + extra)
    np.testing.assert_allclose(aug.cost.terminal(xbar), nominal.cost.terminal(xbar[:2]))
    with pytest.raises(ValueError, match="weight"):
        js.with_sensitivity(nominal, weight=jnp.eye(3))
    us = jnp.linspace(0.0, 1.0, 51)[:, None]
    part = js.nominal(aug, aug.simulate(us))
    np.testing.assert_array_equal(part.xs, nominal.simulate(us).xs)  # S does not feed back into x
    with pytest.raises(TypeError, match="sensitivity-augmented"):
        js.nominal(nominal, nominal.simulate(us))
    # the augmented trajectory passed where the nominal one belongs: the error says what to pass
    with pytest.raises(ValueError, match=r"returned shape \(2,\).*jaxsens\.nominal\(problem, trajectory\)"):
        js.rollout(nominal.dynamics, aug.simulate(us), None, nominal.params)
    diagonal = js.with_sensitivity(nominal, weight=jnp.array([2.0, 3.0]), wrt=lambda p: p["c"])
    np.testing.assert_array_equal(diagonal.cost.weight, np.diag([2.0, 3.0]))


def test_pronto_warns_of_parameters_the_dynamics_do_not_use():
    # (the suite turns this warning into an error, pyproject.toml: no other test's solve
    # differentiates by an unused parameter, the vehicle's friction among them)
    def drag_free(t, x, u, p):  # the pendulum of `systems` without its "c" term
        return jnp.array([x[1], -p["g"] * jnp.sin(x[0]) + u[0]])

    ts = jnp.linspace(0.0, 1.0, 11)
    cost = js.QuadraticCost(np.eye(2), np.eye(1))
    params = {"g": 9.81, "c": 0.1, "lengths": jnp.ones(2)}
    problem = js.Problem(drag_free, cost, jnp.zeros(2), ts, params)
    guess = jnp.zeros((11, 1))
    robust = js.with_sensitivity(problem, 1.0, wrt=lambda p: (p["g"], p["c"]))
    with pytest.warns(
        UserWarning, match=r"do not depend on params\['c'\], which.*`wrt=lambda p: \(p\['g'\],\)`"
    ) as record:
        js.pronto(robust, guess, max_steps=0, throw=False)
    assert record[0].filename == __file__  # the warning names the caller's line, not jaxsens's
    for wrapped in (js.scalarize(drag_free), jax.jit(drag_free)):  # found inside the jit they make
        with pytest.warns(UserWarning, match=r"do not depend on params\['c'\]"):
            robust = js.with_sensitivity(
                eqx.tree_at(lambda p: p.dynamics, problem, wrapped), 1.0, wrt=lambda p: (p["g"], p["c"])
            )
            js.pronto(robust, guess, max_steps=0, throw=False)
    # all of params by default; a constant one (compiled in) is checked too
    with pytest.warns(UserWarning, match=r"params\['c'\], params\['lengths'\], which"):
        js.pronto(js.with_sensitivity(problem.with_constant_params(), 1.0), guess, max_steps=0, throw=False)


def test_a_new_wrt_function_selecting_the_same_parameters_reuses_the_compiled_solve():
    """`with_sensitivity` keeps the leaves `wrt` selects, not the function: the same lambda
    written in a function called twice (a new object each time) compiles one solve."""
    from systems import pendulum_problem

    nominal, traces = pendulum_problem(N=51), []

    def counted(t, x, u, p):
        traces.append(None)
        return pendulum(t, x, u, p)

    counting = eqx.tree_at(lambda p: p.dynamics, nominal, jax.tree_util.Partial(counted))

    def solve(wrt):
        before = len(traces)
        js.pronto(js.with_sensitivity(counting, 1.0, wrt=wrt), jnp.zeros((51, 1)), max_steps=2, throw=False)
        return len(traces) - before

    first = solve(lambda p: (p["c"], p["g"]))
    assert solve(lambda p: (p["c"], p["g"])) < first / 4, first
    assert solve(lambda p: (p["g"], p["c"])) == first  # another order of p: another program
