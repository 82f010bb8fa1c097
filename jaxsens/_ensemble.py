"""The ensemble (sample-average) problem over parameter samples (`ensemble`): the brute-force
alternative to the sensitivity penalty."""

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp

from ._cost import AbstractCost
from ._integrate import DiscreteMap
from ._problem import Problem


class EnsembleDynamics(eqx.Module):
    """[f(t, x_1, u, p_1); ...; f(t, x_M, u, p_M)] on the stacked state [x_1, ..., x_M], one
    `jax.vmap` over the copies (`params` with a leading axis of M)."""

    dynamics: Callable
    members: int = eqx.field(static=True)

    def __call__(self, t, X, u, params):
        xs = X.reshape(self.members, -1)
        return jax.vmap(lambda x, p: self.dynamics(t, x, u, p))(xs, params).reshape(-1)


class EnsembleCost(AbstractCost):
    """The mean of the base cost over the copies of the stacked state [x_1, ..., x_M]."""

    base: AbstractCost
    members: int = eqx.field(static=True)

    @property
    def convex(self):
        """As convex as the base cost (a mean of convex functions is convex)."""
        return self.base.convex

    def running(self, t, X, u):
        xs = X.reshape(self.members, -1)
        return jnp.mean(jax.vmap(lambda x: self.base.running(t, x, u))(xs))

    def terminal(self, X):
        return jnp.mean(jax.vmap(self.base.terminal)(X.reshape(self.members, -1)))


def ensemble(problem: Problem, params) -> Problem:
    """The sample-average problem of `problem` over parameter samples p_1, ..., p_M: one control
    sequence for M copies of the system and the mean of their costs,

        minimize  1/M sum_i h(xi_i)   subject to  x_i' = f(t, x_i, u, p_i),  x_i(T0) = x0,

    robust over the samples rather than to first order about the nominal parameters
    (`with_sensitivity`), at M times the states.

    **Arguments:**

    - `problem`: the nominal `Problem` (continuous or discrete form).
    - `params`: the M samples, a pytree of `problem.params`'s structure whose every leaf has a
      leading axis of M (as `jax.vmap` takes a batch), e.g. `{"g": jnp.full(8, 9.81),
      "c": jnp.linspace(0.05, 0.15, 8)}`.

    **Returns:** a `Problem` on the stacked state [x_1, ..., x_M] (its trajectories' `xs`
    reshape to (N, M, n)), with x0 repeated and the mean cost. `pronto` solves it as any
    other problem; its controls are the one sequence that serves every sample.

    **Raises:** `ValueError` if `params` is not of `problem.params`'s structure, its leaves
    do not share one leading axis, or the problem has constraints.
    """
    structure = jax.tree.structure(problem.params)
    if jax.tree.structure(params) != structure:
        raise ValueError(
            f"`params` must have the structure of the problem's parameters, {structure}, with a "
            f"leading axis of samples on every leaf; got {jax.tree.structure(params)}."
        )
    leading = {jnp.shape(leaf)[0] if jnp.ndim(leaf) > 0 else -1 for leaf in jax.tree.leaves(params)}
    if len(leading) != 1 or -1 in leading:
        raise ValueError(
            "every leaf of `params` must have the same leading axis, the number of samples M; "
            f"got leading sizes {sorted(leading)} (-1: a scalar leaf; a shared value is repeated M times, "
            "e.g. `jnp.full(M, 9.81)`)."
        )
    (members,) = leading
    if problem.constraints:
        raise ValueError(
            "`ensemble` takes a problem without `constraints` (imposing them on every sample is not "
            "built): build the nominal problem without them."
        )
    if problem.discrete:
        dynamics = DiscreteMap(EnsembleDynamics(problem.dynamics.step, members))
    else:
        dynamics = EnsembleDynamics(problem.dynamics, members)
    return Problem(
        dynamics,
        EnsembleCost(problem.cost, members),
        jnp.tile(problem.x0, members),
        problem.ts,
        params,
        solver=problem.solver,
        substeps=problem.substeps,
    )
