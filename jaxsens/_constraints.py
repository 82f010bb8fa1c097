"""Path constraints c(t, x, u, params) <= 0, imposed at every grid point.

A constraint is an `AbstractConstraint`: its `values(t, x, u, params)` is a vector c, and the
constraint holds where every entry of c is <= 0. `Bounds` are box limits on the controls and
the states, `Inequality` any function. `Problem(..., constraints=[...])` takes them, and
`pronto` then solves by PRONTO's barrier method (`Barrier`); `violation` measures a trajectory
against the constraints themselves, not against their barrier.
"""

import abc
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._misc import as_pytree_callable, is_concrete
from ._trajectory import Trajectory


class AbstractConstraint(eqx.Module):
    """A path constraint c(t, x, u, params) <= 0 (every entry), imposed at every grid point."""

    @abc.abstractmethod
    def values(self, t, x, u, params) -> Float[Array, " c"]:
        """c(t, x, u, params), a vector; the constraint holds where every entry is <= 0."""

    def state_values(self, t, x, params) -> Float[Array, " c"] | None:
        """The entries of c that depend on the state alone (imposed at the final state too, where
        no control acts), or None."""
        return None

    def check(self, n: int, m: int):
        """Raise `ValueError` unless the constraint applies to n states and m controls."""


def _limit(name: str, value, size_name: str):
    """A bound as (a float vector, its numpy values where they are known without tracing: a
    bound built inside jit from Python numbers is such a constant) or (None, None); `ValueError`
    for NaN or a non-vector."""
    if value is None:
        return None, None
    known = np.asarray(value, dtype=float) if is_concrete(value) else None
    value = jnp.asarray(value)
    value = value.astype(jnp.result_type(float)) if not jnp.issubdtype(value.dtype, jnp.floating) else value
    if value.ndim != 1:
        raise ValueError(f"`{name}` must be a vector of the {size_name} size (or None), got shape {value.shape}.")
    if known is not None and np.isnan(known).any():
        i = int(np.flatnonzero(np.isnan(known))[0])
        raise ValueError(f"`{name}[{i}]` is NaN: give a number, or +-inf (or None) for an unbounded entry.")
    return value, known


def _finite(value, known) -> tuple[int, ...]:
    """The indices of the finite entries of a bound (all, where it is traced)."""
    if value is None:
        return ()
    if known is None:
        return tuple(range(value.shape[0]))
    return tuple(int(i) for i in np.flatnonzero(np.isfinite(known)))


class Bounds(AbstractConstraint):
    """Box constraints u_min <= u <= u_max and x_min <= x <= x_max, entry by entry.

    **Arguments:** `u_min`, `u_max` (vectors of the control size), `x_min`, `x_max` (of the state
    size), each None for no bound, with +-inf for an unbounded entry.

    Which entries are bounded is read when the bounds are built (outside jit); a bound can then
    be replaced by a traced value of the same finite entries, as
    `equinox.tree_at(lambda b: b.u_max, bounds, u_max)`, to differentiate a solve by it.

    **Raises:** `ValueError` if a bound is not a vector, holds NaN, or a lower bound exceeds its
    upper bound (naming the entry); `pronto` raises if the sizes do not match the problem's
    states and controls, and `Problem` if `x0` is outside the state bounds.
    """

    u_min: Float[Array, " m"] | None
    u_max: Float[Array, " m"] | None
    x_min: Float[Array, " n"] | None
    x_max: Float[Array, " n"] | None
    finite: tuple[tuple[int, ...], ...] = eqx.field(static=True)

    def __init__(self, u_min=None, u_max=None, x_min=None, x_max=None):
        limits = {
            "u_min": _limit("u_min", u_min, "control"),
            "u_max": _limit("u_max", u_max, "control"),
            "x_min": _limit("x_min", x_min, "state"),
            "x_max": _limit("x_max", x_max, "state"),
        }
        self.u_min, self.u_max, self.x_min, self.x_max = (limits[k][0] for k in ("u_min", "u_max", "x_min", "x_max"))
        for lo, hi, what in (("u_min", "u_max", "control"), ("x_min", "x_max", "state")):
            (a, a_known), (b, b_known) = limits[lo], limits[hi]
            if a is None or b is None:
                continue
            if a.shape != b.shape:
                raise ValueError(f"`{lo}` and `{hi}` must have the same ({what}) size, got {a.shape} and {b.shape}.")
            if a_known is not None and b_known is not None and (a_known > b_known).any():
                i = int(np.flatnonzero(a_known > b_known)[0])
                raise ValueError(
                    f"`{lo}[{i}]` = {a_known[i]} exceeds `{hi}[{i}]` = {b_known[i]}: no {what} satisfies "
                    f"both; swap them or widen the interval."
                )
        self.finite = tuple(_finite(*limits[k]) for k in ("u_min", "u_max", "x_min", "x_max"))

    def _parts(self, x, u):
        iu_min, iu_max, ix_min, ix_max = (jnp.asarray(i, dtype=int) for i in self.finite)
        parts = []
        if u is not None:
            if self.u_min is not None:
                parts.append(self.u_min[iu_min] - u[iu_min])
            if self.u_max is not None:
                parts.append(u[iu_max] - self.u_max[iu_max])
        if self.x_min is not None:
            parts.append(self.x_min[ix_min] - x[ix_min])
        if self.x_max is not None:
            parts.append(x[ix_max] - self.x_max[ix_max])
        return jnp.concatenate([jnp.ravel(p) for p in parts]) if parts else jnp.zeros((0,), x.dtype)

    def values(self, t, x, u, params):
        return self._parts(x, u)

    def state_values(self, t, x, params):
        return self._parts(x, None) if self.x_min is not None or self.x_max is not None else None

    def check(self, n: int, m: int):
        for name, size, what in (("u_min", m, "controls"), ("u_max", m, "controls")) + (
            ("x_min", n, "states"),
            ("x_max", n, "states"),
        ):
            value = getattr(self, name)
            if value is not None and value.shape[0] != size:
                raise ValueError(
                    f"`Bounds.{name}` has {value.shape[0]} entries but the problem has {size} {what}: "
                    f"give one per {what[:-1]} (+-inf where unbounded)."
                )

    def check_initial_state(self, x0):
        """Raise `ValueError` where the (concrete) x0 is outside the state bounds."""
        for name, outside in (("x_min", lambda b: x0 < b), ("x_max", lambda b: x0 > b)):
            bound = getattr(self, name)
            if bound is None or bound.shape != x0.shape or not is_concrete(bound, x0):
                continue
            bad = np.flatnonzero(np.asarray(outside(bound)))
            if bad.size:
                i = int(bad[0])
                raise ValueError(
                    f"the initial state itself is infeasible: `x0[{i}]` = {float(x0[i])} is outside "
                    f"`Bounds.{name}[{i}]` = {float(bound[i])}; no trajectory from x0 satisfies the "
                    f"state bounds: move x0 or the bound."
                )


class Inequality(AbstractConstraint):
    """A constraint of your own, `fn(t, x, u, params) <= 0` (every entry of the 1-D array it
    returns), imposed at every grid point with that point's control (the final point with the
    last interval's). For a discrete problem, t is ts[k], as for the stage cost: the step index k
    with `DiscreteProblem`'s default times.

    **Raises** (from `pronto`, at a concrete guess): `ValueError` if `fn` returns something other
    than a 1-D array, or a non-finite value at the guess.
    """

    fn: Callable

    def __init__(self, fn):
        if not callable(fn):
            raise TypeError(f"`Inequality` takes a function fn(t, x, u, params) -> c, got {type(fn).__name__}.")
        self.fn = as_pytree_callable(fn)

    def values(self, t, x, u, params):
        return self.fn(t, x, u, params)


class OnNominalStates(AbstractConstraint):
    """`constraint` of a system applied to the first `n` states of an augmented one (the
    nominal part of (x, dx/dp)), optionally tightened by how far the first-order moved state
    x + S dp can go over the parameter range |dp_i| <= `spread_i`:

        c(t, x, u) + |c_x(t, x, u) S| spread <= 0,

    so that the trajectory moved by any dp in that box stays feasible to first order."""

    constraint: AbstractConstraint
    n: int = eqx.field(static=True)
    spread: Float[Array, " q"] | None = None

    def _tightened(self, c_of, xbar):
        x = xbar[: self.n]
        c = c_of(x)
        if self.spread is None:
            return c
        S = xbar[self.n :].reshape(self.n, -1)
        c_x = jax.jacfwd(c_of)(x)
        return c + jnp.abs(c_x @ S) @ self.spread

    def values(self, t, x, u, params):
        return self._tightened(lambda x: self.constraint.values(t, x, u, params), x)

    def state_values(self, t, x, params):
        if self.constraint.state_values(t, x[: self.n], params) is None:
            return None
        return self._tightened(lambda x: self.constraint.state_values(t, x, params), x)

    def check(self, n: int, m: int):
        self.constraint.check(self.n, m)


def values_along(constraints, trajectory: Trajectory, params) -> Float[Array, " N c"]:
    """Every constraint's c at every grid point (t_k, x_k, u_k), stacked: shape (N, total)
    (the final point takes the last interval's control, `Trajectory`'s convention)."""
    us = trajectory.us.at[-1].set(trajectory.us[-2]) if trajectory.ts.shape[0] > 1 else trajectory.us

    def at(t, x, u):
        parts = [jnp.ravel(c.values(t, x, u, params)) for c in constraints]
        return jnp.concatenate(parts) if parts else jnp.zeros((0,), x.dtype)

    return jax.vmap(at)(trajectory.ts, trajectory.xs, us)


def violation(constraints, trajectory: Trajectory, params) -> Float[Array, ""]:
    """The largest c of `constraints` over the grid points of `trajectory`, 0.0 where every
    constraint holds (`Solution.max_violation`)."""
    c = values_along(constraints, trajectory, params)
    return jnp.max(c, initial=0.0).astype(trajectory.xs.dtype)


def check_constraints(constraints, n: int, m: int, guess: Trajectory, params):
    """Raise `ValueError` unless every constraint fits n states and m controls and returns a
    vector."""
    for c in constraints:
        c.check(n, m)
        out = jax.eval_shape(c.values, guess.ts[0], guess.xs[0], guess.us[0], params)
        if not isinstance(out, jax.ShapeDtypeStruct) or out.ndim != 1:
            got = jax.tree.map(lambda a: a.shape, out)
            raise ValueError(
                f"a constraint's `fn(t, x, u, params)` must return a 1-D array c (c <= 0 where it holds), "
                f"got {got}: return `jnp.atleast_1d(...)` or `jnp.stack([...])`."
            )


def check_finite_at(constraints, guess: Trajectory, params):
    """Raise `ValueError` where, everything concrete, a constraint is not finite along `guess`."""
    if not constraints or not is_concrete(*eqx.filter((constraints, guess, params), eqx.is_array_like)):
        return
    try:
        c = np.asarray(values_along(constraints, guess, params))
    except Exception:  # a call that fails is reported, with its shapes, by the solve's own checks
        return
    if not np.isfinite(c).all():
        k = int(np.flatnonzero(~np.isfinite(c).all(axis=1))[0])
        raise ValueError(
            f"the constraints are not finite at the guess's grid point {k} (t = {float(guess.ts[k])}): "
            f"c = {c[k]}; every c(t, x, u, params) must be finite along the guess."
        )
