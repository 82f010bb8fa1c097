"""The sweeps that `test_distributed.py` runs in one process and across two: closed-loop
rollouts of the vehicle over frictions, and pronto solves of the pendulum over initial states.

Run as a script, it is one process of the two: `python distributed_sweeps.py PORT ID OUT`
joins the coordinator at 127.0.0.1:PORT as process ID (of 2) and, as process 0, writes both
sweeps' results (gathered from every process) to OUT (an .npz file).
"""

import os
import sys

import jax
import jax.numpy as jnp
import numpy as np

FRICTIONS = np.linspace(0.55, 1.75, 12)
ANGLES = np.linspace(-0.3, 0.3, 6)


def rollout_errors():
    """E(r) of the vehicle's closed-loop rollouts (TV-LQR gains along its zero-control run) at
    mu = r mu0 over FRICTIONS, through `jaxsens.sweep`."""
    import equinox as eqx

    import jaxsens as js
    from jaxsens.models import viv

    problem = viv.problem(n_intervals=100)
    nominal = problem.simulate(jnp.full((101, 3), 0.1))
    gains = js.tvlqr(viv.dynamics, nominal, viv.Q, viv.R, viv.P, viv.Params())
    base = viv.Params()

    def error(r, trajectory, gains):
        simulated = js.rollout(viv.dynamics, trajectory, gains, eqx.tree_at(lambda p: p.mu, base, r * base.mu))
        return js.l2_error(simulated, trajectory, states=(0, 1))

    return js.sweep(error, jnp.asarray(FRICTIONS), (nominal, gains), chunk_size=4)


def solve_costs():
    """The optimal costs of the pendulum swing-up from theta(0) over ANGLES, one `pronto` per
    element, through `jaxsens.sweep`."""
    import equinox as eqx
    from systems import pendulum_problem

    import jaxsens as js

    problem = pendulum_problem(N=41, T=3.0)

    def cost(angle, problem):
        start = eqx.tree_at(lambda p: p.x0, problem, problem.x0.at[0].set(angle))
        return js.pronto(start, jnp.zeros((41, 1)), order=2, throw=False).cost

    return js.sweep(cost, jnp.asarray(ANGLES), (problem,), chunk_size=2)


def main(port, process_id, out):
    from jax.experimental import multihost_utils

    jax.config.update("jax_enable_x64", True)
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(
        coordinator_address=f"127.0.0.1:{port}", num_processes=2, process_id=process_id, initialization_timeout=60
    )
    gathered = {
        name: np.asarray(multihost_utils.process_allgather(fn(), tiled=True))
        for name, fn in (("rollout_errors", rollout_errors), ("solve_costs", solve_costs))
    }
    if process_id == 0:
        np.savez(out, devices=len(jax.devices()), **gathered)
    jax.distributed.shutdown()


if __name__ == "__main__":
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # `systems`
    main(int(sys.argv[1]), int(sys.argv[2]), sys.argv[3])
