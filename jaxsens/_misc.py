"""Small helpers shared by the modules."""

import dataclasses
import numbers
import sys
import warnings
from collections.abc import Mapping
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import jax.tree_util as jtu
import numpy as np
from jax.core import Tracer

from ._integrate import first_argument


def as_pytree_callable(fn) -> Any:
    """Wrap a plain function so that it is static in a pytree (`jax.jit` then accepts it).

    Callables that are already pytrees (equinox Modules, `jtu.Partial`) are left as they are,
    so that their array leaves stay differentiable and vmappable.
    """
    if isinstance(fn, (eqx.Module, jtu.Partial)):
        return fn
    if not callable(fn):
        raise TypeError(f"expected a callable, got {type(fn).__name__}")
    return jtu.Partial(fn)


def warn(message: str):
    """`warnings.warn(message)`, attributed to the first caller outside jaxsens, equinox and JAX
    (a warning from inside `pronto`'s trace would otherwise name a line of equinox's jit)."""
    frame, level = sys._getframe(1), 2
    while frame is not None and frame.f_globals.get("__name__", "").split(".")[0] in ("jaxsens", "equinox", "jax"):
        frame, level = frame.f_back, level + 1
    warnings.warn(message, stacklevel=level)


def python_int(value):
    """A numpy integer as a Python int (a static field must not hold an array); anything else
    as it is, for its owner's check (`check_count`)."""
    return int(value) if isinstance(value, numbers.Integral) else value


def check_count(name: str, value, minimum: int):
    """Raise `ValueError` unless `value` is a Python int of at least `minimum`."""
    if not isinstance(value, numbers.Integral) or value < minimum:
        raise ValueError(f"`{name}` must be a Python int >= {minimum}, got {value!r}.")


def is_concrete(*arrays) -> bool:
    return not any(isinstance(a, Tracer) for a in jtu.tree_leaves(arrays))


def floating(dtype):
    """`dtype` if it is floating point (or complex), else JAX's default float: the dtype that
    integer (or boolean) states, grids and weights are computed in."""
    return dtype if jnp.issubdtype(dtype, jnp.inexact) else jnp.result_type(float)


def check_square(name: str, M, dim: int | None = None):
    """Raise `ValueError` unless `M` is a square matrix (of size `dim`, if given)."""
    shape = jnp.shape(M)
    if len(shape) != 2 or shape[0] != shape[1] or (dim is not None and shape[0] != dim):
        want = f"({dim}, {dim})" if dim is not None else "square"
        eye = f"jnp.eye({dim})" if dim is not None else "jnp.eye(k)"
        hint = (
            f" (for a scalar weight w write `[[w]]` or `w * {eye}`, for a diagonal v `jnp.diag(v)`)"
            if len(shape) < 2
            else ""
        )
        raise ValueError(f"`{name}` must be a {want} matrix, got shape {shape}{hint}.")


def check_positive_definite(name: str, M):
    """Raise `ValueError` if a concrete matrix `M` is not symmetric positive definite."""
    if not is_concrete(M):
        return
    M = np.asarray(M)
    if not np.allclose(M, M.T) or not np.all(np.linalg.eigvalsh(M) > 0):
        raise ValueError(
            f"`{name}` must be symmetric positive definite (the LQ steps divide by it); "
            f"its eigenvalues are {np.linalg.eigvalsh((M + M.T) / 2)}. Use e.g. a small "
            f"positive diagonal instead of zeros."
        )


def check_positive_semidefinite(name: str, M):
    if not is_concrete(M):
        return
    M = np.asarray(M)
    # eigenvalues of a semidefinite matrix computed in M's precision: zero to a few eps |M|
    eps = np.finfo(floating(M.dtype)).eps
    tol = max(1e-12, 100 * M.shape[0] * eps) * max(1.0, np.abs(M).max())
    if not np.allclose(M, M.T):
        raise ValueError(
            f"`{name}` must be symmetric positive semidefinite; it is not symmetric (largest "
            f"|{name} - {name}.T| {np.abs(M - M.T).max():.3g}): pass ({name} + {name}.T) / 2 "
            f"if that is what you mean."
        )
    eigenvalues = np.linalg.eigvalsh(M)
    if eigenvalues.min() < -tol:
        raise ValueError(
            f"`{name}` must be symmetric positive semidefinite; its smallest eigenvalue is "
            f"{eigenvalues.min():.6g} ({np.sum(eigenvalues < -tol)} of {len(eigenvalues)} negative): "
            f"weights are >= 0 (a diagonal of non-negative entries is one)."
        )


def keys_of(params) -> str:
    """The words ` with keys [...]` for parameters in a dict (or another mapping), ` with fields
    [...]` for an `equinox.Module`'s, else none: a note's description of the params."""
    if isinstance(params, Mapping):
        return f" with keys {sorted(map(str, params))}"
    if isinstance(params, eqx.Module):
        return f" with fields {[f.name for f in dataclasses.fields(params)]}"
    return ""


def check_dynamics(dynamics, t, x, u, params, state: str) -> jax.ShapeDtypeStruct:
    """The shape and dtype of `dynamics(t, x, u, params)`; `ValueError` unless it is one array of
    x's shape (`state` names where x comes from). A call that fails raises its own error, with
    a note of the shapes jaxsens called it with."""
    t = first_argument(dynamics, t)  # a map's first argument is the step
    # traced as `pronto`'s filter_jit traces them: the arrays of params, not its numbers
    arrays, numbers = eqx.partition(params, eqx.is_array)
    try:
        out = jax.eval_shape(lambda t, x, u, arrays: dynamics(t, x, u, eqx.combine(arrays, numbers)), t, x, u, arrays)
    except Exception as e:
        if params is None:
            given = "None"
        elif hasattr(params, "shape") and hasattr(params, "dtype"):  # an array, traced or not
            given = f"an array of shape {jnp.shape(params)} (a Module or a dict names its fields)"
        else:
            given = f"a {type(params).__name__}{keys_of(params)}"
        hint = (
            f" If the trajectory is a sensitivity-augmented one, [x, vec(S)], {NOMINAL_PART}."
            if state == TRAJECTORY_STATES
            else ""
        )
        if isinstance(e, jax.errors.ConcretizationTypeError):  # its TracerBoolConversionError too
            hint += (
                " x, u and params are traced: branch with `jnp.where`, not Python's `if`, or hold "
                "scalar params as constants with `Problem.with_constant_params()`."
            )
        if isinstance(e, jax.errors.TracerArrayConversionError):
            hint += " x, u and params are traced: compute with `jax.numpy`, not numpy."
        e.add_note(
            f"(jaxsens called `dynamics(t, x, u, params)` with a scalar t, x of shape {jnp.shape(x)} "
            f"({state}), u of shape {jnp.shape(u)} and params {given}, in this order.{hint})"
        )
        raise
    if not isinstance(out, jax.ShapeDtypeStruct):
        raise ValueError(
            f"`dynamics(t, x, u, params)` must return one array, the state derivative; got "
            f"{type(out).__name__} (`jnp.array([...])` or `jnp.stack` makes one)."
        )
    if out.shape != jnp.shape(x):
        hint = augmented_hint(state, jnp.size(x), out.size) if out.ndim == jnp.ndim(x) == 1 else ""
        raise ValueError(
            f"`dynamics(t, x, u, params)` returned shape {out.shape}; it must return the state "
            f"derivative, shape {jnp.shape(x)} like {state}.{hint}"
        )
    return out


# What to pass where a sensitivity-augmented trajectory met a nominal function.
NOMINAL_PART = "pass its nominal part, `jaxsens.nominal(problem, trajectory)`"
# `check_dynamics`'s `state` where x comes from a trajectory (`rollout`, `tvlqr`).
TRAJECTORY_STATES = "the trajectory's states"


def augmented_hint(states: str, n_full: int, n: int) -> str:
    """Where `states` (their description) hold `n_full` numbers and `n` were expected, a
    multiple of them: the hint that they may be a sensitivity-augmented trajectory's, else ""."""
    if not (n_full > n > 0 and n_full % n == 0):
        return ""
    return (
        f" If {states} are a sensitivity-augmented trajectory's [x, vec(S)] "
        f"({n_full} = {n} x {n_full // n}), {NOMINAL_PART}."
    )
