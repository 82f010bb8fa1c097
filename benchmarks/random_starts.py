"""Why the reproduction's multistart is guided: how often white-noise guesses find the best basin.

    python benchmarks/random_starts.py [--count 24] [--seed 1] [--n-intervals 350]

Solves the standard vehicle problem (exact Newton PRONTO, as `jaxsens reproduce` does) from
zero controls and from `count - 1` white-noise control sequences of scale (5 N, 0.1 rad,
0.5 m/s^2), one compiled solve for all, and prints each optimum's cost with where the movable
mass sits at the two hairpins (the manoeuvre it ended in, `paper.MANOEUVRES`). Run on its own,
not by `run_all.py`; it measures the problem, not the library's speed.
"""

import argparse

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from jaxsens.experiments import paper  # noqa: E402
from jaxsens.models import viv  # noqa: E402

SCALE = np.array([5.0, 0.1, 0.5])  # N, rad, m/s^2


def main(count, seed, n_intervals):
    problem = viv.problem(n_intervals=n_intervals)
    N = problem.ts.shape[0]
    noise = np.random.default_rng(seed).normal(size=(count - 1, N, 3)) * SCALE
    guesses = jnp.asarray(np.concatenate([np.zeros((1, N, 3)), noise]))
    solve, compile_s = paper._compile(paper._solve, problem, guesses[0], 300)
    print(f"{count} starts on {N} grid points (compile {compile_s:.0f} s)")
    costs, back_back = [], 0
    for i, guess in enumerate(guesses):
        sol, run_s = paper._run(solve, problem, guess, 300)
        cost = paper._converged_costs([sol])[0]
        mass = paper._mass_at_hairpins(sol)
        back_back += max(mass) < 0
        costs.append(cost)
        name = "zero controls" if i == 0 else f"noise {i}"
        print(f"  {name:13s} cost {cost:.5f}  mass at the hairpins {np.round(mass, 2).tolist()} m  ({run_s:.1f} s)")
    print(f"sorted costs: {np.round(np.sort(costs), 4).tolist()}")
    print(f"ended with the mass behind the centre at both hairpins (back, back): {back_back} of {count}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=24)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--n-intervals", type=int, default=350)
    args = parser.parse_args()
    main(args.count, args.seed, args.n_intervals)
