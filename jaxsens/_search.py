"""Armijo backtracking on the projected cost (DESIGN.md, step 4).

A step gamma along the descent direction zeta is accepted when

    h(P(xi + gamma zeta)) - h(xi) <= alpha gamma Dh(xi).zeta,

trying gamma = 1, beta, beta^2, ... at most `max_backtracks` times. A trial whose cost is not
finite (the closed loop blew up) is rejected like any other. The decrease is taken first: as
h(xi) + alpha gamma Dh.zeta, a predicted decrease below the cost's rounding added nothing, so
a trial that did not lower the cost passed (a float32 solve then took the same step, of no
decrease, until `max_steps`).

With `max_step` > 1, where gamma = 1 is accepted at once, one more trial extrapolates: the
minimizer of the quadratic through h(0), its slope Dh(xi).zeta and h(1),

    gamma* = -Dh.zeta / (2 (h(1) - h(0) - Dh.zeta))     (max_step where that curvature is <= 0),

clipped to `max_step`, is tried where it exceeds 1 by more than `EXTRAPOLATE_ABOVE`, and taken
if its cost is lower. It is for steps whose model overstates the curvature along them, such as
the quasi-Newton blocks of `pronto(hessian="bfgs")` on the vehicle's sensitivity problem: there
full steps decreased the cost 1.3-1.5 times as much as the model predicted (quartiles), and
with `max_step=4` the benchmark's solve took 44 iterations instead of 46 (56 instead of 126
before a rounding-level change of the quadrature moved both paths: `benchmarks/README.md`,
sections 5 and 7). A trial whose cost is lower is taken without Armijo's test at its
step: the accepted gamma = 1 already gave a sufficient decrease.
"""

import numbers

import equinox as eqx
import equinox.internal as eqxi
import jax
import jax.numpy as jnp


# The extrapolated trial is skipped where gamma* <= 1 + this: the gain would not pay for a projection.
EXTRAPOLATE_ABOVE = 0.1


class SearchResult(eqx.Module):
    trajectory: object
    cost: object
    step: object
    backtracks: object
    accepted: object


def _python_int(value):
    """A numpy integer as a Python int (a static field must not hold an array)."""
    return int(value) if isinstance(value, numbers.Integral) else value


def _python_float(value):
    """A real number as a Python float (a static field must not hold an array)."""
    return float(value) if isinstance(value, numbers.Real) else value


class Armijo(eqx.Module):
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
    max_backtracks: int = eqx.field(static=True, default=25, converter=_python_int)
    max_step: float = eqx.field(static=True, default=1.0, converter=_python_float)

    def __check_init__(self):
        if not 0 < self.alpha < 0.5:
            raise ValueError(f"`Armijo(alpha=...)` must lie in (0, 0.5), got {self.alpha}.")
        if not 0 < self.beta < 1:
            raise ValueError(f"`Armijo(beta=...)` must lie in (0, 1), got {self.beta}.")
        if not isinstance(self.max_backtracks, numbers.Integral) or self.max_backtracks < 0:
            raise ValueError(f"`Armijo(max_backtracks=...)` must be a non-negative integer, got {self.max_backtracks!r}.")
        if not isinstance(self.max_step, numbers.Real) or not self.max_step >= 1:
            raise ValueError(f"`Armijo(max_step=...)` must be a number >= 1 (1: no extrapolation), got {self.max_step!r}.")

    def __call__(self, trial, cost, dh_zeta, loop_kind="lax", skip=False) -> SearchResult:
        """Search along `trial(gamma) -> (trajectory, cost)` from a point of cost `cost`
        (`loop_kind`: the `equinox.internal.while_loop` kind, "bounded" to differentiate through
        it in reverse mode). Where `skip` (a converged solve's last pass), no trial runs and
        nothing is accepted."""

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
        gamma, i, traj, c = eqxi.while_loop(cond, body, init, max_steps=self.max_backtracks + 1,
                                            kind=loop_kind)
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
        tried = (found.accepted & (found.backtracks == 0) & jnp.isfinite(cost) & (dh_zeta < 0)
                 & (gamma > 1 + EXTRAPOLATE_ABOVE))
        gamma = jnp.where(tried, gamma, 1.0)  # members of a vmapped search that do not try it repeat gamma = 1

        def extrapolate():
            traj, c = trial(gamma)
            lower = tried & jnp.isfinite(c) & (c < found.cost)
            further = SearchResult(traj, c, gamma, found.backtracks, found.accepted)
            return jax.tree.map(lambda a, b: jnp.where(lower, a, b), further, found)

        return jax.lax.cond(eqxi.unvmap_any(tried), extrapolate, lambda: found)
