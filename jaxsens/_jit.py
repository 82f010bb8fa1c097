"""How jaxsens compiles its entry points: `equinox.filter_jit` with XLA options that cut the
compile time of the Newton step about threefold, at about the same run time.

XLA's CPU backend emits its elementwise fusions through MLIR fusion emitters by default, and
they spend most of the compile on the large fusions of the vehicle's third derivatives (the
exact Hessian of the sensitivity problem). Its older emitters compile the same program to the
same values (to rounding) in a fraction of the time. Measured (`python
benchmarks/autodiff_costs.py 3`, the reproduction's Newton solves on 351 points;
`benchmarks/README.md`, 'What the automatic differentiation costs'): XLA compiles the
sensitivity solve in 34 instead of 108 s, adding 0.46 instead of 1.28 GB, to the same
optimum, at about 5% more run time (9.5-10.0 against 8.9-9.8 s), and the standard one in 9
instead of 14 s at the same run time.
The option is an XLA debug option, which XLA may drop in a later version; `compiler_options`
only returns it where the running XLA accepts it.

JAX takes compiler options on a top-level jit only, so `pronto`, `rollout` and the rest use
them when called outside any transformation; called inside your own `jax.jit` (or `grad`,
or any other transformation), they compile without them, as part of your program: pass
`compiler_options=jaxsens.compiler_options()` to your jit to keep the faster compile.
"""

import functools
import re
import threading

import equinox as eqx
import jax
from jax.extend import core as jax_core


def _trace_state_clean() -> bool:
    """Whether JAX is tracing nothing now: the current trace is JAX's eager one."""
    return type(jax_core.find_top_trace(())).__name__ == "EvalTrace"


_FAST_COMPILE = {"xla_cpu_use_fusion_emitters": False}


def compiler_options() -> dict:
    """The XLA options jaxsens compiles with, for `jax.jit(..., compiler_options=...)`:
    `{"xla_cpu_use_fusion_emitters": False}` where this XLA has that option, else `{}`.

    (The first call compiles a one-operation program to find out.)
    """
    return dict(_FAST_COMPILE) if _accepted() else {}


@functools.cache
def _accepted() -> bool:
    try:
        jax.jit(lambda x: x + 1, compiler_options=_FAST_COMPILE).lower(0.0).compile()
    except Exception:  # an XLA without the option (it names it), or one that fails otherwise
        return False
    return True


class _Jit:
    """`eqx.filter_jit(fn)`, with `compiler_options()` when called outside any JAX
    transformation (JAX refuses compiler options on a nested jit, as inside your `jit` or
    `grad`; under any transformation the call goes without them). Each is made at its first
    call, so that importing jaxsens starts no JAX backend (and under a lock: `jaxsens
    reproduce` builds two solves at once, in two threads). `prepare(*args, **kwargs)`, if
    given, runs on the arguments at every call, before the jit: outside any transformation they
    are concrete and can be checked by value (under one, it sees tracers and must skip them).
    It returns None, or `(args, kwargs)` to call `fn` with instead (as arrays for Python
    numbers, which the jit would otherwise compile in)."""

    def __init__(self, fn, prepare=None):
        self._fn = fn
        self._prepare = prepare
        self._made = {}
        self._lock = threading.Lock()

    def _jitted(self):
        top_level = _trace_state_clean()
        if top_level not in self._made:
            with self._lock:
                if top_level not in self._made:
                    options = compiler_options() if top_level else None
                    # (equinox's overloads type the options as a dict; None is JAX's "none")
                    self._made[top_level] = eqx.filter_jit(self._fn, compiler_options=options)  # pyright: ignore[reportCallIssue,reportArgumentType]
        return self._made[top_level]

    def _prepared(self, args, kwargs):
        prepared = None if self._prepare is None else self._prepare(*args, **kwargs)
        return (args, kwargs) if prepared is None else prepared

    def __call__(self, *args, **kwargs):
        __tracebackhide__ = True
        args, kwargs = self._prepared(args, kwargs)
        try:
            return self._jitted()(*args, **kwargs)
        except eqx.EquinoxRuntimeError as e:
            raise _without_callers(e, self._fn) from None

    def lower(self, *args, **kwargs):
        __tracebackhide__ = True
        args, kwargs = self._prepared(args, kwargs)
        return _Lowered(self._jitted().lower(*args, **kwargs), self._prepared)


_INSIDE = "Below is the stack inside of JIT:\n"
_END = "\nequinox.EquinoxRuntimeError: "


def _without_callers(error: eqx.EquinoxRuntimeError, fn) -> eqx.EquinoxRuntimeError:
    """`error` with the "stack inside of JIT" that equinox prints starting at the jitted `fn`.
    Equinox records that stack when the program is traced and cuts it at the call that traced
    it, so a later call of the compiled program printed the first caller's frames as where it
    failed. (Inside your own `equinox.filter_jit` the error is that jit's, as equinox writes
    it.)"""
    head, inside, rest = str(error).partition(_INSIDE)
    stack, end, tail = rest.partition(_END)
    frames = re.split(r'(?m)^(?=  File ")', stack)
    own = re.compile(rf'  File "{re.escape(fn.__code__.co_filename)}", line \d+, in {re.escape(fn.__name__)}\n')
    first = next((i for i, frame in enumerate(frames) if own.match(frame)), None)
    if not (inside and end) or first is None:  # not the message equinox writes: as it is
        return error
    return type(error)(head + inside + "".join(frames[first:]) + end + tail)


class _Lowered:
    """equinox's lowered program, whose `compile()` takes the entry point's arguments too (it
    prepares them, `_Compiled`)."""

    def __init__(self, lowered, prepared):
        self._lowered, self._prepared = lowered, prepared

    def __getattr__(self, name):
        return getattr(self._lowered, name)

    def compile(self, *args, **kwargs):
        return _Compiled(self._lowered.compile(*args, **kwargs), self._prepared)


class _Compiled:
    """equinox's compiled program, called with the arguments prepared as the entry point does."""

    def __init__(self, compiled, prepared):
        self._compiled, self._prepared = compiled, prepared

    def __getattr__(self, name):
        return getattr(self._compiled, name)

    def __call__(self, *args, **kwargs):
        __tracebackhide__ = True
        args, kwargs = self._prepared(args, kwargs)
        return self._compiled(*args, **kwargs)


def jit(fn=None, *, prepare=None):
    """Decorator: `fn` compiled as `equinox.filter_jit` does, with `compiler_options()` at the
    top level; `@jit(prepare=f)` first calls `f` on the arguments (see `_Jit`). What it
    returns is a plain function with `fn`'s name, docstring and signature (so that `help`
    shows them; a `_Jit` object showed none) and `_Jit.lower` as its `lower`."""
    if fn is None:
        return functools.partial(jit, prepare=prepare)
    compiled = _Jit(fn, prepare)

    @functools.wraps(fn)
    def call(*args, **kwargs):
        __tracebackhide__ = True
        return compiled(*args, **kwargs)

    setattr(call, "lower", compiled.lower)  # noqa: B010 (an attribute of a wrapped function)
    return call
