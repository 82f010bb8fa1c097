"""First- against second-order PRONTO on the vehicle's standard problem: the same optimum?

    python benchmarks/orders.py [N_INTERVALS]     (default 350: the quick grid; about 3 minutes)

Solves from zero controls with `order=2` and `order=1` (tol 1e-10), then starts each order from
the other's optimum. If each cross-start stays where it started, the two orders found two
distinct local minima (and did not merely stop early). Prints costs, iterations, the last
Dh.zeta and the wall time (compilation included) of each solve.
"""

import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402

import jaxsens as js  # noqa: E402
from jaxsens.models import viv  # noqa: E402


def main(n_intervals=350):
    problem = viv.problem(n_intervals=n_intervals)

    def run(order, guess, max_steps):
        t0 = time.perf_counter()
        sol = jax.block_until_ready(js.pronto(problem, guess, order=order, max_steps=max_steps,
                                              tol=1e-10, throw=False))
        return sol, time.perf_counter() - t0

    zero = jnp.zeros((n_intervals + 1, 3))
    second, t2 = run(2, zero, 300)
    first, t1 = run(1, zero, 2000)
    first_from_second, t12 = run(1, second.trajectory, 2000)
    second_from_first, t21 = run(2, first.trajectory, 300)
    rows = {"order 2 from zero": (second, t2), "order 1 from zero": (first, t1),
            "order 1 from order 2's optimum": (first_from_second, t12),
            "order 2 from order 1's optimum": (second_from_first, t21)}
    for name, (sol, seconds) in rows.items():
        i = int(sol.stats.iterations)
        print(f"{name:32s} cost {float(sol.cost):.10f}  {i:4d} iterations  "
              f"last Dh.zeta {float(sol.stats.dh_zeta[max(i - 1, 0)]):.1e}  converged "
              f"{bool(sol.converged)}  {seconds:.1f} s")
    gap = float(jnp.max(jnp.abs(second.trajectory.us - first.trajectory.us)))
    print(f"max |u(order 2) - u(order 1)| = {gap:.3g}")


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:]))
