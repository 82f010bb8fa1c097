"""Crocoddyl's own problems, stated in jaxsens's discrete form (`jaxsens.DiscreteProblem`) and in
Crocoddyl's (`crocoddyl.ShootingProblem`), for the tests (`tests/test_peers.py`: the same controls
cost the same in both) and the speed comparison (`crocoddyl_solves.py`).

- The unicycle: `crocoddyl.ActionModelUnicycle`, x = (x, y, theta), u = (v, w), one explicit
  Euler step of dt = 0.1 (in jaxsens's statement, the problem's parameter), cost
  1/2 (w_x^2 |x|^2 + w_u^2 |u|^2) per node with (w_x, w_u) = (10, 1), the terminal node's
  1/2 w_x^2 |x|^2.
- The LQR: `crocoddyl.ActionModelLQR`, x_next = A x + B u + f, cost
  1/2 x'Qx + x'Nu + 1/2 u'Ru + q'x + r'u per node, the terminal node's 1/2 x'Qx + q'x.
- The double pendulum of example-robot-data, both joints actuated (`ActuationModelFull`),
  x = (q, v): `DifferentialActionModelFreeFwdDynamics` (pinocchio's articulated-body
  algorithm; here the Euler-Lagrange equations of the same links by `lagrangian_dynamics`)
  integrated by `IntegratedActionModelEuler`, v_next = v + dt a, q_next = q + dt v_next, with
  dt = 0.01; cost dt/2 (w_x |x|^2 + w_u |u|^2) per node, the terminal node's w_T/2 |x|^2, where
  x = 0 is upright and it starts hanging, q = (3.14, 0).
"""

import jax
import jax.numpy as jnp
import numpy as np

import jaxsens as js

UNICYCLE_X0 = np.array([-1.0, -1.0, 1.0])
PENDULUM_X0 = np.array([3.14, 0.0, 0.0, 0.0])
PENDULUM_DT = 0.01
PENDULUM_WEIGHTS = (1e-2, 1e-2, 100.0)  # (w_x, w_u, w_T)


def unicycle_step(k, x, u, dt):
    """The unicycle's Euler step, its time step dt the model parameter."""
    return x + dt * jnp.array([u[0] * jnp.cos(x[2]), u[0] * jnp.sin(x[2]), u[1]])


def unicycle_problem(n_steps, x0=UNICYCLE_X0, weights=(10.0, 1.0), dt=0.1):
    """jaxsens's statement of the unicycle (the module docstring), dt its parameter."""
    wx, wu = weights
    cost = js.QuadraticCost(wx**2 * np.eye(3), wu**2 * np.eye(2), wx**2 * np.eye(3))
    return js.DiscreteProblem(unicycle_step, cost, x0, n_steps, params=jnp.asarray(dt))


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


def pendulum_model():
    """The pinocchio model of example-robot-data's double pendulum."""
    import example_robot_data

    return example_robot_data.load("double_pendulum").model


def chain_lagrangian(model):
    """L(q, q') = T - V of a pinocchio model's serial chain of joints revolving about their
    frames' x axes: each link's kinetic energy 1/2 m |c'|^2 + 1/2 w' I w (c its centre of mass,
    w its angular velocity in its own frame, I its inertia about c) and potential -m g'c, with
    the model's gravity g."""
    links = []
    for i in range(1, model.njoints):
        placement, inertia = model.jointPlacements[i], model.inertias[i]
        if model.joints[i].shortname() != "JointModelRX":
            raise ValueError(
                f"`chain_lagrangian` takes joints about x only; joint {i} is {model.joints[i].shortname()}."
            )
        links.append(
            (np.array(placement.rotation), np.array(placement.translation), inertia.mass, np.array(inertia.lever))
        )
    inertias = [np.array(model.inertias[i].inertia) for i in range(1, model.njoints)]
    gravity = np.array(model.gravity.linear)

    def frames(q):  # each link's rotation and centre of mass
        R, origin, out = jnp.eye(3), jnp.zeros(3), []
        for (R_joint, t_joint, _, lever), angle in zip(links, q):
            c, s = jnp.cos(angle), jnp.sin(angle)
            origin = origin + R @ t_joint
            R = R @ R_joint @ jnp.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
            out.append((R, origin + R @ lever))
        return out

    def lagrangian(q, qdot, params):
        T = V = 0.0
        for (_, _, mass, _), I, (R, com), (dR, dcom) in zip(links, inertias, *jax.jvp(frames, (q,), (qdot,))):
            W = R.T @ dR  # the angular velocity's skew matrix, in the link's frame
            w = jnp.array([W[2, 1], W[0, 2], W[1, 0]])
            T = T + 0.5 * mass * dcom @ dcom + 0.5 * w @ I @ w
            V = V - mass * gravity @ com
        return T - V

    return lagrangian


def pendulum_dynamics(model=None):
    """The double pendulum's x' = (q', q'') under the joint torques u, by `lagrangian_dynamics`."""
    return js.lagrangian_dynamics(chain_lagrangian(model or pendulum_model()), lambda t, q, qd, u, p: u)


def pendulum_problem(n_steps, model=None, weights=PENDULUM_WEIGHTS, dt=PENDULUM_DT, scalarized=False):
    """jaxsens's statement of the double pendulum (the module docstring); with `scalarized`, its
    step passed through `jaxsens.scalarize`."""
    accelerations = pendulum_dynamics(model)

    def step(k, x, u, p):
        v = x[2:] + dt * accelerations(k, x, u, p)[2:]
        return jnp.concatenate([x[:2] + dt * v, v])

    wx, wu, wT = weights
    cost = js.QuadraticCost(dt * wx * np.eye(4), dt * wu * np.eye(2), wT * np.eye(4))
    return js.DiscreteProblem(js.scalarize(step) if scalarized else step, cost, PENDULUM_X0, n_steps)


def crocoddyl_pendulum(n_steps, model=None, weights=PENDULUM_WEIGHTS, dt=PENDULUM_DT):
    """Crocoddyl's statement of the double pendulum (the module docstring)."""
    import crocoddyl

    state = crocoddyl.StateMultibody(model or pendulum_model())
    actuation = crocoddyl.ActuationModelFull(state)

    def node(weights, dt):
        costs = crocoddyl.CostModelSum(state, actuation.nu)
        residuals = {
            "x": crocoddyl.ResidualModelState(state, np.zeros(4), actuation.nu),
            "u": crocoddyl.ResidualModelControl(state, actuation.nu),
        }
        for (name, residual), weight in zip(residuals.items(), weights):
            costs.addCost(name, crocoddyl.CostModelResidual(state, residual), weight)
        dynamics = crocoddyl.DifferentialActionModelFreeFwdDynamics(state, actuation, costs)
        return crocoddyl.IntegratedActionModelEuler(dynamics, dt)

    wx, wu, wT = weights
    return crocoddyl.ShootingProblem(PENDULUM_X0, [node((wx, wu), dt)] * n_steps, node((wT,), 0.0))


def pendulum_acceleration_gaps(model=None, samples=5, seed=0):
    """The largest relative gaps, at random states and torques, between pinocchio's
    articulated-body accelerations (`pin.aba`) and (Crocoddyl's, jaxsens's): with some
    libpinocchio builds (4.1.0) Crocoddyl's models return wrong accelerations without an error,
    so the comparisons check this first. Crocoddyl's are those of the running node of
    `crocoddyl_pendulum`, jaxsens's `pendulum_dynamics`."""
    import pinocchio as pin

    model = model or pendulum_model()
    theirs = crocoddyl_pendulum(1, model).runningModels[0].differential
    their_data = theirs.createData()
    ours = pendulum_dynamics(model)
    rng = np.random.default_rng(seed)
    gaps = np.zeros(2)
    for _ in range(samples):
        x, u = rng.standard_normal(4), rng.standard_normal(2)
        exact = pin.aba(model, model.createData(), x[:2], x[2:], u)
        theirs.calc(their_data, x, u)
        our_a = np.asarray(ours(0.0, jnp.asarray(x), jnp.asarray(u), None))[2:]
        relative = lambda a: np.max(np.abs(a - exact)) / np.max(np.abs(exact))
        gaps = np.maximum(gaps, [relative(their_data.xout), relative(our_a)])
    return tuple(float(g) for g in gaps)
