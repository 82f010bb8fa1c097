"""Closed-loop simulation and the error metric of the paper's evaluations (its Figures 1, 3, 4).

`rollout` applies the tracking law

    U(t) = u*(t) + K(t) (x*(t) - x(t)),

sampled and held at the grid of the nominal trajectory (a digital controller at the grid's
rate), to the dynamics with parameters `params`, which may differ from the nominal ones. It is
pure and vmappable over `params`: `jax.vmap` of it is the friction sweep.
"""

import diffrax
import jax.numpy as jnp
import numpy as np

from ._integrate import RK4, check_solver
from ._jit import jit
from ._misc import TRAJECTORY_STATES, augmented_hint, check_dynamics, floating, is_concrete
from ._projection import closed_loop
from ._trajectory import Trajectory, same_grid


def _check_state_mask(*args, state_mask=None, **kwargs):
    """A `state_mask`, where it is concrete, of 0s and 1s only."""
    if state_mask is not None and is_concrete(state_mask) and not np.all(np.isin(np.asarray(state_mask), (0, 1))):
        raise ValueError(
            f"`state_mask` must hold only 0s and 1s (or booleans), got {np.asarray(state_mask)}; "
            "to scale the gains, scale `gains` itself."
        )


@jit(prepare=_check_state_mask)
def rollout(
    dynamics,
    trajectory: Trajectory,
    gains,
    params,
    *,
    x0=None,
    state_mask=None,
    solver: diffrax.AbstractSolver = RK4(unroll=True),
    substeps: int = 1,
) -> Trajectory:
    """Simulate the tracking law `U = u* + K (x* - x)` about `trajectory`.

    **Arguments:**

    - `dynamics`: `f(t, x, u, params)`.
    - `trajectory`: the nominal `(x*, u*)` and its grid.
    - `gains`: K(t_k), shape (N, m, n); `None` is open loop (the feedforward `u*` alone).
    - `params`: the parameters to simulate with.
    - `x0`: the initial state (default `x*(t_0)`), in the trajectory's floating-point dtype.
    - `state_mask`: a boolean or 0/1 vector (n,) of the states that are fed back (partial-state
      feedback: the gain's other columns are zeroed); a traced one feeds back its nonzero
      entries (a concrete one must hold 0s and 1s only: to scale gains, scale `gains`).
    - `solver`, `substeps`: the integration of each interval (default one step of RK4 with
      its stages unrolled, the faster form for simulation).

    **Returns:** the simulated `Trajectory` (its controls are the ones applied).
    """
    check_solver(solver)
    N, n, m = trajectory.ts.shape[0], trajectory.n, trajectory.m
    if gains is None:
        gains = jnp.zeros((N, m, n), trajectory.xs.dtype)
    if jnp.shape(gains) != (N, m, n):
        hint = augmented_hint(TRAJECTORY_STATES, n, jnp.shape(gains)[-1]) if jnp.ndim(gains) == 3 else ""
        raise ValueError(f"`gains` must have shape (N, m, n) = {(N, m, n)}, got {jnp.shape(gains)}.{hint}")
    if state_mask is not None:
        if jnp.shape(state_mask) != (n,):
            raise ValueError(f"`state_mask` must have shape ({n},), got {jnp.shape(state_mask)}.")
        gains = gains * (jnp.asarray(state_mask) != 0).astype(gains.dtype)
    x0 = jnp.asarray(trajectory.xs[0] if x0 is None else x0, floating(trajectory.xs.dtype))
    if x0.shape != (n,):
        raise ValueError(f"`x0` must have shape ({n},) like the trajectory's states, got {x0.shape}.")
    check_dynamics(dynamics, trajectory.ts[0], x0, trajectory.us[0], params, TRAJECTORY_STATES)
    simulated, _ = closed_loop(
        dynamics, solver, substeps, trajectory.ts, x0, trajectory.xs, trajectory.us, gains, params, state_as_tuple=True
    )
    return simulated


def l2_error(trajectory: Trajectory, reference: Trajectory, states=None):
    """`E = sqrt( integral ||x_states(t) - x*_states(t)||^2 dt )`, by the trapezoidal rule.

    **Arguments:**

    - `trajectory`, `reference`: on the same grid (a batch of trajectories may lead with more
      axes).
    - `states`: the index or indices of the states to compare (default all), e.g. `(0, 1)` for
      position.

    **Raises:** `ValueError` for an index out of range, states of different sizes, or (where
    the grids are concrete) different grids.

    Where E = 0 (the trajectory is the reference), its derivative is taken as 0, the
    subgradient of the norm there, so that the gradient of E^2 is right there (0) instead of
    the nan of sqrt's infinite slope times 0; its second derivative there is not (0): for a
    Hessian of E^2, square the integral yourself.
    """
    n = reference.n
    if trajectory.n != n:
        raise ValueError(f"`trajectory` has {trajectory.n} states and `reference` {n}.")
    if not same_grid(trajectory.ts, reference.ts):
        raise ValueError("`trajectory` and `reference` must be on the same grid (`ts`).")
    err = trajectory.xs - reference.xs
    if states is not None:
        if is_concrete(states):
            index = np.atleast_1d(np.asarray(states))
            if index.ndim != 1 or not np.issubdtype(index.dtype, np.integer) or np.any((index < -n) | (index >= n)):
                raise ValueError(f"`states` must be indices of the {n} states, got {states!r}.")
        err = err[..., jnp.atleast_1d(jnp.asarray(states))]
    squared = jnp.trapezoid(jnp.sum(err**2, axis=-1), trajectory.ts, axis=-1)
    positive = squared > 0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, squared, 1.0)), 0.0)
