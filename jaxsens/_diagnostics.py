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

from ._linearize import linearize
from ._misc import is_concrete
from ._pronto import _check_model, _descent, _dh_zeta, _regulator_and_search, _regulator_gains, _trial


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


def descent_profile(problem, trajectory, gammas, *, order=1, metric="cost", hessian="exact",
                    regulator=None, search=None) -> DescentProfile:
    """Evaluate the projected cost and the LQ model along PRONTO's direction from `trajectory`,
    a feasible one (an iterate: `problem.simulate(us)` or a `Solution`'s), where phi(0) = h(xi).

    **Raises:** `ValueError` for an `order` other than 1 or 2, an unknown `hessian` or one other
    than "exact" without `order=2`, for `hessian="bfgs"`, whose model depends on the iterates
    before (pass "exact" or "sampled"), and for a concrete `trajectory` that its controls do
    not produce (the curves would disagree at gamma = 0)."""
    if is_concrete(trajectory):
        fed = problem.simulate(trajectory.us).xs
        if not jnp.allclose(fed, trajectory.xs, rtol=1e-8, atol=1e-8 * float(jnp.max(jnp.abs(fed)))):
            raise ValueError("`trajectory` is not feasible (its controls, simulated from x0, give other "
                             "states): pass `problem.simulate(trajectory.us)` or a `Solution`'s trajectory.")
    if hessian == "bfgs":
        raise ValueError("`descent_profile` evaluates one iterate's model, and `hessian='bfgs'` builds its "
                         "model from the iterates before: pass hessian='exact' or 'sampled'.")
    _check_model(order, hessian)
    regulator, search = _regulator_and_search(regulator, search)
    gammas = jnp.asarray(gammas)
    lin = linearize(problem, trajectory)
    gains = _regulator_gains(problem, trajectory, lin, regulator)
    desc, tau, (W, WP) = _descent(problem, trajectory, lin, order, metric, hessian, gains)
    zv = jnp.concatenate([desc.z[:-1], desc.v], axis=-1)
    curvature = jnp.einsum("ki,kij,kj->", zv, W, zv) + desc.z[-1] @ WP @ desc.z[-1]
    dh = _dh_zeta(lin, desc)
    h0 = problem.cost_of(trajectory)

    def true_cost(gamma):
        return _trial(problem, trajectory, desc, gains, gamma)[1]

    return DescentProfile(
        gammas=gammas, cost=jax.vmap(true_cost)(gammas),
        model=h0 + gammas * dh + 0.5 * gammas**2 * curvature,
        armijo=h0 + search.alpha * gammas * dh, dh_zeta=dh, curvature=tau,
    )
