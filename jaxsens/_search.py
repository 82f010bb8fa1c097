"""The line search of `pronto` (`search=...`): Armijo backtracking on the projected cost.

A search takes the trial function gamma -> P(xi + gamma zeta), the projected trajectory and its
cost h a step gamma along the descent direction, and returns the step it accepts
(`AbstractSearch`). Armijo's (`Armijo`, PRONTO's) accepts a step gamma along the descent direction zeta is accepted when

    h(P(xi + gamma zeta)) - h(xi) <= alpha gamma Dh(xi).zeta,

trying gamma = 1, beta, beta^2, ... at most `max_backtracks` times. A trial whose cost is not
finite (the closed loop blew up) is rejected like any other. The decrease is taken first: as
h(xi) + alpha gamma Dh.zeta, a predicted decrease below the cost's rounding would add nothing,
so a trial that does not lower the cost would pass (a float32 solve would then take the same
step, of no decrease, until `max_steps`).

With `max_step` > 1, where gamma = 1 is accepted at once, one more trial extrapolates: the
minimizer of the quadratic through h(0), its slope Dh(xi).zeta and h(1),

    gamma* = -Dh.zeta / (2 (h(1) - h(0) - Dh.zeta))     (max_step where that curvature is <= 0),

clipped to `max_step`, is tried where it exceeds 1 by more than `EXTRAPOLATE_ABOVE`, and taken
if its cost is lower. It is for steps whose model overstates the curvature along them, such as
the quasi-Newton blocks of `BFGS` on the vehicle's sensitivity problem: there
full steps decrease the cost 1.3-1.5 times as much as the model predicts (quartiles), and
with `max_step=4` its solve takes fewer iterations. A trial whose cost is lower is taken
without Armijo's test at its step: the accepted gamma = 1 already gave a sufficient decrease.
"""

import abc
import numbers
from typing import Any, Literal

import equinox as eqx
import equinox.internal as eqxi
import jax
import jax.numpy as jnp
from jaxtyping import Array, Bool, Float, Int

from ._misc import python_int

# `equinox.internal.while_loop`'s kinds: "bounded" where a solve is differentiated through its iterations
LoopKind = Literal["lax", "checkpointed", "bounded"]


# The extrapolated trial is skipped where gamma* <= 1 + this: the gain would not pay for a projection.
EXTRAPOLATE_ABOVE = 0.1


class SearchResult(eqx.Module):
    """What a line search returns.

    **Fields:**

    - `trajectory`, `cost`: the last trial's, `trial(step)` (the iterate if `accepted`).
    - `step`: the step gamma of that trial.
    - `backtracks`: how many trials after the first it took (`Stats.backtracks`).
    - `accepted`: whether the step is taken; where not, the solve stops with
      `RESULTS.line_search_failed` (after the first-order step's search, see `Direction`).
    """

    trajectory: Any
    cost: Float[Array, ""]
    step: Float[Array, ""]
    backtracks: Int[Array, ""]
    accepted: Bool[Array, ""]


class AbstractSearch(eqx.Module):
    """A line search along PRONTO's descent direction (the module docstring)."""

    @abc.abstractmethod
    def __call__(self, trial, cost, dh_zeta, loop_kind: LoopKind = "lax", skip: Any = False) -> SearchResult:
        """Search along `trial(gamma) -> (trajectory, cost)` from a point of cost `cost` (inf for
        the guess, whose projection `trial(1)` along the zero direction is) with slope `dh_zeta`
        = Dh(xi).zeta < 0. `loop_kind`: the `equinox.internal.while_loop` kind of any loop, as
        `Iterate.loop_kind`. Where `skip` (a converged solve's last pass), run no trial and
        accept nothing."""


def _python_float(value):
    """A real number as a Python float (a static field must not hold an array)."""
    return float(value) if isinstance(value, numbers.Real) else value


class Armijo(AbstractSearch):
    """Armijo backtracking (PRONTO's usual alpha = 0.4, beta = 0.7).

    **Arguments:**

    - `alpha`: the sufficient-decrease fraction, in (0, 1/2).
    - `beta`: the reduction factor of gamma, in (0, 1).
    - `max_backtracks`: how many reductions to try before giving up.
    - `max_step`: the largest step tried: 1 (the default, backtracking only) or more, for one
      extrapolated trial after a full step is accepted (see the module docstring; up to
      1 + `EXTRAPOLATE_ABOVE` it never extrapolates).
    """

    alpha: float = 0.4
    beta: float = 0.7
    max_backtracks: int = eqx.field(static=True, default=25, converter=python_int)
    max_step: float = eqx.field(static=True, default=1.0, converter=_python_float)

    def __check_init__(self):
        if not 0 < self.alpha < 0.5:
            raise ValueError(f"`Armijo(alpha=...)` must lie in (0, 0.5), got {self.alpha}.")
        if not 0 < self.beta < 1:
            raise ValueError(f"`Armijo(beta=...)` must lie in (0, 1), got {self.beta}.")
        if not isinstance(self.max_backtracks, numbers.Integral) or self.max_backtracks < 0:
            raise ValueError(
                f"`Armijo(max_backtracks=...)` must be a non-negative integer, got {self.max_backtracks!r}."
            )
        if not isinstance(self.max_step, numbers.Real) or not self.max_step >= 1:
            raise ValueError(
                f"`Armijo(max_step=...)` must be a number >= 1 (1: no extrapolation), got {self.max_step!r}."
            )

    def __call__(self, trial, cost, dh_zeta, loop_kind: LoopKind = "lax", skip: Any = False) -> SearchResult:
        skip = jnp.asarray(skip, bool)

        def accepted(gamma, c):
            return jnp.isfinite(c) & (c - cost <= self.alpha * gamma * dh_zeta)

        def cond(carry):
            gamma, i, traj, c = carry
            return ~skip & ~accepted(gamma, c) & (i < self.max_backtracks)

        def body(carry):
            gamma, i, _, _ = carry
            i = i + 1
            gamma = jnp.where(i == 0, gamma, gamma * self.beta)
            return (gamma, i, *trial(gamma))

        # The first trial (gamma = 1) runs in the loop too, so `trial` appears once in the compiled
        # program (`eval_shape` only traces it for the placeholder's shapes).
        untried = jax.tree.map(lambda s: jnp.full(s.shape, jnp.inf, s.dtype), jax.eval_shape(trial, cost))
        init = (jnp.ones_like(cost), jnp.array(-1), *untried)
        gamma, i, traj, c = eqxi.while_loop(cond, body, init, max_steps=self.max_backtracks + 1, kind=loop_kind)
        found = SearchResult(traj, c, gamma, jnp.maximum(i, 0), accepted(gamma, c))
        return found if self.max_step == 1 else self._extrapolated(trial, cost, dh_zeta, found)

    def _extrapolated(self, trial, cost, dh_zeta, found: SearchResult) -> SearchResult:
        """`found`, or the trial at the quadratic fit's minimizer where that is lower (see the
        module docstring). Under `jax.vmap` the trial runs when any member tries it."""
        curvature = found.cost - cost - dh_zeta
        convex = curvature > 0
        # (the division is made safe where its result is not used, so that its derivative is finite)
        gamma = jnp.where(convex, -dh_zeta / (2 * jnp.where(convex, curvature, 1.0)), self.max_step)
        gamma = jnp.clip(gamma, 1.0, self.max_step)
        # not from an infinite cost (the projection of a guess), nor along a direction of no descent
        tried = (
            found.accepted
            & (found.backtracks == 0)
            & jnp.isfinite(cost)
            & (dh_zeta < 0)
            & (gamma > 1 + EXTRAPOLATE_ABOVE)
        )
        gamma = jnp.where(tried, gamma, 1.0)  # members of a vmapped search that do not try it repeat gamma = 1

        def extrapolate():
            traj, c = trial(gamma)
            lower = tried & jnp.isfinite(c) & (c < found.cost)
            further = SearchResult(traj, c, gamma, found.backtracks, found.accepted)
            return jax.tree.map(lambda a, b: jnp.where(lower, a, b), further, found)

        return jax.lax.cond(eqxi.unvmap_any(tried), extrapolate, lambda: found)
