"""Armijo backtracking on the projected cost (DESIGN.md, step 4).

A step gamma along the descent direction zeta is accepted when

    h(P(xi + gamma zeta)) <= h(xi) + alpha gamma Dh(xi).zeta,

trying gamma = 1, beta, beta^2, ... at most `max_backtracks` times. A trial whose cost is not
finite (the closed loop blew up) is rejected like any other.
"""

import numbers

import equinox as eqx
import equinox.internal as eqxi
import jax
import jax.numpy as jnp


class SearchResult(eqx.Module):
    trajectory: object
    cost: object
    step: object
    backtracks: object
    accepted: object


def _python_int(value):
    """A numpy integer as a Python int (a static field must not hold an array)."""
    return int(value) if isinstance(value, numbers.Integral) else value


class Armijo(eqx.Module):
    """Armijo backtracking (PRONTO's usual alpha = 0.4, beta = 0.7).

    **Arguments:**
    - `alpha`: the sufficient-decrease fraction, in (0, 1/2).
    - `beta`: the reduction factor of gamma, in (0, 1).
    - `max_backtracks`: how many reductions to try before giving up.
    """

    alpha: float = 0.4
    beta: float = 0.7
    max_backtracks: int = eqx.field(static=True, default=25, converter=_python_int)

    def __check_init__(self):
        if not 0 < self.alpha < 0.5:
            raise ValueError(f"`Armijo(alpha=...)` must lie in (0, 0.5), got {self.alpha}.")
        if not 0 < self.beta < 1:
            raise ValueError(f"`Armijo(beta=...)` must lie in (0, 1), got {self.beta}.")
        if not isinstance(self.max_backtracks, numbers.Integral) or self.max_backtracks < 0:
            raise ValueError(f"`Armijo(max_backtracks=...)` must be a non-negative integer, got {self.max_backtracks!r}.")

    def __call__(self, trial, cost, dh_zeta, loop_kind="lax") -> SearchResult:
        """Search along `trial(gamma) -> (trajectory, cost)` from a point of cost `cost`
        (`loop_kind`: the `equinox.internal.while_loop` kind, "bounded" to differentiate through
        it in reverse mode)."""

        def accepted(gamma, c):
            return jnp.isfinite(c) & (c <= cost + self.alpha * gamma * dh_zeta)

        def cond(carry):
            gamma, i, traj, c = carry
            return ~accepted(gamma, c) & (i < self.max_backtracks)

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
        return SearchResult(traj, c, gamma, i, accepted(gamma, c))
