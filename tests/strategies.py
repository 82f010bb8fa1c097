"""Strategies written as a user would, outside the package: they wrap jaxsens's own descents and
searches through their public Module interface, to change or observe what a solve does."""

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import jaxsens as js


class Scaled(js.AbstractDescent):
    """`inner`'s direction times `factor`: a model that overstates the curvature along its steps
    (factor < 1) or understates it (factor > 1). With `second_order_only`, only the directions
    with curvature tau > 0 are scaled."""

    inner: js.AbstractDescent
    factor: float
    second_order_only: bool = eqx.field(static=True, default=False)

    def init(self, problem, trajectory):
        return self.inner.init(problem, trajectory)

    def step(self, problem, iterate, state):
        direction, state = self.inner.step(problem, iterate, state)
        scale = jnp.where(direction.curvature > 0, self.factor, 1.0) if self.second_order_only else self.factor
        return eqx.tree_at(lambda d: (d.z, d.v), direction, (scale * direction.z, scale * direction.v)), state

    def max_retries(self, max_steps):
        return self.inner.max_retries(max_steps)


class StiffBlocks(js.AbstractDescent):
    """`BFGS` whose blocks are a millionfold larger before each update: tiny steps whose
    decrement is below `tol` at once."""

    inner: js.BFGS

    def init(self, problem, trajectory):
        return self.inner.init(problem, trajectory)

    def step(self, problem, iterate, state):
        return self.inner.step(problem, iterate, eqx.tree_at(lambda s: s.W, state, 1e6 * state.W))

    def max_retries(self, max_steps):
        return self.inner.max_retries(max_steps)


class Traced(js.AbstractDescent):
    """`inner`, calling `on_trace()` each time its step is traced."""

    inner: js.AbstractDescent
    on_trace: Callable = eqx.field(static=True)

    def init(self, problem, trajectory):
        return self.inner.init(problem, trajectory)

    def step(self, problem, iterate, state):
        self.on_trace()
        return self.inner.step(problem, iterate, state)


class CountedTrials(js.AbstractSearch):
    """`inner`, calling `on_trial()` (at run time) at each trial it makes."""

    inner: js.AbstractSearch
    on_trial: Callable = eqx.field(static=True)

    def __call__(self, trial, cost, dh_zeta, loop_kind="lax", skip=False):
        def counted(gamma):
            jax.debug.callback(self.on_trial)
            return trial(gamma)

        return self.inner(counted, cost, dh_zeta, loop_kind, skip)


def _numpy(fn, x):
    """`fn(x)` computed by numpy, outside JAX's tracing: JAX cannot differentiate it."""
    x = jnp.asarray(x)
    return jax.pure_callback(
        lambda a: np.asarray(fn(a), a.dtype), jax.ShapeDtypeStruct(x.shape, x.dtype), x, vmap_method="broadcast_all"
    )


@jax.custom_jvp
def once_differentiable_sin(x):
    """sin(x) whose first derivative is cos(x), computed by numpy: a second derivative raises."""
    return _numpy(np.sin, x)


@once_differentiable_sin.defjvp
def _once_differentiable_sin_jvp(primals, tangents):
    (x,), (t,) = primals, tangents
    return once_differentiable_sin(x), _numpy(np.cos, x) * t
