"""The sweep that `test_distributed.py` runs in one process and across two: pronto solves of
the pendulum over initial states.

Run as a script, it is one process of the two: `python distributed_sweeps.py PORT ID OUT`
joins the coordinator at 127.0.0.1:PORT as process ID (of 2) and, as process 0, writes to OUT
(an .npz file) the sweep's results gathered from both processes, and the message of the error
that a sweep over batches of different sizes on the two processes raises.
"""

import os
import sys

import jax
import jax.numpy as jnp
import numpy as np

ANGLES = np.linspace(-0.3, 0.3, 6)


def solve_costs(angles=ANGLES, gather=False):
    """The optimal costs of the pendulum swing-up from theta(0) over `angles`, one `pronto` per
    element, through `jaxsens.sweep`."""
    import equinox as eqx
    from systems import pendulum_problem

    import jaxsens as js

    problem = pendulum_problem(N=41, T=3.0)

    def cost(angle, problem):
        start = eqx.tree_at(lambda p: p.x0, problem, problem.x0.at[0].set(angle))
        return js.pronto(start, jnp.zeros((41, 1)), order=2, throw=False).cost

    return js.sweep(cost, jnp.asarray(angles), (problem,), chunk_size=2, gather=gather)


def main(port, process_id, out):
    jax.config.update("jax_enable_x64", True)
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(
        coordinator_address=f"127.0.0.1:{port}", num_processes=2, process_id=process_id, initialization_timeout=60
    )
    costs = solve_costs(gather=True)
    try:
        solve_costs(ANGLES[: len(ANGLES) - process_id])  # process 1 passes one element fewer
        mismatch = ""
    except ValueError as e:
        mismatch = str(e)
    if process_id == 0:
        np.savez(out, devices=len(jax.devices()), solve_costs=costs, mismatch=mismatch)
    jax.distributed.shutdown()


if __name__ == "__main__":
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # `systems`
    main(int(sys.argv[1]), int(sys.argv[2]), sys.argv[3])
