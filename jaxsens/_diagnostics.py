"""The descent diagnostic: the true projected cost along a PRONTO direction against its model.

Along the descent direction zeta from xi, the line search sees

    phi(gamma) = h(P(xi + gamma zeta))                         (the true projected cost)

and the LQ problem predicted

    m(gamma) = h(xi) + gamma Dh(xi).zeta + gamma^2 / 2 zeta' W zeta,

with W the model's weights. Near gamma = 0 they agree to first order (to second order for an
exact Newton model); the Armijo line h(xi) + alpha gamma Dh(xi).zeta marks the accepted steps.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._bfgs import BFGS
from ._descent import Iterate, dh_zeta
from ._linearize import linearize
from ._misc import is_concrete
from ._pronto import _trial, check_moved, descent_of, strategies
from ._search import Armijo


class DescentProfile(eqx.Module):
    """phi(gamma), m(gamma) and the Armijo line on a grid of steps (see the module docstring);
    `dh_zeta` is Dh(xi).zeta and `curvature` the model's fraction tau of the Lagrangian's
    curvature, as `Stats.curvature` records it (1: Newton's model; 0: the first-order one)."""

    gammas: Float[Array, " G"]
    cost: Float[Array, " G"]
    model: Float[Array, " G"]
    armijo: Float[Array, " G"]
    dh_zeta: Float[Array, ""]
    curvature: Float[Array, ""]


def descent_profile(
    problem, trajectory, gammas, *, order=None, descent=None, regulator=None, search=None, **moved
) -> DescentProfile:
    """Evaluate the projected cost and the LQ model along PRONTO's first direction from
    `trajectory`, a feasible one (an iterate: `problem.simulate(us)` or a `Solution`'s), where
    phi(0) = h(xi). `order` and `descent` as for `pronto` (the descent's first step from
    `trajectory`); `search` an `Armijo` (its alpha draws the line). The model's curvature along
    the LQ problem's own solution zeta is zeta' W zeta = -Dh(xi).zeta (the minimum of
    gamma Dh.zeta + gamma^2 / 2 zeta' W zeta lies at gamma = 1).

    **Raises:** `ValueError` for a bad `order`, for a `BFGS` descent, whose model depends on the
    iterates before (pass `Newton()`), and for a concrete `trajectory` that its controls do not
    produce (the curves would disagree at gamma = 0); `TypeError` for a `search` that is not an
    `Armijo`, and as `pronto` does."""
    check_moved("descent_profile", moved)
    if is_concrete(trajectory):
        fed = problem.simulate(trajectory.us).xs
        if not jnp.allclose(fed, trajectory.xs, rtol=1e-8, atol=1e-8 * float(jnp.max(jnp.abs(fed)))):
            raise ValueError(
                "`trajectory` is not feasible (its controls, simulated from x0, give other "
                "states): pass `problem.simulate(trajectory.us)` or a `Solution`'s trajectory."
            )
    descent = descent_of(order, descent)
    if isinstance(descent, BFGS):
        raise ValueError(
            "`descent_profile` evaluates one iterate's model, and `BFGS` builds its model from the "
            "iterates before: pass `descent=jaxsens.Newton()`."
        )
    regulator, search = strategies(regulator, search)
    if not isinstance(search, Armijo):
        raise TypeError(
            f"`descent_profile(search=...)` draws Armijo's line: pass a `jaxsens.Armijo`, got {type(search).__name__}."
        )
    gammas = jnp.asarray(gammas)
    lin = linearize(problem, trajectory)
    gains = regulator.gains(problem, trajectory, lin)
    zero = jnp.zeros((), trajectory.xs.dtype)
    iterate = Iterate(trajectory, lin, gains, jnp.array(0), jnp.array(False), zero)
    direction, _ = descent.step(problem, iterate, descent.init(problem, trajectory))
    dh = dh_zeta(lin, direction.z, direction.v)
    h0 = problem.cost_of(trajectory)

    projecting = regulator.projecting(descent, direction, gains)

    def true_cost(gamma):
        return _trial(problem, trajectory, direction, projecting, gamma)[1]

    return DescentProfile(
        gammas=gammas,
        cost=jax.vmap(true_cost)(gammas),
        model=h0 + (gammas - 0.5 * gammas**2) * dh,
        armijo=h0 + search.alpha * gammas * dh,
        dh_zeta=dh,
        curvature=direction.curvature,
    )
