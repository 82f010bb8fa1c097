"""Parametric sensitivity augmentation (the paper's Section III, equations (8)-(13)).

The sensitivity S = dx/dp of the trajectory to the parameters p solves the variational equation

    S' = f_x(t, x, u, p) S + f_p(t, x, u, p),   S(T0) = 0,

and the augmented state xbar = [x, vec(S)] has the dynamics fbar = [f; f_x S + f_p]. Its
linearization (the paper's blocks (10)-(13), which hold second derivatives of f) is simply
`jax.jacfwd` of fbar (the discrete one that PRONTO uses takes its S-columns from the known
blocks, `_linearize`), so PRONTO runs unchanged on the augmented problem with the cost
Qbar = blkdiag(Q, W_S), Pbar = blkdiag(P, W_S,T): it trades tracking for a trajectory whose
sensitivity to p is small.

Under a tracking law u = u* + K_k (x*_k - x_k), held over each interval of the grid, the
trajectory's response to p is the closed loop's (`with_sensitivity(..., feedback=K)`): the law
moves the input by V_k = dU/dp = -K_k S(t_k) over interval k, and

    S' = f_x S + f_u V_k + f_p   (a map: S_{k+1} = (F_x - F_u K_k) S_k + F_p).

S has shape (n, k), S[i, j] = dx_i / dp_j, with p the chosen part of the parameter pytree
flattened in `jax.flatten_util.ravel_pytree` order, and vec(S) = S.reshape(-1) (row-major).
"""

from collections.abc import Callable
from typing import Any

import equinox as eqx
import jax
import jax.extend as jex
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from ._constraints import OnNominalStates
from ._cost import AbstractCost, QuadraticCost
from ._integrate import DiscreteMap, SampledData, first_argument
from ._misc import check_positive_semidefinite, check_square, is_concrete, keys_of, warn
from ._problem import Problem
from ._scalarize import Scalarized
from ._trajectory import Trajectory


def _check_wrt(wrt):
    if wrt is not None and not callable(wrt):
        raise TypeError(
            f"`wrt` must be None (all of `params`) or a function selecting parameters from "
            f"`params`, e.g. `lambda p: p['b']`; got {type(wrt).__name__} {wrt!r}."
        )


WHOLE_LEAVES = (
    "`wrt` must select whole leaves of `params` (e.g. `lambda p: p.mu`, `lambda p: (p['a'], "
    "p['b'])` or a dict of them), each once, not compute new values from them nor index into an "
    "array (`p['drag'][1]`): to differentiate by one component of an array, make it a leaf of its own."
)


def _selected(params, wrt) -> tuple[int, ...]:
    """The positions, among `jax.tree.leaves(params)`, of the leaves that `wrt` selects, in the
    order of `wrt(params)`'s leaves (found by calling `wrt` on markers in their places)."""
    _check_wrt(wrt)
    leaves, treedef = jax.tree.flatten(params)
    if wrt is None:
        return tuple(range(len(leaves)))
    try:
        chosen = jax.tree.leaves(wrt(params))
    except Exception as e:
        e.add_note(
            f"(jaxsens called `wrt(params)` with the problem's params, a {type(params).__name__}{keys_of(params)}.)"
        )
        raise
    markers = [object() for _ in leaves]
    try:
        picked = jax.tree.leaves(wrt(jax.tree.unflatten(treedef, markers)))
    except Exception as e:  # it computed with a leaf
        raise ValueError(WHOLE_LEAVES) from e
    position = {id(marker): i for i, marker in enumerate(markers)}
    if not all(id(leaf) in position for leaf in picked) or len({id(leaf) for leaf in picked}) < len(picked):
        raise ValueError(WHOLE_LEAVES)
    positions = tuple(position[id(leaf)] for leaf in picked)
    if len(chosen) != len(positions) or any(leaf is not leaves[i] for leaf, i in zip(chosen, positions)):
        raise ValueError(
            "`wrt` must select parameters by where they are, not by their values (as a filter "
            "like `eqx.filter(p, eqx.is_inexact_array)` does): name them, e.g. "
            "`lambda p: (p['a'], p['b'])`."
        )
    return positions


class SelectedLeaves(eqx.Module):
    """A `wrt` as the positions of the leaves it selects (`_selected`), which `with_sensitivity`
    stores instead of the function: equal for equal selections, so that a solve compiled for
    one `wrt` serves another that selects the same parameters (a lambda written in a function
    that builds the problem is a new object, and would compile anew, at each call)."""

    positions: tuple[int, ...] = eqx.field(static=True)
    structure: Any = eqx.field(static=True)  # a `jax.tree_util.PyTreeDef`

    def __call__(self, params):
        leaves, structure = jax.tree.flatten(params)
        if structure != self.structure:
            raise ValueError(
                f"these parameters are not of the structure that the sensitivity's `wrt` selected "
                f"from: got {structure}, expected {self.structure}; call `with_sensitivity` "
                f"again on the problem with these parameters."
            )
        return tuple(leaves[i] for i in self.positions)


def _parameter_split(params, wrt):
    """The flat vector of the chosen parameters, and the map back to a full parameter pytree."""
    positions = _selected(params, wrt)
    leaves, treedef = jax.tree.flatten(params)
    chosen = [leaves[i] for i in positions]
    if not chosen:
        raise ValueError(
            "the sensitivity has no parameters to differentiate by: `params` (or what `wrt` "
            "selects) has no leaves; give the problem `params`, or a `wrt` that selects some."
        )
    if not all(jnp.issubdtype(jnp.result_type(leaf), jnp.inexact) for leaf in chosen):
        raise ValueError(
            "the parameters of the sensitivity (all of `params`, or those `wrt` selects) must "
            "be floating point, e.g. `2.0` rather than `2`; select the others out with `wrt`."
        )
    flat, unravel = ravel_pytree(chosen)
    return flat, lambda v: _with_leaves(treedef, leaves, positions, unravel(v))


def _with_leaves(treedef, leaves, positions, values):
    """The pytree of `leaves` with those at `positions` replaced by `values`."""
    new = list(leaves)
    for i, value in zip(positions, values):
        new[i] = value
    return jax.tree.unflatten(treedef, new)


def sensitivity_size(params, wrt=None) -> int:
    """k, the number of parameters that `augment_sensitivity(..., wrt)` differentiates by."""
    return _parameter_split(params, wrt)[0].shape[0]


def _augmented(dynamics) -> "AugmentedDynamics | ClosedLoopSensitivity | None":
    """`dynamics` if it is a sensitivity augmentation (`augment_sensitivity`'s or the closed
    loop's), or what a `scalarize` of it (which computes the same values) wraps; None otherwise."""
    while isinstance(dynamics, Scalarized | DiscreteMap):
        dynamics = dynamics.fn if isinstance(dynamics, Scalarized) else dynamics.step
    return dynamics if isinstance(dynamics, AugmentedDynamics | ClosedLoopSensitivity) else None


def augmented_parameter_count(dynamics, params) -> int | None:
    """k, if `dynamics` is `augment_sensitivity`'s (`_augmented`): the linearization then knows
    its blocks (`_linearize`). None otherwise, the closed loop's included (its S-columns hold
    the gains)."""
    augmented = _augmented(dynamics)
    return sensitivity_size(params, augmented.wrt) if isinstance(augmented, AugmentedDynamics) else None


def _depends_on(fn, *args) -> list[bool]:
    """For each argument (an array) of `fn`, whether `fn`'s outputs depend on it: a path of
    operations from it to an output in `fn`'s jaxpr (`_sources`)."""
    jaxpr = jax.make_jaxpr(fn)(*args).jaxpr
    used = set().union(*_sources(jaxpr, [{i} for i in range(len(jaxpr.invars))]))
    return [i in used for i in range(len(jaxpr.invars))]


def _sources(jaxpr, inputs: list[set]) -> list[set]:
    """The inputs each output of `jaxpr` depends on, given those of each of its inputs. An
    operation that calls a program on its own inputs (a jit, as `scalarize` makes, a
    `custom_jvp` function) is followed inside; one that holds programs of another signature
    (a loop, a `cond`) counts every input for every output, so an input found unused is."""
    reach = dict(zip(jaxpr.invars, inputs))

    def of(v):
        return set() if isinstance(v, jex.core.Literal) else reach.get(v, set())

    for eqn in jaxpr.eqns:
        given = [of(v) for v in eqn.invars]
        called = [
            p.jaxpr if isinstance(p, jex.core.ClosedJaxpr) else p
            for p in eqn.params.values()
            if isinstance(p, (jex.core.ClosedJaxpr, jex.core.Jaxpr))
        ]
        called = [c for c in called if len(c.invars) == len(given) and len(c.outvars) == len(eqn.outvars)]
        outputs = _sources(called[0], given) if called else [set().union(*given)] * len(eqn.outvars)
        reach.update(zip(eqn.outvars, outputs))
    return [of(v) for v in jaxpr.outvars]


def warn_unused_parameters(problem: Problem, m: int):
    """Warn if `problem`'s dynamics are `augment_sensitivity`'s and the nominal dynamics do not
    depend on a parameter they are differentiated by: its columns of S are zero on every
    trajectory, so they only enlarge the state (`pronto` calls this with m controls)."""
    augmented = _augmented(problem.dynamics)
    if augmented is None:
        return
    leaves, treedef = jax.tree.flatten(problem.params)
    chosen = _selected(problem.params, augmented.wrt)
    traced = sorted(set(chosen) | {i for i, leaf in enumerate(leaves) if eqx.is_array(leaf)})

    def dynamics(t, x, u, *values):
        return augmented.dynamics(t, x, u, _with_leaves(treedef, leaves, traced, values))

    n = problem.n // (sensitivity_size(problem.params, augmented.wrt) + 1)
    spec = lambda a: jax.ShapeDtypeStruct(jnp.shape(a), jnp.result_type(a))
    t, x = spec(first_argument(problem.dynamics, problem.ts[0])), spec(problem.x0[:n])
    u = jax.ShapeDtypeStruct((m,), x.dtype)
    used = dict(zip(traced, _depends_on(dynamics, t, x, u, *(spec(leaves[i]) for i in traced))[3:]))
    paths = [jax.tree_util.keystr(path) for path, _ in jax.tree_util.tree_flatten_with_path(problem.params)[0]]
    unused = [f"params{paths[i]}" for i in chosen if not used[i]]
    if unused:
        kept = ", ".join(f"p{paths[i]}" for i in chosen if used[i])
        fix = f", e.g. `wrt=lambda p: ({kept},)`" if kept else ""
        warn(
            f"the dynamics do not depend on {', '.join(unused)}, which the sensitivity differentiates "
            f"by (`wrt`): the sensitivity to each is zero on every trajectory, so its weight has no "
            f"effect and its part of S only enlarges the state; pass a `wrt` without it{fix}."
        )


def augment_sensitivity(dynamics, wrt=None) -> "AugmentedDynamics | DiscreteMap":
    """The sensitivity-augmented dynamics fbar(t, xbar, u, params) (see the module docstring).

    **Arguments:**

    - `dynamics`: `f(t, x, u, params) -> x'`.
    - `wrt`: which parameters: `None` for all leaves of `params`, or a function selecting part
      of the pytree (e.g. `lambda p: p.mu`, or a tuple or dict of parts): whole leaves, so one
      component of an array parameter needs a leaf of its own; p is their flattening, in
      `jax.tree.leaves(wrt(params))` order. `pronto` warns of a leaf that the dynamics never
      use (its sensitivity is zero). The function is part of the compiled program: a new one
      (a lambda written in a function called again) compiles the solve anew, unless it comes
      through `with_sensitivity`, which keeps only the leaves it selects.

    The dynamics must be smooth (twice continuously differentiable in x, u and p): fbar holds
    f_x, so a kink in f (as |v| in a drag v |v|) is a jump in fbar, and PRONTO's steps on it can
    stall; smooth it (v sqrt(v^2 + eps)).

    For a `DiscreteMap` x_{k+1} = F(k, x, u, params) the augmentation is the map's own,
    S_{k+1} = F_x S_k + F_p (the same form), returned as a `DiscreteMap`.

    **Returns:** `fbar(t, xbar, u, params)`, with xbar = concatenate([x, S.reshape(-1)]).
    Each column of f_x S + f_p is one forward-mode product (`jax.jvp`), so f_x is never formed.
    """
    _check_wrt(wrt)
    if isinstance(dynamics, DiscreteMap):  # S_{k+1} = F_x S_k + F_p: the same form
        return DiscreteMap(AugmentedDynamics(dynamics.step, wrt))
    return AugmentedDynamics(dynamics, wrt)


class AugmentedDynamics(eqx.Module):
    """fbar = [f; f_x S + f_p] (see `augment_sensitivity`). Two augmentations of the same
    `dynamics` by the same `wrt` are equal, so a compiled solve built with one serves the other
    (`with_sensitivity` stores `wrt` as `SelectedLeaves`: then any two that select the same
    parameters)."""

    dynamics: Callable
    wrt: Callable | None

    def __call__(self, t, xbar, u, params):
        return _sensitivity_rhs(self.dynamics, self.wrt, t, xbar, u, None, params)


def _split(xbar, k):
    """x and S (n, k) from the augmented state [x, vec(S)]."""
    n = xbar.shape[0] // (k + 1)
    return xbar[:n], xbar[n:].reshape(n, k)


def _sensitivity_rhs(dynamics, wrt, t, xbar, u, V, params):
    """[f; f_x S + f_u V + f_p] at xbar = [x, vec(S)] (V, dU/dp of shape (m, k), None for the
    open loop's zero): each column one forward-mode product (`jax.jvp`), f_x never formed."""
    p, full = _parameter_split(params, wrt)
    k = p.shape[0]
    x, S = _split(xbar, k)

    def f(x, u, p):
        try:
            return dynamics(t, x, u, full(p))
        except Exception as e:
            e.add_note(
                f"(inside `augment_sensitivity`, which called `dynamics` with the nominal state, x "
                f"of shape {x.shape}, of the augmented state [x, vec(S)] of shape {xbar.shape}.)"
            )
            raise

    E = jnp.eye(k, dtype=p.dtype)
    if V is None:
        tangent = lambda s, e: jax.jvp(lambda x, p: f(x, u, p), (x, p), (s, e))
        dx, dS = jax.vmap(tangent, in_axes=(1, 0), out_axes=(None, 1))(S, E)
    else:
        tangent = lambda s, v, e: jax.jvp(f, (x, u, p), (s, v, e))
        dx, dS = jax.vmap(tangent, in_axes=(1, 1, 0), out_axes=(None, 1))(S, V, E)
    return jnp.concatenate([dx, dS.reshape(-1)])


def interval_index(ts, t):
    """The grid interval [ts[i], ts[i+1]) that holds t (the first or last one beyond the grid)."""
    return jnp.clip(jnp.searchsorted(ts, t, side="right") - 1, 0, ts.shape[0] - 2)


class TrackingGains(eqx.Module):
    """The gains K_k, shape (N, m, n), of a tracking law u = u* + K_k (x*_k - x_k) on the grid ts."""

    gains: jax.Array
    ts: jax.Array

    def input_sensitivity(self, i, xbar):
        """V = dU/dp = -K_i S, shape (m, k), at the augmented state xbar = [x, vec(S)]."""
        n = self.gains.shape[2]
        return -self.gains[i] @ _split(xbar, xbar.shape[0] // n - 1)[1]


class ClosedLoopSensitivity(SampledData):
    """fbar under the tracking law u = u* + K_k (x*_k - x_k) held over each interval (see the
    module docstring): over interval k the law moves the input by V_k = -K_k S(t_k), so

        S' = f_x S + f_u V_k + f_p;  for a map (`discrete`), S_{k+1} = (F_x - F_u K_k) S_k + F_p.

    `interval_flow` holds V_k at the interval's start (`hold`); a direct call with a control u
    takes V = -K_i S(t), i the interval of t: the law sampled continuously (what
    `Newton(hessian="sampled")` and `ContinuousFirstOrder` see of it, to O(dt))."""

    dynamics: Callable
    wrt: Callable | None
    feedback: TrackingGains
    discrete: bool = eqx.field(static=True)

    def hold(self, k, x, u):
        return u, k, x  # the control, and the interval and state whose S the law holds

    def __call__(self, t, xbar, u, params):
        if isinstance(u, tuple):  # held by `interval_flow`: V_k from S(t_k)
            u, i, xbar_i = u
        else:
            i, xbar_i = (t if self.discrete else interval_index(self.feedback.ts, t)), xbar
        V = self.feedback.input_sensitivity(i, xbar_i)
        return _sensitivity_rhs(self.dynamics, self.wrt, t, xbar, u, V, params)


class SensitivityCost(AbstractCost):
    """A cost on the augmented state: the base cost on x plus 1/2 s' W_S s (s = vec(S)), and
    under a tracking law (`feedback`, its `TrackingGains`) 1/2 v' W_U v on the input
    sensitivity v = vec(V), `V = dU/dp = -K_i S`:

        lbar(t, xbar, u) = l(t, x, u) + 1/2 s' W_S s + 1/2 v' W_U v,   mbar(xbar) = m(x) + 1/2 s' W_S,T s.

    V is taken at the state where the running cost is evaluated, with the gain K_i of its
    interval: in a discrete problem at x_k, exactly the input the law applies; in a continuous
    one along the interval, where the held law applies `-K_i S(t_i)` (the two differ by O(dt)).
    """

    base: AbstractCost
    weight: jax.Array
    terminal_weight: jax.Array
    n: int = eqx.field(static=True)
    feedback: TrackingGains | None = None
    input_weight: jax.Array | None = None

    @property
    def convex(self):
        """As convex as the base cost (the sensitivity weights are semidefinite)."""
        return self.base.convex

    def sensitivity(self, xbar):
        return xbar[self.n :]

    def running(self, t, xbar, u):
        s = self.sensitivity(xbar)
        cost = self.base.running(t, xbar[: self.n], u) + 0.5 * s @ self.weight @ s
        if self.input_weight is None or self.feedback is None:
            return cost
        v = self.feedback.input_sensitivity(interval_index(self.feedback.ts, t), xbar).reshape(-1)
        return cost + 0.5 * v @ self.input_weight @ v

    def terminal(self, xbar):
        s = self.sensitivity(xbar)
        return self.base.terminal(xbar[: self.n]) + 0.5 * s @ self.terminal_weight @ s


def _weight(name, w, size, dtype):
    """A sensitivity weight as an (n k, n k) matrix: a scalar times the identity, a vector on the
    diagonal, or the matrix itself."""
    w = jnp.asarray(w, dtype)
    if w.ndim == 0 and is_concrete(w) and not w >= 0:
        raise ValueError(f"`{name}` as a scalar (times the identity) must be non-negative, got {float(w)}.")
    if w.ndim == 1 and w.shape[0] != size:
        raise ValueError(
            f"`{name}` as a vector is the diagonal of W_S on vec(S): it must have n k = {size} "
            f"entries, got {w.shape[0]}."
        )
    w = w * jnp.eye(size, dtype=dtype) if w.ndim == 0 else jnp.diag(w) if w.ndim == 1 else w
    check_square(name, w, size)
    check_positive_semidefinite(name, w)
    return w


def _tracking_gains(problem: Problem, feedback) -> TrackingGains:
    """`feedback` (gains, or an object with `.gains`) as the `TrackingGains` on `problem`'s grid."""
    try:
        gains = jnp.asarray(getattr(feedback, "gains", feedback))
    except TypeError as e:
        raise TypeError(
            f"`feedback` must be the gains K of shape (N, m, n) that the tracking law will use, "
            f"fixed during the optimization (for example `tvlqr(problem.dynamics, trajectory, Q, R, "
            f"params=problem.params)` along a nominal trajectory), got {type(feedback).__name__}."
        ) from e
    N, n = problem.ts.shape[0], problem.n
    if gains.ndim != 3 or gains.shape[0] != N or gains.shape[2] != n:
        raise ValueError(
            f"`feedback` must be the tracking law's gains, shape (N, m, n) = ({N}, m, {n}) on the "
            f"problem's grid and nominal state, got shape {gains.shape}."
        )
    if isinstance(problem.cost, QuadraticCost) and problem.cost.R.shape[0] != gains.shape[1]:
        raise ValueError(
            f"`feedback` has gains for {gains.shape[1]} controls but the cost's R is "
            f"{problem.cost.R.shape}: give gains of shape ({N}, {problem.cost.R.shape[0]}, {n})."
        )
    if is_concrete(gains) and not np.all(np.isfinite(np.asarray(gains))):
        raise ValueError("`feedback` holds non-finite gains.")
    return TrackingGains(gains.astype(problem.x0.dtype), problem.ts)


def with_sensitivity(
    problem: Problem, weight, terminal_weight=None, wrt=None, *, feedback=None, input_weight=None, tighten=None
) -> Problem:
    """The sensitivity-augmented problem (the paper's equation (16)), open loop or under the
    tracking law that will run.

    **Arguments:**

    - `problem`: the nominal `Problem` (continuous or discrete form).
    - `weight`: W_S on vec(S): a scalar (times the identity), a vector of n k (its diagonal:
      entry i k + j weighs dx_i / dp_j) or an (n k, n k) matrix. It may be traced (a value
      of your `jax.grad`, to tune it through `pronto`).
    - `terminal_weight`: W_S,T likewise (default 0).
    - `wrt`: which parameters (see `augment_sensitivity`), kept as the positions of the leaves
      it selects (`SelectedLeaves`): another function selecting the same ones, as the same
      lambda written in a function called again, reuses the compiled solve.
    - `feedback`: the gains K_k, shape (N, m, n), of the law `u_k = u*_k + K_k (x*_k - x_k)`
      held over each interval (as `rollout` applies it), fixed during the optimization: for
      example `tvlqr(...)` along a nominal trajectory. S is then the closed loop's,
      `S' = f_x S - f_u K_k S(t_k) + f_p` (a map: `S_{k+1} = (F_x - F_u K_k) S_k + F_p`), the
      response to p of the trajectory as it will be tracked. Default: the open loop's,
      `S' = f_x S + f_p` (the controls replayed).
    - `input_weight`: W_U on vec(V), the input sensitivity `V = dU/dp = -K S` (m k entries:
      the actuator effort the law spends on a parameter error), as `weight`; it needs
      `feedback` (without feedback dU/dp = 0).
    - `tighten`: robust constraints over a parameter range |dp_j| <= `tighten`_j (a scalar or
      a vector of k): each of the problem's constraints c(t, x, u) <= 0 becomes
      `c + |c_x S| tighten <= 0`, so that the first-order-moved trajectory x + S dp stays
      feasible for every dp in the range (exactly so where x is affine in p). Default: the
      constraints as they are, on the nominal states.

    **Returns:** a `Problem` on xbar = [x, vec(S)] with x0 padded by S(T0) = 0, the dynamics
    `augment_sensitivity(problem.dynamics, wrt)` (under `feedback`, the closed loop's), a
    `SensitivityCost`, and the problem's constraints imposed on x (not on S), tightened by
    `tighten`.

    **Raises:** `ValueError` if the problem has no parameters, a concrete weight is negative
    (a scalar), of the wrong size or not positive semidefinite, `feedback` is not of shape
    (N, m, n) on the problem's grid, `input_weight` comes without `feedback`, or `tighten` is
    negative, of the wrong size or given for a problem without constraints; `TypeError`
    for a `wrt` that is not a function selecting leaves of the parameters, or a `feedback`
    that is not an array of gains.
    """
    k = sensitivity_size(problem.params, wrt)
    wrt = SelectedLeaves(_selected(problem.params, wrt), jax.tree.structure(problem.params))
    n = problem.n
    dtype = problem.x0.dtype
    terminal_weight = 0.0 if terminal_weight is None else terminal_weight
    if input_weight is not None and feedback is None:
        raise ValueError(
            "`input_weight` weighs the input sensitivity dU/dp = -K S of a tracking law: pass the "
            "law's gains as `feedback` (open loop, dU/dp = 0)."
        )
    gains = None if feedback is None else _tracking_gains(problem, feedback)
    m = 0 if gains is None else gains.gains.shape[1]
    if gains is None:
        dynamics = augment_sensitivity(problem.dynamics, wrt)
    elif problem.discrete:
        dynamics = DiscreteMap(ClosedLoopSensitivity(problem.dynamics.step, wrt, gains, discrete=True))
    else:
        dynamics = ClosedLoopSensitivity(problem.dynamics, wrt, gains, discrete=False)
    cost = SensitivityCost(
        base=problem.cost,
        weight=_weight("weight", weight, n * k, dtype),
        terminal_weight=_weight("terminal_weight", terminal_weight, n * k, dtype),
        n=n,
        feedback=gains,
        input_weight=None if input_weight is None else _weight("input_weight", input_weight, m * k, dtype),
    )
    spread = None if tighten is None else _spread(problem, tighten, k, dtype)
    augmented = Problem(
        dynamics,
        cost,
        jnp.concatenate([problem.x0, jnp.zeros(n * k, dtype)]),
        problem.ts,
        problem.params,
        solver=problem.solver,
        substeps=problem.substeps,
        constraints=[OnNominalStates(c, n, spread) for c in problem.constraints],
    )
    return eqx.tree_at(lambda p: p.params, augmented, problem.params)  # constant ones stay constant


def _spread(problem: Problem, tighten, k: int, dtype):
    """`with_sensitivity`'s `tighten` as the (k,) parameter range, checked."""
    if not problem.constraints:
        raise ValueError(
            "`tighten` tightens the problem's constraints, and it has none: pass `constraints=` to `Problem`."
        )
    spread = jnp.asarray(tighten, dtype)
    spread = jnp.broadcast_to(spread, (k,)) if spread.ndim == 0 else spread
    if spread.shape != (k,):
        raise ValueError(
            f"`tighten` must be a scalar or a vector of the {k} parameters `wrt` selects (a range per "
            f"parameter), got shape {spread.shape}."
        )
    if is_concrete(spread) and (np.asarray(spread) < 0).any():
        raise ValueError(f"`tighten` is a range |dp_j| <= tighten_j and must be >= 0, got {np.asarray(spread)}.")
    return spread


def nominal(problem: Problem, trajectory: Trajectory) -> Trajectory:
    """The nominal part (x, u) of a `trajectory` of the sensitivity-augmented `problem`
    (`with_sensitivity`'s): its first n states, n the nominal problem's, as `rollout`, `tvlqr`
    and `l2_error` take it with the nominal dynamics.

    **Raises:** `TypeError` if `problem`'s cost is not a `SensitivityCost`; `ValueError` if
    `trajectory` does not have its states."""
    if not isinstance(problem.cost, SensitivityCost):
        raise TypeError(
            "`problem` must be a sensitivity-augmented problem (`with_sensitivity(...)`), "
            f"whose cost is a `SensitivityCost`; got a cost {type(problem.cost).__name__}."
        )
    if trajectory.n != problem.n:
        raise ValueError(f"`trajectory` must have the problem's {problem.n} states [x, vec(S)], got {trajectory.n}.")
    return Trajectory(trajectory.ts, trajectory.xs[..., : problem.cost.n], trajectory.us)
