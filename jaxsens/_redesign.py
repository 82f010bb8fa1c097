"""Closed-loop sensitivity under gains designed along the trajectory being optimized.

`with_sensitivity(..., feedback=K)` holds the tracking gains fixed. When the gains that will run
are designed along the optimized trajectory itself (TV-LQR about it), they change with it; the
consistent pair is a fixed point

    K_{j+1} = design(x*_j),   x*_j = argmin of the closed-loop problem under K_j,

which `redesign` iterates from the gains designed along a guess. The derivative of the design
with respect to the trajectory (through its Riccati recursion) is neglected: each round solves a
problem with fixed gains, so every round's PRONTO keeps its guarantees, and the outer iteration
stops where the gains stop changing.
"""

from collections.abc import Callable

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from ._problem import Problem
from ._pronto import pronto
from ._sensitivity import nominal, with_sensitivity
from ._solution import Solution
from ._trajectory import Trajectory


class Redesigned(eqx.Module):
    """What `redesign` returns.

    - `solution`: the last round's `Solution` of the closed-loop problem.
    - `problem`: that problem (`with_sensitivity(..., feedback=gains)`).
    - `gains`: the gains of the last round, designed along the round before's optimum.
    - `gain_change`: per round, max |K_{j+1} - K_j| / max |K_j|.
    - `iterations`: per round, PRONTO's iterations.
    - `converged`: whether the last change is below `rtol` and the last solve succeeded.
    """

    solution: Solution
    problem: Problem
    gains: jnp.ndarray
    gain_change: list
    iterations: list
    converged: bool


def redesign(
    problem: Problem,
    weight,
    design: Callable[[Trajectory], jnp.ndarray],
    guess,
    *,
    wrt=None,
    input_weight=None,
    rounds: int = 10,
    rtol: float = 1e-6,
    progress: Callable[[str], None] | None = None,
    **options,
) -> Redesigned:
    """Solve the closed-loop sensitivity problem with gains redesigned along its optimum (see
    the module docstring), round after round until the gains change by at most `rtol`.

    **Arguments:**

    - `problem`, `weight`, `wrt`, `input_weight`: as for `with_sensitivity`.
    - `design`: the gains of a nominal trajectory, `design(trajectory) -> K` of shape (N, m, n),
      e.g. `lambda tr: tvlqr(problem.dynamics, tr, Q, R, params=problem.params)`.
    - `guess`: controls (N, m) or a `Trajectory` of `problem`: the first gains are designed
      along its rollout, and each round starts from the previous optimum's controls.
    - `rounds`: at most this many solves.
    - `rtol`: the gains' relative change, max |K_{j+1} - K_j| / max |K_j|, to stop at.
    - `progress`: called with one line per round (e.g. `print`).
    - `options`: passed to every `pronto` (`order`, `descent`, `max_steps`, ...).

    **Returns:** a `Redesigned`.

    **Raises:** `ValueError` for `rounds` < 1 or a negative `rtol`.
    """
    if not isinstance(rounds, int) or rounds < 1:
        raise ValueError(f"`rounds` must be a positive int, got {rounds!r}.")
    if not rtol >= 0:
        raise ValueError(f"`rtol` must be >= 0, got {rtol!r}.")
    us = guess.us if isinstance(guess, Trajectory) else jnp.asarray(guess)
    gains = design(problem.simulate(us))
    changes, iterations = [], []
    while True:
        closed = with_sensitivity(problem, weight, wrt=wrt, feedback=gains, input_weight=input_weight)
        solution = pronto(closed, closed.simulate(us), **{"throw": False, **options})
        us = solution.trajectory.us
        iterations.append(int(solution.stats.iterations))
        redesigned = design(nominal(closed, solution.trajectory))
        change = float(jnp.max(jnp.abs(redesigned - gains)) / jnp.max(jnp.abs(gains)))
        changes.append(change)
        if progress is not None:
            progress(
                f"round {len(changes)}: {iterations[-1]} iterations, cost {float(solution.cost):.6g}, "
                f"gains change {change:.1e}"
            )
        done = change <= rtol or len(changes) == rounds
        if done:
            succeeded = bool(np.asarray(solution.converged))
            return Redesigned(solution, closed, gains, changes, iterations, change <= rtol and succeeded)
        gains = redesigned
