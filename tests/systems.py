"""Small test systems shared by the tests."""

from collections.abc import Callable

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import jaxsens as js


def pendulum(t, x, u, p):
    """A damped pendulum driven by a torque: theta'' = -g sin(theta) - c theta' + u."""
    return jnp.array([x[1], -p["g"] * jnp.sin(x[0]) - p["c"] * x[1] + u[0]])


PENDULUM_PARAMS = {"g": 9.81, "c": 0.1}


def pendulum_problem(N=201, T=4.0):
    """Swing-up: x0 = 0, track theta = pi (the problem the CasADi reference also solves)."""
    cost = js.QuadraticCost(
        np.diag([1.0, 0.1]), np.array([[0.01]]), np.diag([10.0, 1.0]), x_ref=lambda t: jnp.array([jnp.pi, 0.0])
    )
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
    return jnp.array(
        [
            x[3] * jnp.cos(x[2]),
            x[3] * jnp.sin(x[2]),
            p["k"] * u[1] * x[3],
            u[0] - p["drag"]["lin"] * x[3] - p["drag"]["quad"] * x[3] * jnp.abs(x[3]),
        ]
    )


UNICYCLE_PARAMS = {"k": 1.2, "drag": {"lin": 0.3, "quad": 0.05}}


class ObstacleCost(js.AbstractCost):
    """A unicycle's drive to `goal` past a round obstacle: a soft penalty
    10 exp(-(d^2 - r^2) / 0.1) (d: the distance to `centre`), non-convex in the position, plus
    control effort 0.1 |u|^2 and a terminal cost 25 |position error|^2 + 2.5 heading error^2."""

    r: jax.Array
    centre: jax.Array
    goal: jax.Array

    def running(self, t, x, u):
        d2 = jnp.sum((x[:2] - self.centre) ** 2)
        return 10.0 * jnp.exp(-(d2 - self.r**2) / 0.1) + 0.1 * jnp.sum(u**2)

    def terminal(self, x):
        e = x - self.goal
        return 25.0 * (e[0] ** 2 + e[1] ** 2) + 2.5 * e[2] ** 2


def unicycle_kinematics(t, x, u, p):
    """x = [px, py, heading], u = [speed, turn rate]."""
    return jnp.array([u[0] * jnp.cos(x[2]), u[0] * jnp.sin(x[2]), u[1]])


def obstacle_problem(N=101, T=5.0):
    """From the origin to (5, 0) heading 0 in T, past an obstacle of radius 0.8 at (2.5, 0.15)."""
    cost = ObstacleCost(r=jnp.array(0.8), centre=jnp.array([2.5, 0.15]), goal=jnp.array([5.0, 0.0, 0.0]))
    return js.Problem(unicycle_kinematics, cost, jnp.zeros(3), jnp.linspace(0.0, T, N), None)


class CountedTerminalHessian(js.AbstractCost):
    """`base`, whose terminal cost's second derivative appends to `on_hessian` (at run time) each
    time it is evaluated (its first derivative does not)."""

    base: js.QuadraticCost
    on_hessian: Callable = eqx.field(static=True)

    def running(self, t, x, u):
        return self.base.running(t, x, u)

    def terminal(self, x):
        @jax.custom_jvp
        def zero(x):
            return jnp.zeros((), x.dtype)

        @jax.custom_jvp
        def zero_gradient(x):
            return jnp.zeros_like(x)

        @zero.defjvp
        def zero_jvp(primals, tangents):
            (x,), (t,) = primals, tangents
            return zero(x), zero_gradient(x) @ t

        @zero_gradient.defjvp
        def zero_gradient_jvp(primals, tangents):
            jax.debug.callback(self.on_hessian)
            (x,), _ = primals, tangents
            return zero_gradient(x), jnp.zeros_like(x)

        return self.base.terminal(x) + zero(x)
