"""`scalarize`: the same values and derivatives, with the operations on known constants gone."""

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.tree_util as jtu
import numpy as np
import pytest

import jaxsens
from jaxsens.models import viv


def _equations(fn, *args):
    """Every equation of fn's jaxpr, those of nested calls included."""

    def walk(jaxpr):
        for eqn in jaxpr.eqns:
            yield eqn
            for sub in jax.extend.core.jaxprs_in_params(eqn.params):
                yield from walk(sub)

    return list(walk(jax.make_jaxpr(fn)(*args).jaxpr))


def _primitives(fn, *args):
    """Every primitive of fn's jaxpr, nested calls included, with multiplicity."""
    return [eqn.primitive.name for eqn in _equations(fn, *args)]


def _scalar_multiplications(fn, *args):
    """How many scalar multiplications fn's jaxpr does (each `mul` counts its output's size,
    each `dot_general` its products), nested calls included."""
    count = 0
    for eqn in _equations(fn, *args):
        if eqn.primitive.name == "mul":
            count += int(np.prod(eqn.outvars[0].aval.shape))
        if eqn.primitive.name == "dot_general":
            (lc, _), _ = eqn.params["dimension_numbers"]
            contracted = np.prod([eqn.invars[0].aval.shape[d] for d in lc])
            count += int(np.prod(eqn.outvars[0].aval.shape) * contracted)
    return count


def test_identity_and_zero_blocks_fold_away():
    # (I x, 0 x + y): every product is by a known 0 or 1, so none is left
    fn = lambda x, y: (jnp.eye(3) @ x, jnp.zeros((3, 3)) @ x + y)
    x, y = jnp.array([1.0, -2.0, 0.5]), jnp.array([0.3, 0.2, 0.1])
    names = _primitives(jaxsens.scalarize(fn), x, y)
    assert not {"mul", "add", "dot_general"} & set(names), names
    for a, b in zip(jaxsens.scalarize(fn)(x, y), fn(x, y)):
        assert jnp.array_equal(a, b)
    # inside a jit or a checkpoint too, which are evaluated in place
    for wrap in (jax.jit, jax.checkpoint):
        inner = wrap(lambda y: y * 0.0 + y * 1.0)
        assert not {"mul", "add"} & set(_primitives(jaxsens.scalarize(inner), y)), wrap


def test_repeated_operations_are_traced_once():
    fn = lambda x: jnp.sin(x[0]) * x[1] + jnp.sin(x[0]) * x[1]
    names = _primitives(jaxsens.scalarize(fn), jnp.array([0.3, 2.0]))
    assert names.count("sin") == 1 and names.count("mul") == 1, names


def test_each_function_is_scalarized_once_per_argument_types():
    calls = []

    def f(x, y):
        calls.append(None)
        return jnp.sin(x) * y

    g = jaxsens.scalarize(f)
    x, y = jnp.arange(3.0), jnp.float64(2.0)
    g(x, y), jax.jit(g)(x, y)
    tangent = jax.jvp(lambda x: g(x, y), (x,), (x,))[1]
    assert len(calls) == 1  # plain, jitted and differentiated: the same argument types
    np.testing.assert_allclose(tangent, jnp.cos(x) * x * y)
    np.testing.assert_allclose(jax.vmap(g, (0, None))(x, y), jnp.sin(x) * y)
    assert len(calls) == 2  # vmapped, f sees scalars: scalarized again
    # one function that closes over a traced value is scalarized in each trace, with its value
    box = {}
    h = jaxsens.scalarize(lambda x: box["c"] * x)

    def scale(c):
        box["c"] = c
        return h(x)

    for c in (3.0, 5.0):  # two traces (two jits) of the same h
        np.testing.assert_allclose(jax.jit(lambda c: scale(c))(c), c * x)
    # a pytree callable is a new object after each unflattening (every jit boundary): the same fn
    partial = jtu.Partial(f)
    copy = jax.tree.map(lambda leaf: leaf, partial)
    assert copy is not partial and copy != partial
    jaxsens.scalarize(partial)(x, y), jaxsens.scalarize(copy)(x, y)
    assert len(calls) == 3


def test_effects_without_outputs_run_whole():
    def f(x):
        jax.debug.print("x = {x}", x=x)
        return 2 * x

    np.testing.assert_allclose(jax.jit(jaxsens.scalarize(f))(jnp.arange(3.0)), 2 * jnp.arange(3.0))


def test_vehicle_values_and_jacobian_match_with_far_fewer_multiplications():
    params = viv.Params(mu=0.55)
    x = jnp.array([0.3, -0.2, 0.9, 0.04, 0.6, 0.1, -0.4, 0.2])
    u = jnp.array([1.5, 0.2, -0.3])
    f = lambda x, u: viv.dynamics(0.0, x, u, params)
    jac = jax.jacfwd(f, argnums=(0, 1))
    assert jnp.max(jnp.abs(jax.jit(jaxsens.scalarize(f))(x, u) - f(x, u))) < 1e-13
    for a, b in zip(jax.jit(jaxsens.scalarize(jac))(x, u), jac(x, u)):
        assert jnp.max(jnp.abs(a - b)) < 1e-12
    # the one-hot tangents of jacfwd multiply for nothing: scalarized, most products are gone
    before, after = _scalar_multiplications(jac, x, u), _scalar_multiplications(jaxsens.scalarize(jac), x, u)
    assert after < before / 2, (before, after)


def test_derivatives_batches_and_pytrees_go_through():
    def fn(x, *, params):
        return params.mu * jnp.sin(x) ** 2 + params.a * x[::-1] + jnp.outer(x, x) @ x

    params, x = viv.Params(mu=0.9), jnp.array([0.2, -1.0, 0.7])
    loss = lambda x, fn: jnp.sum(fn(x, params=params) ** 2)
    g, g_ref = jax.grad(loss)(x, jaxsens.scalarize(fn)), jax.grad(loss)(x, fn)
    assert jnp.max(jnp.abs(g - g_ref)) < 1e-14
    xs = jnp.stack([x, 2 * x])
    batched = jax.jit(jax.vmap(lambda x: jaxsens.scalarize(fn)(x, params=params)))(xs)
    assert jnp.max(jnp.abs(batched - jax.vmap(lambda x: fn(x, params=params))(xs))) < 1e-14
    # equal scalarizations, so that a jit compiled with one serves the other
    assert jaxsens.scalarize(fn) == jaxsens.scalarize(fn)


def test_loops_and_solves_run_whole_with_the_same_values():
    def fn(A, b):
        y = jax.lax.fori_loop(0, 3, lambda i, y: 0.5 * y + b, b)
        return jnp.linalg.solve(A @ A.T + jnp.eye(3), y)

    A = jnp.array([[1.0, 0.2, 0.0], [0.3, 2.0, -0.1], [0.0, 0.5, 1.5]])
    b = jnp.array([1.0, -1.0, 0.5])
    assert jnp.max(jnp.abs(jax.jit(jaxsens.scalarize(fn))(A, b) - fn(A, b))) < 1e-14
    assert {"scan", "while"} & set(_primitives(jaxsens.scalarize(fn), A, b))


def test_custom_derivative_rules_are_inlined_and_derivatives_stay_right():
    @jax.custom_jvp
    def cube(x):
        return x**3

    cube.defjvp(lambda primals, tangents: (cube(primals[0]), 3 * primals[0] ** 2 * tangents[0]))
    x = jnp.array(1.7)
    assert "custom_jvp_call" not in _primitives(jaxsens.scalarize(cube), x)
    assert abs(jax.grad(jaxsens.scalarize(cube))(x) - 3 * x**2) < 1e-14


def test_mixed_dtypes_empty_arrays_and_custom_vjp_calls_run_whole():
    a = jnp.arange(4, dtype=jnp.int8).reshape(2, 2) * 40
    product = lambda a: jax.lax.dot(a, a, preferred_element_type=jnp.int32)
    assert jnp.array_equal(jaxsens.scalarize(product)(a), product(a))
    assert jaxsens.scalarize(lambda x: x[:0] * 2)(jnp.ones(3)).shape == (0,)

    @jax.custom_vjp
    def halve(x):  # a while loop: reverse mode only through the rule
        return jax.lax.while_loop(lambda c: c[0] < 1, lambda c: (c[0] + 1, c[1] / 2), (0, x))[1]

    halve.defvjp(lambda x: (halve(x), None), lambda _, g: (g / 2,))
    assert jax.grad(jaxsens.scalarize(halve))(jnp.array(3.0)) == 0.5


def test_boolean_products_and_closed_over_prng_keys():
    b = jnp.array([[True, False], [True, True]])
    assert jnp.array_equal(jaxsens.scalarize(lambda a: a @ a)(b), b @ b)
    key = jax.random.key(1)  # a new-style key: an array numpy cannot hold
    noisy = lambda x: x * jax.random.uniform(key, (3,))
    np.testing.assert_array_equal(jaxsens.scalarize(noisy)(jnp.ones(3)), noisy(jnp.ones(3)))


def test_numbers_that_compare_equal_make_different_programs():
    """2 == 2.0 and 0.0 == -0.0, but a function holding one traces to another program than
    one holding the other: the cache keeps them apart."""

    class Scale(eqx.Module):
        k: float

        def __call__(self, x):
            return x / self.k

    x = jnp.array([1, -2])
    for a, b in ((2, 2.0), (0.0, -0.0)):
        for k in (a, b):
            got, want = jaxsens.scalarize(Scale(k))(x), Scale(k)(x)
            assert got.dtype == want.dtype
            np.testing.assert_array_equal(got, want)


def test_python_scalars_give_weakly_typed_results_as_unscalarized():
    """A result made of Python scalars only is weakly typed, as JAX makes it, so it promotes to
    the dtype of what it meets (float32 here) instead of forcing float64."""
    fn = lambda a, b: (jnp.sin(a) * b + 1.0, jnp.stack([a, 2.0 * a]))
    g = jaxsens.scalarize(fn)
    x32 = jnp.ones(3, jnp.float32)
    for call in (g, jax.jit(g)):
        out, ref = call(1.5, 2.0), fn(1.5, 2.0)
        assert [o.weak_type for o in out] == [r.weak_type for r in ref] == [True, True]
        assert (x32 + out[0]).dtype == jnp.float32
        np.testing.assert_array_equal(out[1], ref[1])
    assert not g(jnp.float64(1.5), 2.0)[0].weak_type  # an array argument: strongly typed, as JAX


def test_large_arrays_are_refused_with_the_fix():
    with pytest.raises(ValueError, match="max_size"):
        jaxsens.scalarize(lambda x: 2 * x)(jnp.ones(2000))
    assert jaxsens.scalarize(lambda x: 2 * x, max_size=2000)(jnp.ones(2000)).shape == (2000,)


def test_scalarized_rollouts_match_the_plain_ones():
    # open loop from the path's start with a steady thrust, steering and mass motion
    problem = viv.problem(n_intervals=140)
    us = jnp.tile(jnp.array([0.3, 0.1, 0.01]), (141, 1))
    trajectory = jaxsens.Trajectory(problem.ts, jnp.tile(problem.x0, (141, 1)), us)
    sweep = lambda dynamics: jax.jit(
        jax.vmap(
            lambda mu: jaxsens.rollout(dynamics, trajectory, None, eqx.tree_at(lambda p: p.mu, problem.params, mu)).xs
        )
    )(jnp.array([0.4, 1.2]))
    plain = sweep(viv.dynamics)
    assert jnp.all(jnp.isfinite(plain)) and jnp.max(jnp.abs(plain[0] - plain[1])) > 0.1
    assert jnp.max(jnp.abs(sweep(jaxsens.scalarize(viv.dynamics)) - plain)) < 1e-12


def test_polynomial_sine_and_cosine_within_2_ulp_of_numpy():
    from jaxsens._trig import LIMIT, sincos

    rng = np.random.default_rng(0)
    x = np.concatenate(
        [rng.uniform(-s, s, 200_000) for s in (1.0, 10.0, 1e3, LIMIT)]
        + [np.pi / 4 * np.arange(-9, 10, 2), [0.0, -0.0, 1e-300, -3e-9]]
    )
    sin, cos = (np.asarray(a) for a in jax.jit(sincos)(x))
    for ours, exact in ((sin, np.sin(x)), (cos, np.cos(x))):
        ulps = np.abs(ours - exact) / np.spacing(np.abs(exact))
        assert np.all(ulps <= 2), np.max(ulps)
    assert sin[-2] == 1e-300 and np.signbit(sin[-3])  # sin(-0) = -0
    # near the zeros (x = k pi/2 in float64, where sin or cos is 1e-19 to 1e-10), absolutely
    x = np.pi / 2 * np.concatenate([np.arange(-40, 41), [1001, 99999, 2**19 - 1]])
    for ours, exact in zip(jax.jit(sincos)(x), (np.sin(x), np.cos(x))):
        assert np.all(np.abs(np.asarray(ours) - exact) <= 1e-30 * (1 + np.abs(x)))
    # beyond the reduction's range, and at inf and nan, the result is nan
    assert np.all(np.isnan(np.asarray(sincos(jnp.array([1.01 * LIMIT, -2 * LIMIT, np.inf, np.nan])))))
    # the derivatives are the pair itself: d sin = cos dx, d cos = -sin dx, to any order (so
    # beyond the range they are nan too, where the polynomials' own would be 0)
    x0 = jnp.array(2.3)
    np.testing.assert_allclose(jax.grad(lambda x: sincos(x)[0])(x0), np.cos(2.3), rtol=1e-15)
    np.testing.assert_allclose(jax.grad(jax.grad(lambda x: sincos(x)[1]))(x0), -np.cos(2.3), rtol=1e-15)
    assert jnp.isnan(jax.grad(lambda x: sincos(x)[0])(jnp.array(2 * LIMIT)))
    with pytest.raises(TypeError, match="float64"):
        sincos(jnp.float32(1.0))


def test_polynomial_trig_leaves_no_scalar_sine_and_keeps_values_and_derivatives():
    params = viv.Params(mu=0.55)
    x = jnp.array([0.3, -0.2, 0.9, 0.04, 0.6, 0.1, -0.4, 0.2])
    u = jnp.array([1.5, 0.2, -0.3])
    f = lambda x, u: viv.dynamics(0.0, x, u, params)
    # `plain`, the default scalarization, is tested against f above
    fast, plain = jaxsens.scalarize(f, trig="polynomial"), jaxsens.scalarize(f)
    assert {"sin", "cos"} <= set(_primitives(plain, x, u))
    assert not {"sin", "cos"} & set(_primitives(fast, x, u))
    assert jnp.max(jnp.abs(jax.jit(fast)(x, u) - plain(x, u))) < 1e-13
    jac = lambda g: jax.jit(jax.jacfwd(g, argnums=(0, 1)))(x, u)
    for a, b in zip(jac(fast), jac(plain)):
        assert jnp.max(jnp.abs(a - b)) < 1e-12
    hessian = lambda g: jax.jit(jax.hessian(lambda x: g(x, u)[6]))(x)
    assert jnp.max(jnp.abs(hessian(fast) - hessian(plain))) < 1e-11
    batch = x + jnp.linspace(-1, 1, 5)[:, None]
    batched = lambda g: jax.jit(jax.vmap(g, in_axes=(0, None)))(batch, u)
    assert jnp.max(jnp.abs(batched(fast) - batched(plain))) < 1e-13
    # the rule survives the replay (beyond the range the derivative is cos's nan, not 0), and
    # constants are folded by the same sine
    assert jnp.isnan(jax.grad(jaxsens.scalarize(jnp.sin, trig="polynomial"))(jnp.array(1e7)))
    beyond = jaxsens.scalarize(lambda x: jnp.sin(x) + jnp.sin(jnp.asarray(1e7)), trig="polynomial")
    assert jnp.isnan(beyond(jnp.array(0.0)))
    # float32 keeps JAX's sin and cos; a bad `trig` is refused by name
    x32 = x.astype(jnp.float32)
    assert "sin" in _primitives(jaxsens.scalarize(lambda x: jnp.sin(x), trig="polynomial"), x32)
    with pytest.raises(ValueError, match="trig"):
        jaxsens.scalarize(f, trig="fast")
