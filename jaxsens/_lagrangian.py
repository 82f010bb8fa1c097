"""Forced Euler-Lagrange dynamics from a Lagrangian, with kinematic coordinates.

For configuration q = (q_d, q_k) with Lagrangian L(q, q', p) and generalized forces Q on the
dynamic coordinates q_d, the Euler-Lagrange equations d/dt dL/dq' - dL/dq = Q read

    M(q) q'' + C(q, q') q' - dL/dq = Q,    M = d^2 L / dq'^2,   C = d^2 L / dq' dq,

and the kinematic coordinates q_k have commanded accelerations q_k'' = a_k (the last controls).
Their rows for q_d are solved for the dynamic accelerations,

    M_dd q_d'' = Q - [C q' - dL/dq]_d - M_dk a_k,

with an (unrolled) Cholesky factor of the positive definite block M_dd (`spd_solve`, whose
derivative rule re-uses the solve). Every derivative comes from JAX
(the mass matrix is the Hessian of L in q'), so the result is jit-, vmap- and grad-friendly.
With `scalar_coordinates=True` those derivatives are taken with each coordinate a separate
scalar (`_scalar_terms`), which keeps the derivatives of f itself (PRONTO's linearization and
Hessians) small.
"""

import numbers

import jax
import jax.numpy as jnp

from ._linalg import spd_solve
from ._misc import floating


def lagrangian_dynamics(lagrangian, force, *, n_kinematic: int = 0, scalar_coordinates: bool = False):
    """First-order dynamics f(t, x, u, params), x = [q, q'], of a forced Lagrangian system.

    **Arguments:**

    - `lagrangian`: `L(q, qdot, params) -> scalar`.
    - `force`: `Q(t, q, qdot, u, params) -> (n_q - n_kinematic,)`, the generalized forces on
      the dynamic coordinates.
    - `n_kinematic`: how many of the last coordinates are kinematic; their accelerations are
      the last `n_kinematic` controls.
    - `scalar_coordinates`: False (the default): `lagrangian` gets q and q' as arrays. True: as
      tuples of scalars, which it may only index or unpack (`th = q[2]`, `x, y, th, s = q`, no
      array operations such as `q @ q`). Each coordinate is then its own argument of L, so
      the derivatives that make M, dL/dq and C q' leave out the terms of L that a coordinate
      does not appear in. The values still come from the array form (a `jax.custom_jvp`
      whose rule is the scalar form's derivative, at every order), which evaluates faster on
      its own. On the vehicle this makes the dynamics' Jacobian and Hessian, and with them
      PRONTO's iterations, faster (8449 instead of 14,297 floating-point operations per state
      for the Jacobian, 33,281 instead of 52,686 for the Hessian of lambda' f; measured by
      `benchmarks/autodiff_costs.py 1`, `benchmarks/README.md`, 'What the automatic
      differentiation costs'), but the lowered programs larger.

    **Returns:** `f(t, x, u, params) -> x' = [q', q_d'', a_k]`.

    **Raises:** `ValueError` for a bad `n_kinematic`; when `f` is called, `ValueError` for an
    `x` that is not [q, q'] with a dynamic coordinate left, fewer controls than kinematic
    coordinates, a Lagrangian that is not a scalar, or forces of the wrong shape, and
    `TypeError` if `scalar_coordinates=True` and `lagrangian` does array operations on q or q'.
    """
    if not isinstance(n_kinematic, numbers.Integral) or n_kinematic < 0:
        raise ValueError(f"`n_kinematic` must be a non-negative int, got {n_kinematic!r}.")

    def dynamics_from(terms):
        def dynamics(t, x, u, params):
            nq = x.shape[0] // 2 if x.ndim == 1 else 0
            nd = nq - n_kinematic
            if x.ndim != 1 or x.shape[0] % 2 or nd < 1:
                raise ValueError(
                    f"`x` must be [q, q'] for n_q > n_kinematic = {n_kinematic} coordinates, "
                    f"shape (2 n_q,), got {x.shape}."
                )
            if u.ndim != 1 or u.shape[0] < n_kinematic:
                raise ValueError(
                    f"the last {n_kinematic} controls are the kinematic accelerations; `u` has shape {u.shape}."
                )
            q, qdot = x[:nq], x[nq:]
            M, dL_dq, C_qdot = terms(lagrangian, params, x)
            a_k = u[u.shape[0] - n_kinematic :]
            Q = force(t, q, qdot, u, params)
            Q = jnp.reshape(Q, (1,)) if nd == 1 and jnp.shape(Q) == () else Q  # one coordinate: a scalar will do
            if jnp.shape(Q) != (nd,):
                raise ValueError(
                    f"`force(t, q, qdot, u, params)` must return the {nd} generalized forces "
                    f"on the dynamic coordinates, shape ({nd},), got {jnp.shape(Q)}."
                )
            rhs = Q - (C_qdot - dL_dq)[:nd] - M[:nd, nd:] @ a_k
            a_d = spd_solve(M[:nd, :nd], rhs)
            return jnp.concatenate([qdot, a_d, a_k])

        return dynamics

    array_form = dynamics_from(_array_terms)
    if not scalar_coordinates:
        return _with_arrays(array_form)
    scalar_form = dynamics_from(_scalar_terms)

    # Values from the array form, which evaluates faster on its own (the friction sweeps);
    # derivatives of every order from the scalar form.
    @jax.custom_jvp
    def dynamics(t, x, u, params):
        values = array_form(t, x, u, params)  # checks the shapes first
        _scalar_lagrangian(lagrangian, params, x)  # the same TypeError as its derivatives
        return values

    @dynamics.defjvp
    def _dynamics_jvp(primals, tangents):
        return jax.jvp(scalar_form, primals, tangents)

    return _with_arrays(dynamics)


def _with_arrays(dynamics):
    """`dynamics` taking x and u as arrays, integer states as floating point (so lists and
    integer states work too)."""

    def with_arrays(t, x, u, params):
        x = jnp.asarray(x)
        return dynamics(t, x.astype(floating(x.dtype)), jnp.asarray(u), params)

    return with_arrays


def _check_scalar(value):
    """Raise `ValueError` unless the Lagrangian's `value` (from `jax.eval_shape`) is a scalar."""
    shape = getattr(value, "shape", None)
    if shape != ():
        got = f"shape {shape}" if shape is not None else f"a {type(value).__name__}"
        raise ValueError(f"`lagrangian(q, qdot, params)` must return a scalar, the Lagrangian; got {got}.")


def _array_terms(lagrangian, params, x):
    """M, dL/dq and C q' by forward mode on the arrays q, q' (the inputs are few: measured
    1.5x faster than `jax.hessian`)."""
    nq = x.shape[0] // 2
    q, qdot = x[:nq], x[nq:]
    L = lambda q, qdot: lagrangian(q, qdot, params)
    _check_scalar(jax.eval_shape(L, q, qdot))
    momentum = lambda q, qdot: jax.jacfwd(L, argnums=1)(q, qdot)
    M = jax.jacfwd(momentum, argnums=1)(q, qdot)
    dL_dq = jax.jacfwd(L, argnums=0)(q, qdot)
    _, C_qdot = jax.jvp(lambda q: momentum(q, qdot), (q,), (qdot,))
    return M, dL_dq, C_qdot


def _scalar_lagrangian(lagrangian, params, x):
    """L as a function of the 2 n_q scalar coordinates, and their values in x; a TypeError that
    names `scalar_coordinates` if `lagrangian` fails on tuples of scalars."""
    nq = x.shape[0] // 2
    coords = tuple(x[i] for i in range(2 * nq))
    L = lambda *c: lagrangian(c[:nq], c[nq:], params)
    try:
        value = jax.eval_shape(L, *coords)
    except TypeError as error:
        raise TypeError(
            "`lagrangian_dynamics(..., scalar_coordinates=True)` passes q and q' to the Lagrangian as "
            "tuples of scalars, which it may only index or unpack; this one failed on them. Pass "
            "`scalar_coordinates=False` for a Lagrangian that uses array operations."
        ) from error
    _check_scalar(value)
    return L, coords


def _scalar_terms(lagrangian, params, x):
    """M, dL/dq and C q' with every coordinate its own scalar argument of L.

    One reverse pass gives (dL/dq, dL/dq'); column j of M is its forward derivative along q'_j
    alone, and C q' the one along (q' on q). Because the other coordinates are constants of
    each such derivative (JAX's symbolic zeros, which a one-hot tangent vector is not), the
    terms of L that q'_j does not appear in drop out of the program."""
    nq = x.shape[0] // 2
    L, coords = _scalar_lagrangian(lagrangian, params, x)
    grad = jax.grad(L, argnums=tuple(range(2 * nq)))
    momentum = lambda *c: jnp.stack(grad(*c)[nq:])

    def column(j):
        along = lambda s: momentum(*coords[: nq + j], s, *coords[nq + j + 1 :])
        return jax.jvp(along, (coords[nq + j],), (jnp.ones_like(coords[nq + j]),))[1]

    M = jnp.stack([column(j) for j in range(nq)], axis=1)
    dL_dq = jnp.stack(grad(*coords)[:nq])
    _, C_qdot = jax.jvp(lambda *q: momentum(*q, *coords[nq:]), coords[:nq], coords[nq:])
    return M, dL_dq, C_qdot
