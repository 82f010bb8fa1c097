"""Linearization of the discretized problem along a trajectory, by automatic differentiation.

With (x_{k+1}, c_k) = Phi_k(x_k, u_k) the interval map (see `_integrate`), the perturbation
zeta = (z, v) of a trajectory obeys the exact discrete linearization

    z_{k+1} = A_k z_k + B_k v_k,   A_k = d x_{k+1} / d x_k,   B_k = d x_{k+1} / d u_k,

and the cost's derivative is Dh(xi).zeta = sum_k (q_k' z_k + r_k' v_k) + p' z_{N-1} with
q_k = dc_k/dx_k, r_k = dc_k/du_k, p = grad m(x_{N-1}). All of these come from one `jax.jacfwd`
of Phi_k per interval, vmapped over the grid.

For a sensitivity-augmented problem (`with_sensitivity`: state xbar = [x, s], s = vec(S),
S = dx/dp (n, k)) most of that Jacobian is known. A Runge-Kutta method applied to
S' = f_x S + f_p integrates S by its own variational equation (Runge-Kutta methods commute
with linearization): each stage is S_i = X_i S_k + (terms without S_k), X_i = dx_i/dx_k the
same stage's derivative for x, so S_{k+1} = A_k S_k + (terms without S_k) and

    Abar_k = [[A_k, 0], [d s_{k+1}/d x_k, A_k (x) I_k]]

(the paper's blocks (10)-(13); (x) the Kronecker product, for row-major vec), B_k and
d s_{k+1}/d x_k as in general. The s-part of q_k is dc_k/ds_k = sum_i w_i (X_i (x) I_k)' l_s(i)
= vec(sum_i w_i X_i' L_S(i)), with L_S(i) the stage's l_s reshaped to (n, k) and w_i the
quadrature's stage weights (the step included): the x-derivative of the quadrature of
stop_gradient(L_S)' x, which the same Jacobian carries as k more outputs. So `jax.jacfwd`
runs along the n + m directions of (x_k, u_k) instead of n (k + 1) + m: on the vehicle's
sensitivity problem 11 instead of 19, and a linearization takes 19.1 instead of 23.7 ms, to
the same values up to rounding. Derivatives of it taken
from outside (through the solver's iterations, `UnrolledAdjoint`) are those of the full
`jax.jacfwd`, by a custom JVP rule: the quadrature's stop_gradient would stop them too.

The quadratic models of PRONTO's descent LQ problem (`docs/method.md`) are weights W_k on
(z_k, v_k) and W_P on z_{N-1}:

- `"identity"`: W_k = dt_k I, W_P = I;
- `"cost"`: W_k = dt_k d^2 l / d(x, u)^2 at (t_k, x_k, u_k), W_P = d^2 m / dx^2 (for the
  paper's quadratic cost, (Q dt_k, R dt_k) and P: the model of its equation (3)), each
  shifted to semidefinite where it is not (`semidefinite`), unless the cost is `convex`;
- second order: the Hessian of the Lagrangian with the discrete costate of the projection's
  closed loop (see `costate`), either `"exact"`: W_k = d^2/d(x, u)^2 [c_k +
  lambda_{k+1}' Phi_k], the discrete problem's own (the LQ step is then exactly Newton's step),
  or `"sampled"`: W_k = dt_k d^2/d(x, u)^2 [l + lambda_{k+1}' f] at (t_k, x_k, u_k), continuous
  PRONTO's Hessian of l + lambda' f sampled at the nodes, which differs from the exact one by
  O(dt) and needs no second derivatives through the Runge-Kutta stages. Its steps are not the
  discrete problem's Newton steps, so they converge only linearly; on the vehicle
  (`benchmarks/orders.py`) they also cost about as much per iteration as the exact ones.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, Float

from ._integrate import interval_flow
from ._linalg import mul
from ._problem import Problem
from ._sensitivity import augmented_parameter_count
from ._trajectory import Trajectory


class Linearization(eqx.Module):
    """The discrete linearization of a problem along a trajectory (see the module docstring)."""

    A: Float[Array, "K n n"]
    B: Float[Array, "K n m"]
    q: Float[Array, "K n"]
    r: Float[Array, "K m"]
    p: Float[Array, " n"]


def _joint(problem: Problem, n: int):
    """Phi_k as a function of the stacked (x, u), returning the stacked (x_{k+1}, c_k)."""

    def phi(k, xu):
        x_next, c = problem.interval(k, xu[:n], xu[n:])
        return jnp.concatenate([x_next, c[None]])

    return phi


def stacked(trajectory: Trajectory) -> Float[Array, "K n+m"]:
    """(x_k, u_k) stacked for each interval k = 0 .. N-2: the variables of interval k's terms."""
    return jnp.concatenate([trajectory.xs[:-1], trajectory.us[:-1]], axis=-1)


def discrete_lagrangian(problem: Problem, n: int):
    """(k, xu, lambda_{k+1}) -> (c_k + lambda_{k+1}' x_{k+1}, x_{k+1}): interval k's term of the
    discrete Lagrangian, with the next state as auxiliary output."""

    def lagrangian(k, xu, lam_next):
        x_next, c = problem.interval(k, xu[:n], xu[n:])
        return c + lam_next @ x_next, x_next

    return lagrangian


def linearize(problem: Problem, trajectory: Trajectory) -> Linearization:
    """A_k, B_k and the cost gradients along `trajectory`, from `jax.jacfwd` of Phi_k (for a
    sensitivity-augmented problem, along (x_k, u_k) only: see the module docstring)."""
    k = augmented_parameter_count(problem.dynamics, problem.params)
    if k is None:
        return jacobian_linearization(problem, trajectory)
    return _augmented_linearization(problem, trajectory, k=k)


def jacobian_linearization(problem: Problem, trajectory: Trajectory) -> Linearization:
    """A_k, B_k and the cost gradients along `trajectory`: `jax.jacfwd` of Phi_k along every
    direction of (x_k, u_k), whatever the dynamics."""
    n = trajectory.n
    phi = _joint(problem, n)
    k = jnp.arange(trajectory.ts.shape[0] - 1)
    J = jax.vmap(jax.jacfwd(phi, argnums=1))(k, stacked(trajectory))
    p = jax.grad(problem.cost.terminal)(trajectory.xs[-1])
    return Linearization(A=J[:, :n, :n], B=J[:, :n, n:], q=J[:, n, :n], r=J[:, n, n:], p=p)


@eqx.filter_custom_jvp
def _augmented_linearization(problem: Problem, trajectory: Trajectory, *, k: int) -> Linearization:
    """`linearize` of a sensitivity-augmented problem with k parameters (the module docstring):
    `jax.jacfwd` along (x_k, u_k) of Phi_k and of the quadrature of stop_gradient(l_s)' x.
    Differentiated from outside (`UnrolledAdjoint`, derivatives of `tvlqr`), it takes the
    derivative of `jacobian_linearization`, the same function: the stop_gradient that its own
    `jax.jacfwd` needs would stop those derivatives too (dc/ds's tangent came out wrong)."""
    nbar = trajectory.n
    n = nbar // (k + 1)

    def running(t, xbar, u):  # l, and the k quadratures whose x-derivatives are dc/ds (an (n, k) S)
        l, l_xbar = jax.value_and_grad(problem.cost.running, argnums=1)(t, xbar, u)
        l_S = jax.lax.stop_gradient(l_xbar[n:].reshape(n, k))
        return jnp.concatenate([l[None], l_S.T @ xbar[:n]])

    def phi(i, x, s, u):
        xbar_next, c = interval_flow(
            problem.dynamics,
            problem.solver,
            problem.substeps,
            i,
            problem.ts[i],
            problem.ts[i + 1],
            jnp.concatenate([x, s]),
            u,
            problem.params,
            running,
        )
        return jnp.concatenate([xbar_next, c])

    xs = trajectory.xs[:-1]
    i = jnp.arange(xs.shape[0])
    J_x, J_u = jax.vmap(jax.jacfwd(phi, argnums=(1, 3)))(i, xs[:, :n], xs[:, n:], trajectory.us[:-1])
    A = J_x[:, :n]
    A_S = jnp.einsum("kij,ab->kiajb", A, jnp.eye(k, dtype=A.dtype)).reshape(-1, n * k, n * k)
    columns_S = jnp.concatenate([jnp.zeros((xs.shape[0], n, n * k), A.dtype), A_S], axis=1)
    q_S = jnp.swapaxes(J_x[:, nbar + 1 :], 1, 2).reshape(-1, n * k)
    return Linearization(
        A=jnp.concatenate([J_x[:, :nbar], columns_S], axis=2),
        B=J_u[:, :nbar],
        q=jnp.concatenate([J_x[:, nbar], q_S], axis=1),
        r=J_u[:, nbar],
        p=jax.grad(problem.cost.terminal)(trajectory.xs[-1]),
    )


@_augmented_linearization.def_jvp
def _augmented_linearization_jvp(primals, tangents, *, k):
    _, tangent = eqx.filter_jvp(jacobian_linearization, primals, tangents)
    return _augmented_linearization(*primals, k=k), tangent


def costate(lin: Linearization, gains=None) -> Float[Array, "N n"]:
    """The discrete costate of the closed loop u = mu + K (alpha - x) (open loop: K = 0):

        lambda_{N-1} = p,   lambda_k = q_k - K_k' r_k + (A_k - B_k K_k)' lambda_{k+1}.

    With it, sum_k lambda_{k+1}' (second-order term of Phi_k) is the second-order term that
    the cost picks up through the projection: the Hessian of h o P, not just of h.
    """
    if gains is None:
        K, n, m = lin.B.shape
        gains = jnp.zeros((K + 1, m, n), lin.A.dtype)

    def back(lam, stage):
        A, B, q, r, K = stage
        lam = q - mul(K.T, r) + mul((A - mul(B, K)).T, lam)
        return lam, lam

    _, lams = jax.lax.scan(back, lin.p, (lin.A, lin.B, lin.q, lin.r, gains[:-1]), reverse=True)
    return jnp.concatenate([lams, lin.p[None]])


def semidefinite(W):
    """W - min(lambda_min(W), 0) I: a symmetric W where it is positive semidefinite (exactly),
    else shifted by its most negative eigenvalue until it is. The shift is differentiable
    where lambda_min is simple (an eigenvalue clip, V max(Lambda, 0) V', is not where
    eigenvalues repeat, as they do in a diagonal weight)."""
    shift = jnp.minimum(jnp.linalg.eigvalsh(W)[0], 0)
    return W - shift * jnp.eye(W.shape[0], dtype=W.dtype)


def _curvature(cost, hessian):
    """`hessian` as it is for a `convex` cost, else made semidefinite (`semidefinite`)."""
    return hessian if cost.convex else lambda *args: semidefinite(hessian(*args))


def running_metric(problem: Problem, metric: str, n: int, m: int):
    """(t, xu) -> the first-order model's running weight per unit time on the stacked (x, u):
    the identity, or d^2 l / d(x, u)^2 for `metric="cost"` (`_curvature`)."""
    if metric == "identity":
        return lambda t, xu: jnp.eye(n + m, dtype=xu.dtype)
    if metric == "cost":
        return _curvature(problem.cost, jax.hessian(lambda t, xu: problem.cost.running(t, xu[:n], xu[n:]), argnums=1))
    raise ValueError(f"`metric` must be 'cost' or 'identity', got {metric!r}.")


def terminal_metric(problem: Problem, metric: str, xT):
    """The first-order model's terminal weight W_P at x_{N-1}: the identity, or d^2 m / dx^2
    (`_curvature`)."""
    if metric == "identity":
        return jnp.eye(xT.shape[0], dtype=xT.dtype)
    return _curvature(problem.cost, jax.hessian(problem.cost.terminal))(xT)


def metric_weights(problem: Problem, trajectory: Trajectory, metric: str):
    """The first-order model's weights (W_k stacked on (x, u), and W_P); see the module docstring."""
    W = jax.vmap(running_metric(problem, metric, trajectory.n, trajectory.m))(trajectory.ts[:-1], stacked(trajectory))
    dt = problem.stage_weights[:, None, None]
    return dt * W, terminal_metric(problem, metric, trajectory.xs[-1])


def lagrangian_weights(problem: Problem, trajectory: Trajectory, lam, hessian: str):
    """The second-order model's weights (`hessian` "exact" or "sampled"; see the module docstring),
    with the costate lambda_1 .. lambda_{N-1} (`costate(...)[1:]`: the projection's closed loop
    for PRONTO's model)."""
    n = trajectory.n
    k = jnp.arange(trajectory.ts.shape[0] - 1)
    xu = stacked(trajectory)
    WP = jax.hessian(problem.cost.terminal)(trajectory.xs[-1])
    if hessian == "exact":
        discrete = discrete_lagrangian(problem, n)
        value = lambda k, xu, lam_next: discrete(k, xu, lam_next)[0]
        return jax.vmap(jax.hessian(value, argnums=1))(k, xu, lam), WP
    if hessian == "sampled":

        def lagrangian(t, xu, lam_next):
            x, u = xu[:n], xu[n:]
            return problem.cost.running(t, x, u) + lam_next @ problem.dynamics(t, x, u, problem.params)

        dt = jnp.diff(trajectory.ts)[:, None, None]
        return dt * jax.vmap(jax.hessian(lagrangian, argnums=1))(trajectory.ts[:-1], xu, lam), WP
    raise ValueError(f"`hessian` must be 'sampled' or 'exact', got {hessian!r}.")


def lagrangian_gradients(lin: Linearization, lam) -> Float[Array, "K n+m"]:
    """d/d(x_k, u_k) [c_k + lambda_{k+1}' Phi_k] = (q_k + A_k' lambda_{k+1}, r_k + B_k' lambda_{k+1})
    from the linearization `lin` and the costate lambda_1 .. lambda_{N-1} `lam`: the gradients
    whose change between iterates is the quasi-Newton secant (`_quasi_newton`)."""
    return jnp.concatenate(
        [lin.q + jnp.einsum("kij,ki->kj", lin.A, lam), lin.r + jnp.einsum("kij,ki->kj", lin.B, lam)], axis=-1
    )
