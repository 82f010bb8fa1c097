"""A damping sweep of the pendulum's closed loop with `jaxsens.sweep`, run as a script so that
the device count (XLA_FLAGS) and the peak memory are the process's own.

    python sweep_worker.py B OUT.npy   ->  prints {"devices": ..., "peak_rss_mb": ...}
"""

import json
import resource
import sys

import jax
import jax.numpy as jnp
import numpy as np
from systems import pendulum, pendulum_problem

import jaxsens as js


def nominal():
    """The swing-up's tracking law: an open-loop guess and its LQR gains (no solve needed)."""
    prob = pendulum_problem(201)
    us = jnp.sin(jnp.linspace(0.0, 3.0, 201))[:, None]
    trajectory = js.rollout(pendulum, js.Trajectory(prob.ts, jnp.zeros((201, 2)), us), None, prob.params)
    gains = js.tvlqr(pendulum, trajectory, jnp.eye(2), jnp.eye(1), params=prob.params)
    return trajectory, gains, prob.params


def error(c, trajectory, gains, params):
    """The closed loop's L2 angle error at damping c."""
    simulated = js.rollout(pendulum, trajectory, gains, dict(params, c=c))
    return js.l2_error(simulated, trajectory, states=(0,))


def damping(B):
    return jnp.linspace(0.0, 1.0, B)


if __name__ == "__main__":
    jax.config.update("jax_enable_x64", True)
    B, out = int(sys.argv[1]), sys.argv[2]
    E = js.sweep(error, damping(B), nominal(), chunk_size=1000)
    np.save(out, np.asarray(E))
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps({"devices": len(jax.devices()), "peak_rss_mb": peak}))
