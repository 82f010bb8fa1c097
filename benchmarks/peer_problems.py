"""Crocoddyl's own problems, stated in jaxsens's discrete form (`jaxsens.DiscreteProblem`) and in
Crocoddyl's (`crocoddyl.ShootingProblem`), for the tests (`tests/test_peers.py`: the same controls
cost the same in both) and the speed comparison (`crocoddyl_solves.py`).

- The unicycle: `crocoddyl.ActionModelUnicycle`, x = (x, y, theta), u = (v, w), one explicit
  Euler step of dt = 0.1, cost 1/2 (w_x^2 |x|^2 + w_u^2 |u|^2) per node with (w_x, w_u) = (10, 1),
  the terminal node's 1/2 w_x^2 |x|^2.
- The LQR: `crocoddyl.ActionModelLQR`, x_next = A x + B u + f, cost
  1/2 x'Qx + x'Nu + 1/2 u'Ru + q'x + r'u per node, the terminal node's 1/2 x'Qx + q'x.
"""

import jax
import jax.numpy as jnp
import numpy as np

import jaxsens as js

UNICYCLE_X0 = np.array([-1.0, -1.0, 1.0])


def unicycle_step(dt=0.1):
    def step(k, x, u, p):
        return x + dt * jnp.array([u[0] * jnp.cos(x[2]), u[0] * jnp.sin(x[2]), u[1]])

    return step


UNICYCLE = unicycle_step()


def unicycle_problem(n_steps, x0=UNICYCLE_X0, weights=(10.0, 1.0)):
    """jaxsens's statement of the unicycle (the module docstring)."""
    wx, wu = weights
    cost = js.QuadraticCost(wx**2 * np.eye(3), wu**2 * np.eye(2), wx**2 * np.eye(3))
    return js.DiscreteProblem(UNICYCLE, cost, x0, n_steps)


class LQRCost(js.AbstractCost):
    """Crocoddyl's LQR cost: the stage cost of a `QuadraticCost` with cross and linear terms, and
    the terminal node's 1/2 x'Qx + q'x (a linear term on the final state)."""

    stage: js.QuadraticCost
    terminal_q: jax.Array
    convex = True

    def running(self, t, x, u):
        return self.stage.running(t, x, u)

    def terminal(self, x):
        return 0.5 * x @ self.stage.Q @ x + self.terminal_q @ x


def lqr_problem(model, n_steps, x0):
    """jaxsens's statement of a `crocoddyl.ActionModelLQR`'s problem."""
    A, B, f = (jnp.asarray(a) for a in (model.A, model.B, model.f))
    stage = js.QuadraticCost(model.Q, model.R, model.Q, N=model.N, q=model.q, r=model.r)
    return js.DiscreteProblem(lambda k, x, u, p: A @ x + B @ u + f, LQRCost(stage, jnp.asarray(model.q)), x0, n_steps)


def crocoddyl_problem(model, n_steps, x0):
    """Crocoddyl's shooting problem of `n_steps` nodes of `model` and a terminal node of it."""
    import crocoddyl

    return crocoddyl.ShootingProblem(np.asarray(x0), [model] * n_steps, model)


def crocoddyl_cost(problem, us):
    """Crocoddyl's cost of the controls `us` (one per node; a jaxsens control array's last row,
    which never acts, is dropped) along their rollout."""
    us = [np.asarray(u) for u in us[: problem.T]]
    return problem.calc(problem.rollout(us), us)
