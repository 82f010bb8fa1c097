"""Costs: h(xi) = integral_{T0}^{T} l(t, x, u) dt + m(x(T)).

The paper's tracking cost (its equations (6)-(7)) is `QuadraticCost`:

    l(t, x, u) = 1/2 (x - x_d(t))' Q (x - x_d(t)) + 1/2 (u - u_d(t))' R (u - u_d(t)),
    m(x)       = 1/2 (x - x_d(T))' P (x - x_d(T)).

Any object with `running(t, x, u)` and `terminal(x)` methods is a cost; PRONTO differentiates it
with JAX.
"""

import abc
from typing import Any, ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._misc import as_pytree_callable, check_positive_definite, check_positive_semidefinite, check_square, is_concrete
from ._trajectory import Trajectory


class AbstractCost(eqx.Module):
    """A cost h = integral l(t, x, u) dt + m(x(T)). The final time is set by the problem.

    PRONTO's first-order model and its default projection regulator (`pronto(metric="cost")`,
    `Regulator()`) are the cost's curvature, d^2 l / d(x, u)^2 and d^2 m / dx^2, which their
    Riccati recursions need positive semidefinite, and positive definite in u. For a cost that
    does not declare itself `convex` (the default) each is shifted where it is not:
    W - lambda_min(W) I (a non-convex penalty, such as an obstacle's, then still solves with the
    defaults). A subclass whose curvature is semidefinite everywhere (as `QuadraticCost`'s) sets
    the class attribute `convex = True`, which skips that check (an eigenvalue per grid point
    and iteration). A curvature that is singular in u (a control without a cost) is not
    shifted; there pass `Regulator(Q, R)` and `metric="identity"`.
    """

    convex: ClassVar[bool] = False

    @abc.abstractmethod
    def running(self, t, x, u) -> Float[Array, ""]:
        """The running cost l(t, x, u)."""

    @abc.abstractmethod
    def terminal(self, x) -> Float[Array, ""]:
        """The terminal cost m(x(T))."""


class _Constant(eqx.Module):
    """A constant reference: t -> value."""

    value: Array

    def __call__(self, t):
        return self.value


def _reference(ref, name):
    """A reference as a function of t: a callable, a `Trajectory` (its states or controls), a
    constant vector, or None (zero)."""
    if ref is None or isinstance(ref, Trajectory):
        return ref
    if callable(ref):
        return as_pytree_callable(ref)
    try:
        value = jnp.asarray(ref)
    except TypeError:
        value = None
    if value is None:
        raise TypeError(
            f"`{name}` must be a callable of t, a Trajectory or a constant vector, got a {type(ref).__name__}."
        )
    if value.ndim > 1:
        raise TypeError(
            f"`{name}` must be a callable of t, a Trajectory or a constant vector, got an array "
            f"of shape {value.shape}: for a reference sampled on a grid, pass a "
            f"`jaxsens.Trajectory(ts, xs, us)`, whose {'states' if name == 'x_ref' else 'controls'} "
            f"`{name}` then follows."
        )
    return _Constant(value)


def _matrix(name, M):
    """The weight `M` as an array; `TypeError` naming it where it is none (as a dict of
    parameters passed in its place)."""
    try:
        return jnp.asarray(M)
    except TypeError:
        raise TypeError(f"`{name}` must be a matrix (an array), got a {type(M).__name__}.") from None


class QuadraticCost(AbstractCost):
    """The tracking cost of the paper's equations (6)-(7), with an optional cross term and
    linear terms: with dx = x - x_ref(t) and du = u - u_ref(t),

        l = 1/2 dx' Q dx + dx' N du + 1/2 du' R du + q' dx + r' du,
        m = 1/2 (x - x_ref(T))' P (x - x_ref(T)).

    **Arguments:**

    - `Q`: (n, n) state weight, positive semidefinite.
    - `R`: (m, m) control weight, positive definite.
    - `P`: (n, n) terminal weight, positive semidefinite (default: zero).
    - `N`: (n, m) cross weight (default: none); [[Q, N], [N', R]] must be positive semidefinite.
    - `q`: (n,) and `r`: (m,) linear weights (default: none).
    - `x_ref`: the desired state, a jit-traceable callable of t returning (n,) (an array or a
      list of scalars), a `Trajectory` (its interpolated states, held at its first and last
      values outside its grid, as `Trajectory.evaluate` does: one that covers less than the
      problem's horizon is not refused) or a constant vector (n,); default zero. A callable
      may return, and a constant be, a scalar: the same reference for every state.
    - `u_ref`: the desired control, likewise (a `Trajectory` gives its controls); default zero.
      A `Trajectory`'s controls jump at its grid points; on the problem's own grid each
      interval's quadrature takes that interval's control throughout (RK4's last stage is
      taken just below the interval's end, `_integrate`'s module docstring); a callable that
      is smooth within each interval is integrated as accurately as the dynamics.
    - `T`: the final time at which `x_ref` is evaluated in the terminal cost; `Problem` sets it
      to its grid's last time (replacing any other, as of a cost taken from another problem).

    **Raises:** `ValueError` if the weights are not square of matching sizes (N (n, m), q (n,),
    r (m,)), R is not positive definite, Q, P or [[Q, N], [N', R]] not positive semidefinite, or a constant reference neither a
    scalar nor of the size of its weight (a vector of length 1 for n > 1 is refused, not
    broadcast); `TypeError` for a weight that is not array-like (a matrix: an array or
    nested lists), or a reference that is neither a callable, a `Trajectory` nor a vector.
    """

    convex: ClassVar[bool] = True  # Q and P semidefinite, R definite (checked where concrete)
    Q: Float[Array, "n n"]
    R: Float[Array, "m m"]
    P: Float[Array, "n n"]
    x_ref: Any = None
    u_ref: Any = None
    T: Float[Array, ""] | None = None
    N: Float[Array, "n m"] | None = None
    q: Float[Array, " n"] | None = None
    r: Float[Array, " m"] | None = None

    def __init__(self, Q, R, P=None, x_ref=None, u_ref=None, T=None, *, N=None, q=None, r=None):
        self.Q = _matrix("Q", Q)
        self.R = _matrix("R", R)
        self.P = jnp.zeros_like(self.Q) if P is None else _matrix("P", P)
        self.N, self.q, self.r = (None if w is None else _matrix(name, w) for name, w in (("N", N), ("q", q), ("r", r)))
        self.x_ref = _reference(x_ref, "x_ref")
        self.u_ref = _reference(u_ref, "u_ref")
        self.T = None if T is None else jnp.asarray(T)

    def __check_init__(self):
        check_square("Q", self.Q)
        check_square("R", self.R)
        check_square("P", self.P)
        if self.P.shape != self.Q.shape:
            raise ValueError(
                f"the cost's Q is {self.Q.shape} and P {self.P.shape}: both weigh the state, so they "
                f"must agree (and with `x0`): pass a Q or a P of the other's shape, whichever is wrong."
            )
        check_positive_semidefinite("Q", self.Q)
        check_positive_definite("R", self.R)
        check_positive_semidefinite("P", self.P)
        self._check_cross_and_linear()
        for name, ref, dim in (("x_ref", self.x_ref, self.Q.shape[0]), ("u_ref", self.u_ref, self.R.shape[0])):
            if isinstance(ref, _Constant) and ref.value.shape not in ((), (dim,)):
                raise ValueError(
                    f"`{name}` must be a vector of shape ({dim},) (or a scalar, the same for every "
                    f"component), got shape {ref.value.shape}."
                )

    def _check_cross_and_linear(self):
        n, m = self.Q.shape[0], self.R.shape[0]
        for name, w, shape in (("N", self.N, (n, m)), ("q", self.q, (n,)), ("r", self.r, (m,))):
            if w is not None and w.shape != shape:
                raise ValueError(
                    f"the cost's `{name}` must have shape {shape} for Q {self.Q.shape} and R "
                    f"{self.R.shape}, got {w.shape}."
                )
        if self.N is not None and is_concrete(self.Q, self.N, self.R):
            joint = np.block([[np.asarray(self.Q), np.asarray(self.N)], [np.asarray(self.N).T, np.asarray(self.R)]])
            smallest = np.linalg.eigvalsh(0.5 * (joint + joint.T))[0]
            if smallest < -1e-10 * max(1.0, np.abs(joint).max()):
                raise ValueError(
                    f"the cost's cross term `N` makes the joint weight [[Q, N], [N', R]] indefinite (its "
                    f"smallest eigenvalue is {smallest:.3g}), so the cost is not convex: pass a smaller N."
                )

    def check_references(self, t, n: int, m: int):
        """Raise `ValueError` unless x_ref(t) has shape (n,) and u_ref(t) (m,), or either is a
        scalar (the same for every component)."""
        for name, ref, dim in (("x_ref", self.desired_state, n), ("u_ref", self.desired_control, m)):
            try:
                shape = jax.eval_shape(ref, t).shape
            except (jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError) as e:
                fix = (
                    "compute it with `jax.numpy` (`jnp.clip`, `jnp.array`), not numpy"
                    if isinstance(e, jax.errors.TracerArrayConversionError)
                    else "branch with `jnp.where(t < t_switch, a, b)`, not Python's `if`"
                )  # a bool conversion
                e.add_note(f"(the cost's `{name}` is called with a traced t, inside jaxsens's jit: {fix}.)")
                raise
            if shape not in ((), (dim,)):
                raise ValueError(
                    f"the cost's `{name}` gives shape {shape} at t = ts[0]; it must give ({dim},) "
                    f"(or a scalar, the same for every component)."
                )

    def desired_state(self, t):
        if self.x_ref is None:
            return jnp.zeros(self.Q.shape[0], self.Q.dtype)
        if isinstance(self.x_ref, Trajectory):
            return self.x_ref.evaluate(t)[0]
        return jnp.asarray(self.x_ref(t))

    def desired_control(self, t):
        if self.u_ref is None:
            return jnp.zeros(self.R.shape[0], self.R.dtype)
        if isinstance(self.u_ref, Trajectory):
            return self.u_ref.evaluate(t)[1]
        return jnp.asarray(self.u_ref(t))

    def running(self, t, x, u):
        dx = x - self.desired_state(t)
        du = u - self.desired_control(t)
        cost = 0.5 * (dx @ self.Q @ dx + du @ self.R @ du)
        if self.N is not None:
            cost = cost + dx @ self.N @ du
        if self.q is not None:
            cost = cost + self.q @ dx
        if self.r is not None:
            cost = cost + self.r @ du
        return cost

    def terminal(self, x):
        if self.T is None:
            raise ValueError("QuadraticCost.T is unset: build the cost into a `Problem`, which sets it.")
        dx = x - self.desired_state(self.T)
        return 0.5 * dx @ self.P @ dx
