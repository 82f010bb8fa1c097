"""Scalarization: a function re-evaluated one array element at a time, with constants folded.

`scalarize(f)` traces f to a jaxpr and evaluates it again with every element of every array
its own JAX scalar. Where an operand is a known constant, the algebra is done at trace time:

    0 * x = 0,   1 * x = x,   x + 0 = x,   x - 0 = x,   0 / x = 0,   select(const, ...) = branch,

and operations on constants only are computed outright. Autodiff-derived dynamics are full of
such operands: `jax.jacfwd` pushes one-hot tangents through every term, and the zero blocks
of stacked matrices multiply on. XLA may not fold `0 * x` on floats (it is nan for x = inf), so
those operations run. Scalarized, the vehicle's dynamics (a mass matrix from the Hessian of the
Lagrangian, solved by a Cholesky factor) take 373 instead of 1917 floating-point operations per
state by XLA's count (the hand-derived closed form: 348), their `jax.jacfwd` 5216 instead of
8449 and the Hessian of lambda' f 19065 instead of 33281 (`benchmarks/autodiff_costs.py 1`).
Identical operations on the same operands are traced once. Under `jax.vmap` every scalar
becomes a vector over the batch, so a sweep's arithmetic runs on contiguous vectors.
"""

import functools
import numbers
import threading
from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.core import Tracer
from jax.extend import core

from ._misc import is_concrete
from ._trig import sincos

_ELEMENTWISE = {
    "abs",
    "acos",
    "add",
    "add_any",
    "and",
    "asin",
    "atan",
    "atan2",
    "ceil",
    "convert_element_type",
    "copy",
    "copy_p",
    "cos",
    "cosh",
    "div",
    "eq",
    "erf",
    "exp",
    "exp2",
    "expm1",
    "floor",
    "ge",
    "gt",
    "integer_pow",
    "is_finite",
    "le",
    "log",
    "log1p",
    "logistic",
    "lt",
    "max",
    "min",
    "mul",
    "ne",
    "neg",
    "nextafter",
    "not",
    "or",
    "pow",
    "reduce_precision",
    "rem",
    "round",
    "rsqrt",
    "select_n",
    "sign",
    "sin",
    "sinh",
    "sqrt",
    "square",
    "sub",
    "tan",
    "tanh",
    "xor",
}
# Calls whose body is evaluated in place (a custom_jvp rule is not kept; a custom_vjp call runs
# whole, since its rule may be the only way to differentiate its body, e.g. a while loop).
_INLINED = {
    "jit": "jaxpr",
    "pjit": "jaxpr",
    "closed_call": "call_jaxpr",
    "core_call": "call_jaxpr",
    "call": "call_jaxpr",
    "custom_jvp_call": "call_jaxpr",
    "remat": "jaxpr",
    "remat2": "jaxpr",
    "checkpoint": "jaxpr",
}  # (each name as some JAX version calls it)


def scalarize(fn, *, max_size: int = 1024, trig: str = "jax") -> "Scalarized":
    """`fn`, evaluated with one JAX operation per array element and its constants folded.

    The result computes the same values as `fn` (to rounding: the same operations in the same
    order, less the ones whose result is known; with `trig="polynomial"`, sin and cos to 2 ulp
    away from their zeros) and is jit-, vmap- and grad-compatible. Use it on small functions
    that run many times, such as the dynamics of a friction sweep:
    `jaxsens.rollout(jaxsens.scalarize(dynamics, trig="polynomial"), ...)`. Operations it does
    not split (loops, gathers, scatters, linear solves, ...) run whole on their reassembled
    operands.

    - Its derivatives are those of the operations that compute its values: a `custom_jvp` rule
      inside `fn` is not kept (a `custom_vjp` call runs whole, with its rule; the sin and cos
      of `trig="polynomial"` bring their own, d sin = cos dx and d cos = -sin dx).
    - `0 * x` folds to 0 even where x is inf or nan, and `0 / x` even at x = 0, as JAX's
      symbolic zeros do; a folded zero may have the other sign (x + 0 is x even for x = -0).
    - Every argument is traced: pass a Python value that `fn` branches on by closure.
    - `fn` is scalarized once for each set of argument shapes and dtypes (as `jax.jit` traces
      once: a global it reads is read then) and each mesh it is traced under (`jaxsens.sweep`,
      or a `shard_map` with `check_vma=False`; with `check_vma=True` scalarized programs fail
      JAX's check of varying axes), and the result replayed under every
      transformation, where `fn` is hashable and closes over no traced value (else at every
      call; a `jtu.Partial` or equinox Module without array leaves counts as the same `fn`
      when its structure and leaves are). The last 32 scalarizations are kept, with what
      their `fn` holds.
    - The program grows with the arrays: an (n, n) matrix product becomes n^3 multiplications.

    **Arguments:**

    - `fn`: a JAX-traceable function of pytrees of arrays.
    - `max_size`: the largest array (in elements) that `fn` may create or take; a larger one
      raises, since scalarizing it would make a very large program.
    - `trig`: how float64 sin and cos are computed: `"jax"` (JAX's own) or `"polynomial"`
      (one argument reduction and fdlibm's polynomials, arithmetic that XLA vectorizes under
      `jax.vmap`, where its own are a scalar call per element: the vehicle's friction sweep runs
      2.3x faster (`benchmarks/README.md`, 'Friction sweep'), while the vehicle's Newton solves
      run slower, the standard one about 1.4x, so `viv.problem` keeps JAX's; within 2 ulp of
      numpy's away from their zeros, nan beyond |x| = 2^19 pi/2, see `_trig`; JAX's `accuracy`
      parameter is not honoured). Other
      dtypes keep JAX's, and so do the sin and cos inside the operations that run whole
      (loops, conditionals, `custom_vjp` calls).

    **Raises:** `ValueError` for a `trig` other than these two, and when called (traced), if an
    array of `fn` has more than `max_size` elements.
    """
    if trig not in ("jax", "polynomial"):
        raise ValueError(f"`trig` must be 'jax' or 'polynomial', got {trig!r}.")
    return Scalarized(fn, max_size, trig)


class Scalarized(eqx.Module):
    """`fn` scalarized (see `scalarize`). Two scalarizations of one function are equal, so a
    compiled solve built with one serves the other."""

    fn: Callable
    max_size: int = eqx.field(static=True)
    trig: str = eqx.field(static=True)

    def __call__(self, *args, **kwargs):
        leaves, treedef = jax.tree.flatten((args, kwargs))
        avals = tuple(jax.ShapeDtypeStruct(a.shape, a.dtype, weak_type=a.weak_type) for a in map(jax.typeof, leaves))
        closed, out_tree, replay = _program(self.fn, self.max_size, self.trig, treedef, avals, _mesh())
        if is_concrete(leaves):
            replay = core.jaxpr_as_fun(closed)  # called outside any trace: run it as it is, uncompiled
        outs = [jnp.asarray(x) for x in replay(*leaves)]
        return jax.tree.unflatten(out_tree, outs)


# The scalarized programs made so far, by (fn's `_callable_key`, max_size, trig, argument tree,
# argument types, `_mesh`): a solve calls its dynamics under several transformations, and
# scalarizing the vehicle's sensitivity dynamics takes about 0.6 s each time. The oldest is
# dropped beyond `_KEEP` (the entries hold their fn, and what it holds, alive: tens of MB for a
# solve's).
_PROGRAMS: dict = {}
_KEEP = 32
_LOCK = threading.Lock()


def _mesh():
    """The abstract mesh that the program is traced under (of a `shard_map`, as in
    `jaxsens.sweep`, or of `jax.set_mesh`): a program traced under one mesh fails when replayed
    under another."""
    return getattr(jax.sharding, "get_abstract_mesh", lambda: None)()


def _program(fn, max_size, trig, treedef, avals, mesh):
    """The scalarized jaxpr of `fn` for arguments of these types under `mesh`, the tree of its
    outputs, and the jaxpr as a jitted function of the flat arguments: made once where fn's key
    is hashable and closes over no traced value, else at every call.

    The replay is jitted (where it is traced; called outside any trace, the jaxpr runs as it
    is, since compiling a large scalarized program can take far longer than running it once)
    so that JAX transforms the scalarized jaxpr as one call, once for each transformation,
    instead of binding its operations again at every trace: the
    vehicle's solves (701 points) trace and lower in 5.7 instead of 7.0 s (sensitivity) and
    2.5 instead of 3.0 s (standard), to the same program and run time."""
    key = (_callable_key(fn), max_size, trig, treedef, avals, mesh)
    try:
        with _LOCK:
            found = _PROGRAMS.get(key)
    except (TypeError, ValueError):  # fn or the arguments' static parts not hashable or comparable
        return _scalarized_program(fn, max_size, trig, treedef, avals)
    if found is not None:
        return found
    program = _scalarized_program(fn, max_size, trig, treedef, avals)
    if is_concrete(program[0].consts):
        with _LOCK:
            _PROGRAMS[key] = program
            while len(_PROGRAMS) > _KEEP:
                del _PROGRAMS[next(iter(_PROGRAMS))]
    return program


def _callable_key(fn):
    """fn as the cache knows it: a pytree callable (a `jtu.Partial`, an equinox Module) without
    array leaves by its structure and leaves, which compare equal across the new objects that
    each unflattening (every jit boundary) makes; otherwise fn itself."""
    leaves, structure = jax.tree.flatten(fn)
    if any(eqx.is_array(x) for x in leaves):
        return fn
    # Python numbers by type and repr: 2 and 2.0, or 0.0 and -0.0, compare equal but trace to
    # different programs.
    return structure, tuple((type(x), repr(x)) if isinstance(x, (numbers.Number, np.generic)) else x for x in leaves)


def _scalarized_program(fn, max_size, trig, treedef, avals):
    """`fn` traced and evaluated one element at a time, as a jaxpr of the flat arguments."""

    def scalarized(*leaves):
        def flat_fn(*leaves):
            args, kwargs = jax.tree.unflatten(treedef, leaves)
            return fn(*args, **kwargs)

        closed, out_shape = jax.make_jaxpr(flat_fn, return_shape=True)(*leaves)
        for v in closed.jaxpr.invars:
            _check_size(v, max_size)
        outer = getattr(_traced, "cache", None), getattr(_traced, "trig", None)
        _traced.cache, _traced.trig = {}, trig
        try:
            ins = [_split(x, v.aval) for x, v in zip(leaves, closed.jaxpr.invars)]
            outs = _evaluate(closed.jaxpr, closed.consts, ins, max_size)
            outs = [_join(x, v.aval) for x, v in zip(outs, closed.jaxpr.outvars)]
        finally:
            _traced.cache, _traced.trig = outer
        return jax.tree.unflatten(jax.tree.structure(out_shape), outs)

    closed, out_shape = jax.make_jaxpr(scalarized, return_shape=True)(*avals)
    return closed, jax.tree.structure(out_shape), jax.jit(core.jaxpr_as_fun(closed))


def _check_size(var, max_size):
    size = int(np.prod(getattr(var.aval, "shape", ())))
    if size > max_size:
        raise ValueError(
            f"`scalarize`: the function has an array of {size} elements ({var.aval}), more than "
            f"`max_size={max_size}`. Scalarize only functions of small arrays, or raise `max_size`."
        )


try:  # JAX's own conversion to a weak type (no public function makes one)
    from jax._src.lax.lax import _convert_element_type

    def _weakly_typed(x):  # pyright: ignore[reportRedeclaration]
        return _convert_element_type(x, x.dtype, weak_type=True)
except ImportError:  # a JAX without it: the results stay strongly typed

    def _weakly_typed(x):
        return x


# The call in progress, in this thread: its traced operations (`_apply`) and its `trig`.
_traced = threading.local()

# An array is held as a numpy object array of its elements: numpy scalars (known constants) or
# 0-d JAX values.


def _is_const(x):
    return isinstance(x, np.generic)


def _split(value, aval):
    """The elements of `value` (a constant or a JAX array of type `aval`; PRNG keys, which
    numpy cannot hold, stay JAX arrays)."""
    if not isinstance(value, Tracer) and not jnp.issubdtype(aval.dtype, jax.dtypes.extended):
        value = np.asarray(value, aval.dtype)
        elements = np.empty(value.shape, object)
        for i in np.ndindex(value.shape):
            elements[i] = value[i]
        return elements
    elements = np.empty(aval.shape, object)
    for i in np.ndindex(aval.shape):
        elements[i] = value[i] if i else value
    return elements


def _join(elements, aval):
    """The JAX array of type `aval` made of `elements`, weakly typed where `aval` is (a Python
    scalar's result, which promotes to the other operand's dtype)."""
    if elements.size == 0:
        out = jnp.zeros(elements.shape, aval.dtype)
    else:
        items = [jnp.asarray(x, aval.dtype) if _is_const(x) else x for x in elements.ravel()]
        out = items[0] if elements.shape == () else jnp.stack(items).reshape(elements.shape)
    return _weakly_typed(out) if aval.weak_type else out


def _apply(name, op, args, params):
    """One scalar operation `op` (the primitive `name` with `params`): computed outright on
    constants; traced otherwise, once for each distinct operation (common subexpressions are
    shared within a call)."""
    if all(_is_const(x) for x in args):
        with jax.ensure_compile_time_eval():
            return np.asarray(op(*map(jnp.asarray, args)))[()]
    try:
        key = (
            name,
            tuple(sorted(params.items())),
            tuple((x.dtype.str, x.tobytes()) if _is_const(x) else id(x) for x in args),
        )
        hash(key)
    except TypeError:
        key = None
    cache = _traced.cache
    if key in cache:
        return cache[key][0]
    out = op(*[jnp.asarray(x) if _is_const(x) else x for x in args])
    if key is not None:
        cache[key] = out, args  # holding the operands keeps their ids unique
    return out


def _equals(x, c):
    return _is_const(x) and x == c


def _scalar(name, op, args, params, dtype):
    """One scalar operation (`op`, the primitive `name`), folded where an operand makes its
    result known."""
    zero = np.zeros((), dtype)[()]
    if name in ("add", "add_any", "sub") and _equals(args[1], 0):
        return args[0]
    if name in ("add", "add_any") and _equals(args[0], 0):
        return args[1]
    if name == "sub" and _equals(args[0], 0):
        return _apply("neg", jax.lax.neg, args[1:], {})
    if name == "mul":
        if _equals(args[0], 0) or _equals(args[1], 0):
            return zero
        if _equals(args[0], 1) or _equals(args[1], 1):
            return args[1] if _equals(args[0], 1) else args[0]
    if name == "div" and (_equals(args[0], 0) or _equals(args[1], 1)):
        return zero if _equals(args[0], 0) else args[0]
    if name == "select_n":
        predicate, *cases = args
        if _is_const(predicate):
            return cases[int(predicate)]
        if all(case is cases[0] for case in cases):
            return cases[0]
    if name == "integer_pow" and params["y"] == 1:
        return args[0]
    return _apply(name, op, args, params)


def _sum(items, dtype):
    total = np.zeros((), dtype)[()]
    for x in items:
        total = _scalar("add", jax.lax.add, [total, x], {}, dtype)
    return total


def _elementwise(primitive, ins, params, dtype):
    shape = np.broadcast_shapes(*(x.shape for x in ins))
    ins = [np.broadcast_to(x, shape) for x in ins]
    op = functools.partial(primitive.bind, **params)
    out = np.empty(shape, object)
    for i in np.ndindex(shape):
        out[i] = _scalar(primitive.name, op, [x[i] for x in ins], params, dtype)
    return out


def _sin_or_cos(name, x):
    """sin or cos of each element by `_trig.sincos`, whose pair is traced once per operand
    (the other of the two reuses it); on constants it is computed outright."""
    which = int(name == "cos")
    out = np.empty(x.shape, object)
    for i in np.ndindex(x.shape):
        if _is_const(x[i]):
            with jax.ensure_compile_time_eval():
                out[i] = np.asarray(sincos(jnp.asarray(x[i]))[which])[()]
            continue
        key = ("sincos", id(x[i]))
        if key not in _traced.cache:
            _traced.cache[key] = sincos(x[i]), x[i]  # holding the operand keeps its id unique
        out[i] = _traced.cache[key][0][which]
    return out


def _dot_general(lhs, rhs, params, dtype):
    """sum_c lhs[b, i, c] rhs[b, c, j], products and sums folded."""
    (lc, rc), (lb, rb) = params["dimension_numbers"]
    lf = [d for d in range(lhs.ndim) if d not in (*lc, *lb)]
    rf = [d for d in range(rhs.ndim) if d not in (*rc, *rb)]
    shape = [*(lhs.shape[d] for d in lb), *(lhs.shape[d] for d in lf), *(rhs.shape[d] for d in rf)]
    nb, nc = int(np.prod([lhs.shape[d] for d in lb])), int(np.prod([lhs.shape[d] for d in lc]))
    L = np.transpose(lhs, [*lb, *lf, *lc]).reshape(nb, -1, nc)
    R = np.transpose(rhs, [*rb, *rc, *rf]).reshape(nb, nc, -1)
    out = np.empty((nb, L.shape[1], R.shape[2]), object)
    for b, i, j in np.ndindex(out.shape):
        out[b, i, j] = _sum(
            (_scalar("mul", jax.lax.mul, [L[b, i, c], R[b, c, j]], {}, dtype) for c in range(nc)), dtype
        )
    return out.reshape(shape)


def _reduce_sum(x, params, dtype):
    axes = tuple(params["axes"])
    kept = [d for d in range(x.ndim) if d not in axes]
    rows = np.transpose(x, [*kept, *axes]).reshape(*(x.shape[d] for d in kept), -1)
    out = np.empty(rows.shape[:-1], object)
    for i in np.ndindex(out.shape):
        out[i] = _sum(rows[i], dtype)
    return out


def _iota(aval, params):
    d = params["dimension"]
    ramp = np.arange(aval.shape[d], dtype=aval.dtype).reshape([-1 if i == d else 1 for i in range(len(aval.shape))])
    return _split(np.broadcast_to(ramp, aval.shape), aval)


def _broadcast_in_dim(x, params):
    expanded = [1] * len(params["shape"])
    for i, d in enumerate(params["broadcast_dimensions"]):
        expanded[d] = x.shape[i]
    return np.broadcast_to(x.reshape(expanded), params["shape"])


def _reshape(x, params):
    if params.get("dimensions") is not None:
        x = np.transpose(x, params["dimensions"])
    return x.reshape(params["new_sizes"])


def _slice(x, params):
    strides = params["strides"] or (1,) * x.ndim
    return x[tuple(map(slice, params["start_indices"], params["limit_indices"], strides))]


_STRUCTURAL = {
    "broadcast_in_dim": lambda ins, p: _broadcast_in_dim(ins[0], p),
    "reshape": lambda ins, p: _reshape(ins[0], p),
    "squeeze": lambda ins, p: np.squeeze(ins[0], axis=tuple(p["dimensions"])),
    "transpose": lambda ins, p: np.transpose(ins[0], p["permutation"]),
    "slice": lambda ins, p: _slice(ins[0], p),
    "concatenate": lambda ins, p: np.concatenate(ins, axis=p["dimension"]),
    "stack": lambda ins, p: np.stack(ins, axis=p["axis"]),
    "rev": lambda ins, p: np.flip(ins[0], axis=tuple(p["dimensions"])),
}


def _equation(eqn, ins, max_size):
    """The outputs (object arrays) of one jaxpr equation."""
    name, params = eqn.primitive.name, eqn.params
    dtype = eqn.outvars[0].aval.dtype if eqn.outvars else None  # none: effects such as debug prints
    avals = [v.aval for v in (*eqn.invars, *eqn.outvars)]
    if any(0 in getattr(a, "shape", ()) for a in avals) or (
        name == "dot_general" and (dtype == np.dtype(bool) or any(v.aval.dtype != dtype for v in eqn.invars))
    ):
        name = None  # empty arrays, or a boolean product or one accumulated in another dtype: run whole
    if name in _INLINED:
        body = params[_INLINED[name]]
        if isinstance(body, core.ClosedJaxpr):
            return _evaluate(body.jaxpr, body.consts, ins, max_size)
        return _evaluate(body, [], ins, max_size)
    if name in ("sin", "cos") and _traced.trig == "polynomial" and dtype == np.float64:
        return [_sin_or_cos(name, ins[0])]
    if name in _ELEMENTWISE:
        return [_elementwise(eqn.primitive, ins, params, dtype)]
    if name in _STRUCTURAL:
        return [_STRUCTURAL[name](ins, params)]
    if name == "dot_general":
        return [_dot_general(ins[0], ins[1], params, dtype)]
    if name == "reduce_sum":
        return [_reduce_sum(ins[0], params, dtype)]
    if name == "split":
        return np.split(ins[0], np.cumsum(params["sizes"])[:-1], axis=params["axis"])
    if name == "iota":
        return [_iota(eqn.outvars[0].aval, params)]
    # Anything else runs whole, on its reassembled operands.
    out = eqn.primitive.bind(
        *(_join(x, v.aval) for x, v in zip(ins, eqn.invars)), **eqn.primitive.get_bind_params(params)
    )
    out = out if eqn.primitive.multiple_results else [out]
    return [_split(x, v.aval) for x, v in zip(out, eqn.outvars)]


def _evaluate(jaxpr, consts, args, max_size):
    """The jaxpr's outputs as object arrays, from its consts (arrays) and inputs (object arrays)."""
    for v in [*jaxpr.constvars, *(v for eqn in jaxpr.eqns for v in eqn.outvars)]:
        _check_size(v, max_size)
    env = {v: _split(c, v.aval) for v, c in zip(jaxpr.constvars, consts)}
    env.update(zip(jaxpr.invars, args))
    read = lambda v: _split(v.val, v.aval) if isinstance(v, core.Literal) else env[v]
    for eqn in jaxpr.eqns:
        env.update(zip(eqn.outvars, _equation(eqn, [read(v) for v in eqn.invars], max_size)))
    return [read(v) for v in jaxpr.outvars]
