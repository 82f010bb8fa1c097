"""Closed-loop against open-loop sensitivity on the paper's vehicle, under the gains that run.

    python benchmarks/closed_loop.py [--quick] [--solutions PATH] [--weight W] [--redesign]

For the medium and the high tracking gain of the reproduction's shared protocol (TV-LQR gains
designed along the standard optimum, `paper.gains`), it solves the closed-loop sensitivity
problem with those gains fixed (`with_sensitivity(..., feedback=K)`, W_S = 1 as the paper's
open-loop problem; BFGS with the reproduction's search, from the open-loop sensitivity optimum),
then sweeps the frictions 0.55-1.75 mu0 under the same gains for the three optima: the standard
one, the open-loop sensitivity one and the closed-loop one. It prints, per gain and optimum,
how many rollouts stay bounded, the mean position error E over the frictions where all three
stay bounded, and each optimum's closed-loop objective, and writes `benchmarks/closed_loop.json`.
With `--redesign` every trajectory is tracked with gains designed along itself (the
reproduction's own-gains protocol), and the closed-loop problem's gains are redesigned along
its optimum round after round until they settle (`redesign`).

The standard and open-loop sensitivity optima come from `PATH` (a `jaxsens reproduce` run's
`solutions.eqx`; `--quick` for a `--quick` run's) or, without it, from `paper.solve` (several
minutes). Run on its own, not by `run_all.py`: it measures the method, not the speed.
"""

import argparse
import json
import os
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from jaxsens import RESULTS, nominal, redesign, with_sensitivity  # noqa: E402
from jaxsens.experiments import paper  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
GAINS = ("medium", "high")


def closed_loop_problem(cfg, K, weight):
    """The vehicle's sensitivity problem to mu under the tracking gains K, W_S = `weight` I8."""
    return with_sensitivity(paper._problem(cfg), weight, wrt=lambda p: p.mu, feedback=K)


def objective(problem, trajectory):
    """The closed-loop sensitivity problem's cost of the controls of `trajectory`."""
    return float(problem.cost_of(problem.simulate(trajectory.us)))


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="the reproduction's quick grid (351 points, 13 frictions)")
    parser.add_argument("--weight", type=float, default=1.0, help="W_S of the closed-loop problem (default 1)")
    parser.add_argument(
        "--redesign", action="store_true", help="gains designed along each trajectory itself (`redesign`)"
    )
    parser.add_argument("--rounds", type=int, default=10, help="at most this many redesign rounds")
    parser.add_argument("--solutions", help="a `jaxsens reproduce` run's solutions.eqx (default: solve anew)")
    args = parser.parse_args()
    cfg = paper.config(args.quick)
    if args.solutions:
        solutions = paper.load_solutions(args.solutions, quick=args.quick)
    else:
        solutions = paper.solve(quick=args.quick)
    standard_problem = solutions["problems"]["standard"]
    optima = {m: paper.nominal(solutions[m][0]) for m in paper.METHODS}
    ratios = jnp.linspace(0.55, 1.75, cfg["n_ratios"])
    record = {"ratios": np.asarray(ratios).tolist(), "config": cfg, "weight": args.weight, "gains": {}}
    for level in GAINS:
        guess = solutions["sensitivity"][0].trajectory.us
        t0 = time.perf_counter()
        if args.redesign:  # every trajectory tracked with gains designed along itself
            out = redesign(
                paper._problem(cfg),
                args.weight,
                lambda trajectory: paper.gains(trajectory, level),
                guess,
                wrt=lambda p: p.mu,
                rounds=args.rounds,
                rtol=1e-4,
                progress=lambda line: print(f"  {level}: {line}", flush=True),
                descent=paper.SENSITIVITY_DESCENT,
                search=paper.SENSITIVITY_SEARCH,
                max_steps=cfg["max_steps"],
            )
            problem, sol = out.problem, out.solution
            extra = {
                "gains_settled": bool(out.converged),
                "rounds": len(out.gain_change),
                "gain_change": out.gain_change,
                "round_iterations": out.iterations,
            }
        else:  # the shared protocol: the standard optimum's gains for every trajectory
            problem = closed_loop_problem(cfg, paper.gains(optima["standard"], level), args.weight)
            sol = paper._solve(
                problem,
                problem.simulate(guess),
                cfg["max_steps"],
                descent=paper.SENSITIVITY_DESCENT,
                search=paper.SENSITIVITY_SEARCH,
            )
            extra = {}
        solve_s = time.perf_counter() - t0
        trajectories = {**optima, "closed-loop sensitivity": nominal(problem, sol.trajectory)}
        if args.redesign:
            gains_of = {name: paper.gains(trajectory, level) for name, trajectory in optima.items()}
            gains_of["closed-loop sensitivity"] = problem.cost.feedback.gains
        else:
            gains_of = dict.fromkeys(trajectories, problem.cost.feedback.gains)
        rows = {}
        bounded_all = np.ones(len(ratios), bool)
        sweeps = {}
        for name, trajectory in trajectories.items():
            E, _, diverged, _ = paper.sweep(trajectory, gains_of[name], ratios)
            sweeps[name] = (np.asarray(E), np.asarray(diverged))
            bounded_all &= ~np.asarray(diverged)
        for name, trajectory in trajectories.items():
            E, diverged = sweeps[name]
            rows[name] = {
                "bounded": int(np.sum(~diverged)),
                "mean_E_where_all_bounded": float(np.mean(E[bounded_all])) if bounded_all.any() else float("nan"),
                "closed_loop_objective": objective(problem, trajectory),
                "standard_cost": float(standard_problem.cost_of(standard_problem.simulate(trajectory.us))),
                "E": np.where(diverged, np.nan, E).tolist(),
            }
        record["gains"][level] = {
            "solve": {
                "converged": bool(sol.result == RESULTS.successful),
                "iterations": int(sol.stats.iterations),
                "cost": float(sol.cost),
                "seconds_with_compile": solve_s,
                **extra,
            },
            "all_bounded_at": int(bounded_all.sum()),
            "optima": rows,
        }
        print(
            f"\n{level} gain: closed-loop solve {'converged' if sol.result == RESULTS.successful else 'not converged'}, "
            f"{int(sol.stats.iterations)} iterations, "
            f"{solve_s:.1f} s with its compile; {int(bounded_all.sum())} of {len(ratios)} frictions bounded for all three"
        )
        print("| optimum | bounded | mean E where all bounded | closed-loop objective | tracking cost |")
        print("| --- | --- | --- | --- | --- |")
        for name, row in rows.items():
            print(
                f"| {name} | {row['bounded']}/{len(ratios)} | {row['mean_E_where_all_bounded']:.4f} | "
                f"{row['closed_loop_objective']:.3f} | {row['standard_cost']:.3f} |"
            )
    name = "closed_loop" + ("_redesign" if args.redesign else "") + ("_quick" if args.quick else "")
    name += "" if args.weight == 1.0 else f"_w{args.weight:g}"
    out = os.path.join(HERE, name + ".json")
    with open(out, "w") as f:
        json.dump(record, f, indent=1)
    print(f"\nwrote {out}")


if __name__ == "__main__":
    main()
