"""Small test systems shared by the tests."""

import jax.numpy as jnp
import numpy as np

import jaxsens as js


def pendulum(t, x, u, p):
    """A damped pendulum driven by a torque: theta'' = -g sin(theta) - c theta' + u."""
    return jnp.array([x[1], -p["g"] * jnp.sin(x[0]) - p["c"] * x[1] + u[0]])


PENDULUM_PARAMS = {"g": 9.81, "c": 0.1}


def pendulum_problem(N=201, T=4.0):
    """Swing-up: x0 = 0, track theta = pi (the problem the CasADi reference also solves)."""
    cost = js.QuadraticCost(np.diag([1.0, 0.1]), np.array([[0.01]]), np.diag([10.0, 1.0]),
                            x_ref=lambda t: jnp.array([jnp.pi, 0.0]))
    params = {k: jnp.asarray(v) for k, v in PENDULUM_PARAMS.items()}
    return js.Problem(pendulum, cost, jnp.zeros(2), jnp.linspace(0.0, T, N), params)


def cart_pendulum(t, x, u, p):
    """A pendulum on a cart whose acceleration is the control: x = [theta, cart position, their rates]."""
    th, _, thd, xd = x
    thdd = (-p["l"] * jnp.cos(th) * u[0] - p["g"] * p["l"] * jnp.sin(th) - p["c"] * thd) / p["l"] ** 2
    return jnp.array([thd, xd, thdd, u[0]])


CART_PENDULUM_PARAMS = {"l": 0.5, "g": 9.81, "c": 0.1}


def unicycle(t, x, u, p):
    """A unicycle with drag: x = [px, py, heading, speed], u = [accel, turn rate]."""
    return jnp.array([
        x[3] * jnp.cos(x[2]), x[3] * jnp.sin(x[2]), p["k"] * u[1] * x[3],
        u[0] - p["drag"]["lin"] * x[3] - p["drag"]["quad"] * x[3] * jnp.abs(x[3]),
    ])


UNICYCLE_PARAMS = {"k": 1.2, "drag": {"lin": 0.3, "quad": 0.05}}
