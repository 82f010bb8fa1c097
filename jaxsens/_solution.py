"""Result codes and the `Solution` returned by `jaxsens.pronto`."""

import diffrax
import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Bool, Float, Int

from ._misc import is_concrete
from ._trajectory import Trajectory


# (pyright takes equinox's enumerations for Python enums, which cannot be subclassed, and so types
# the members inherited from diffrax as diffrax's: the lines that pass one say so)
class RESULTS(diffrax.RESULTS):  # pyright: ignore[reportGeneralTypeIssues]
    """diffrax's result codes, extended with the ways a PRONTO solve can end."""

    line_search_failed = (
        "The Armijo line search found no step with sufficient decrease: the descent direction "
        "is inaccurate, or `tol` asks for more than the cost's rounding resolves. In float32, "
        "enable float64 (`jax.config.update('jax_enable_x64', True)`); refine the grid (`ts`) or "
        "raise `substeps`; or loosen `tol`."
    )
    riccati_failed = (
        "The descent direction's Riccati recursion broke down: its control Hessian R dt + B' P B "
        "is not positive definite. Check that the cost is positive definite in u "
        "(`QuadraticCost`'s R; for a cost of your own, d^2 l / du^2 along the trajectory); for a "
        "cost without curvature in some control, pass `descent=jaxsens.FirstOrder(metric='identity')`."
    )
    regulator_failed = (
        "The projection regulator's Riccati recursion broke down: its control Hessian "
        "R_r dt + B' P B is not positive definite. The regulator's R must be positive definite: "
        "pass `regulator=Regulator(Q, R)` with a positive definite R (by default the regulator "
        "takes the cost's weights, so a cost with R not positive definite, or a cost of your own "
        "without curvature in some control, needs one)."
    )
    pronto_max_steps_reached = (
        "PRONTO reached `max_steps` before -Dh.zeta fell below `tol`. The returned trajectory "
        "is feasible; raise `max_steps` to continue, or warm-start from it."
    )
    guess_off_grid = (
        "The guess's grid `guess.ts` is not the problem's `problem.ts` (compared at run time, "
        "where they were traced), so the solve started from a misread guess: pass a Trajectory "
        "on the problem's grid (e.g. `problem.simulate(us)`), or the controls alone."
    )
    infeasible = (
        "The barrier method ended with a constraint violated at a grid point by more than "
        "`Barrier(violation_tol=...)` (`Solution.max_violation`): no feasible trajectory was found "
        "from this guess. The constraints may admit none (check them, and that x0 satisfies "
        "them); otherwise start from a feasible guess, or give the barrier more room "
        "(`Barrier(weight=..., delta=...)` larger, more `stages` or `max_steps`)."
    )
    not_differentiable = (
        "The solve converged, but its implicit derivative does not exist there: the discrete "
        "Lagrangian's Hessian is not positive definite along the solution (a saddle, where a "
        "first-order or BFGS solve can stop; in float32 also a minimum whose curvature rounding "
        "does not resolve), so the tangent LQ problem has no solution. Start from another guess "
        "(a saddle is not a minimum), differentiate in float64, or pass "
        "`adjoint=UnrolledAdjoint()` (the derivative of the iterations taken)."
    )


class Stats(eqx.Module):
    """Per-iteration history of a PRONTO solve. Entry `iterations` of `dh_zeta`, `step`,
    `backtracks` and `curvature` is the last pass's, which took no step (of a converged solve:
    its -Dh.zeta below `tol`, step 0, no trial); the entries after it are padding.

    **Fields:**

    - `iterations`: the number of accepted descent steps.
    - `cost`: `cost[i]` is h(xi_i), the cost of the i-th feasible iterate (`cost[0]` is the
      projected guess); nan after entry `iterations` (compare with `equal_nan=True`).
    - `dh_zeta`: `dh_zeta[i]` is the directional derivative Dh(xi_i).zeta_i (negative).
    - `step`: the Armijo step gamma accepted at iteration i (above 1 where
      `Armijo(max_step=...)` extrapolated; 0 where none was).
    - `backtracks`: how many times gamma was reduced at iteration i.
    - `curvature`: the fraction tau of the Lagrangian's curvature in the model at iteration i:
      1 for Newton's step, 0 for the first-order step (see `Newton`); with `BFGS`, 1 for the
      blocks' step (at the first iteration the blocks are the first-order metric) and 0 where
      the first-order step replaced it. An iteration whose second-order step's line search
      failed records the first-order step taken instead.
    """

    iterations: Int[Array, ""]
    cost: Float[Array, " max_steps+1"]
    dh_zeta: Float[Array, " max_steps"]
    step: Float[Array, " max_steps"]
    backtracks: Int[Array, " max_steps"]
    curvature: Float[Array, " max_steps"]

    @classmethod
    def empty(cls, max_steps: int, dtype) -> "Stats":
        """The history before the first iteration: no iterations, costs nan, the rest zeros
        (with `max_steps=0` the per-iteration records keep one entry of padding)."""
        slots = max(max_steps, 1)
        zeros = jnp.zeros(slots, dtype)
        return cls(
            iterations=jnp.array(0),
            cost=jnp.full(max_steps + 1, jnp.nan, dtype),
            dh_zeta=zeros,
            step=zeros,
            backtracks=jnp.zeros(slots, int),
            curvature=zeros,
        )

    def record(self, i, first_pass, take, cost, dh_zeta, found, curvature) -> "Stats":
        """The history after pass i (the guess's projection where `first_pass`), whose search
        `found` was `take`n or not, at the new `cost`, with its direction's Dh.zeta and tau."""
        record = lambda history, value: history.at[i].set(jnp.where(first_pass, history[i], value))
        return Stats(
            iterations=i + (take & ~first_pass).astype(int),
            cost=self.cost.at[jnp.where(first_pass, 0, i + 1)].set(jnp.where(take, cost, jnp.nan)),
            dh_zeta=record(self.dh_zeta, dh_zeta),
            step=record(self.step, jnp.where(take, found.step, 0.0)),
            backtracks=record(self.backtracks, found.backtracks),
            curvature=record(self.curvature, curvature),
        )


class Solution(eqx.Module):
    """What `jaxsens.pronto` returns.

    **Fields:**

    - `trajectory`: the final iterate, a feasible `Trajectory` of the problem's dynamics;
      except where the guess's own projection failed (`stats.iterations` 0 and `cost` inf,
      with `regulator_failed` or `nonfinite`): then there is no iterate, and it is the guess as
      given (a control guess: x0 held at every grid point).
    - `gains`: the regulator gains K_r(t_k) along `trajectory`, shape (N, m, n), so that
      u = mu + K_r (alpha - x) keeps trajectories near it. They come from the solver's last
      linearization: if it stopped at `max_steps`, they are the gains along the iterate before
      the last (whose projection gave `trajectory`); with `Regulator(projection="descent")`
      they are computed along `trajectory` after the solve. Their derivatives are those of the
      gains along `trajectory`. On a sensitivity-augmented problem (`with_sensitivity`) n counts the
      augmented state (x, dx/dp), and the gains are the augmented regulator's; their first
      columns are not a design for the nominal system: for feedback on the system itself, take
      `tvlqr` along the nominal part (`jaxsens.nominal(problem, trajectory)`), as
      `jaxsens reproduce` does.
    - `cost`: h(trajectory) (inf where there is no iterate, above).
    - `result`: a `RESULTS` code.
    - `stats`: a `Stats` history (of a constrained problem's solve: its last barrier stage's).
    - `violation`: for a problem with constraints, the largest c(t_k, x_k, u_k) over the grid
      points of `trajectory`, floored at 0 (read it as `max_violation`); None without them.
    - `stage_iterations`: for a problem with constraints, the descent iterations of each
      barrier stage (`Barrier`); None without them.

    `converged` is `result == RESULTS.successful`; `status` the name of `result` (which prints
    as its message, an empty one on success: equinox's enumerations carry messages, not names).
    """

    trajectory: Trajectory
    gains: Float[Array, "N m n"]
    cost: Float[Array, ""]
    result: RESULTS
    stats: Stats
    violation: Float[Array, ""] | None = None
    stage_iterations: Int[Array, " stages"] | None = None

    @property
    def max_violation(self) -> Float[Array, ""]:
        """The largest constraint value c over the grid points, 0.0 where every constraint holds
        (measured on the constraints themselves, not on their barrier); 0.0 without constraints."""
        return jnp.zeros_like(self.cost) if self.violation is None else self.violation

    @classmethod
    def like(cls, ts, n: int, m: int, max_steps: int) -> "Solution":
        """A `Solution` of zeros with the structure `pronto` returns for n states and m controls
        on the grid `ts` with `max_steps`: the `like` of `equinox.tree_deserialise_leaves` that
        reads a saved one back, without tracing a solve."""
        ts = jnp.asarray(ts)
        N = ts.shape[0]
        trajectory = Trajectory(ts, jnp.zeros((N, n), ts.dtype), jnp.zeros((N, m), ts.dtype))
        result = RESULTS.successful
        return cls(
            trajectory,
            jnp.zeros((N, m, n), ts.dtype),
            jnp.zeros((), ts.dtype),
            result,  # pyright: ignore[reportArgumentType] (an inherited member: see RESULTS)
            Stats.empty(max_steps, ts.dtype),
        )

    @property
    def converged(self) -> Bool[Array, ""]:
        return self.result == RESULTS.successful

    @property
    def status(self):
        """The name of `result` ("successful", "line_search_failed", "riccati_failed",
        "regulator_failed", "pronto_max_steps_reached", "guess_off_grid", "infeasible",
        "not_differentiable", "nonfinite", else "other"), for a solution outside jit: a `str`, or for a batch of solutions
        (`jax.vmap(pronto)`) a numpy array of them. Inside jit it raises `TypeError`: compare
        `result` with `RESULTS` members there (or use `converged`)."""
        if not is_concrete(self.result):
            raise TypeError(
                "`Solution.status` reads a concrete result, outside `jax.jit` and other "
                "transformations; inside them compare `solution.result == RESULTS.successful` "
                "(or use `solution.converged`)."
            )
        names = np.full(np.shape(np.asarray(self.converged)), "other", dtype=object)
        for name in (
            "successful",
            "line_search_failed",
            "riccati_failed",
            "regulator_failed",
            "pronto_max_steps_reached",
            "guess_off_grid",
            "infeasible",
            "not_differentiable",
            "nonfinite",
        ):
            names[np.asarray(self.result == getattr(RESULTS, name))] = name
        return str(names[()]) if names.ndim == 0 else names
