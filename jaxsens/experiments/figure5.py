"""Figure 5: the vehicle's robust optima under the tracking loop that runs.

Four optima of the paper's hairpin tracking problem, each tracked over the frictions
0.55-1.75 mu0 by the medium- and the high-gain TV-LQR loop designed along the standard optimum
(`paper`'s shared protocol):

- the standard optimum and the open-loop sensitivity optimum (a reproduction's);
- the closed-loop sensitivity optimum: `with_sensitivity(..., feedback=K)` with those very
  gains, W_S = `WEIGHT`, solved from the open-loop sensitivity optimum;
- the ensemble optimum: one control sequence for the vehicle at the frictions
  `ENSEMBLE_RATIOS` mu0, the mean tracking cost (`ensemble`), solved from the standard optimum,
  tracked along its own trajectory at nominal friction.

`run(out_dir, solutions_file)` writes `fig5.png` and `fig5.json` (each solve's time with its
compilation, every E(r), and per gain how many frictions each optimum's loop keeps bounded);
`jaxsens figure5` runs it.
"""

import os
import time

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._ensemble import ensemble
from .._sensitivity import with_sensitivity
from ..models import viv
from . import paper

WEIGHT = 10.0
ENSEMBLE_RATIOS = (0.55, 0.85, 1.0, 1.3, 1.75)
LEVELS = ("medium", "high")


def _timed_solve(problem, guess, cfg):
    t0 = time.perf_counter()
    sol = paper._solve(
        problem, guess, cfg["max_steps"], descent=paper.SENSITIVITY_DESCENT, search=paper.SENSITIVITY_SEARCH
    )
    sol = jax.block_until_ready(sol)
    return sol, time.perf_counter() - t0


def ensemble_optimum(cfg, standard):
    """The ensemble problem over `ENSEMBLE_RATIOS` solved from the `standard` optimum's
    controls: (the solution, its nominal-friction trajectory, seconds)."""
    base = viv.Params()
    M = len(ENSEMBLE_RATIOS)
    samples = jax.tree.map(lambda v: jnp.full(M, v), base)
    samples = eqx.tree_at(lambda p: p.mu, samples, jnp.asarray(ENSEMBLE_RATIOS) * base.mu)
    nominal_problem = viv.problem(n_intervals=cfg["n_intervals"])
    problem = ensemble(nominal_problem, samples)
    sol, seconds = _timed_solve(problem, standard.us, cfg)
    return sol, nominal_problem.simulate(sol.trajectory.us), seconds


def run(out_dir, solutions_file, progress=print) -> dict:
    """Solve the closed-loop and the ensemble optima, sweep the four under both gains, and
    write `fig5.png` and `fig5.json` into `out_dir`."""
    from .. import plotting

    quick, solutions = paper.load_saved(solutions_file)
    cfg = paper.config(quick)
    ratios = jnp.linspace(0.55, 1.75, cfg["n_ratios"])
    standard = paper.nominal(solutions["standard"][0])
    sensitivity = paper.nominal(solutions["sensitivity"][0])
    record = {"config": {**cfg, "quick": quick}, "weight": WEIGHT, "ensemble_ratios": ENSEMBLE_RATIOS}
    record["ratios"], record["solves"], record["gains"] = ratios, {}, {}
    progress(f"ensemble of {len(ENSEMBLE_RATIOS)} frictions")
    sol, ensemble_trajectory, seconds = ensemble_optimum(cfg, standard)
    record["solves"]["ensemble"] = {"seconds": seconds, "result": sol.status, "iterations": int(sol.stats.iterations)}
    progress(f"  {sol.status}, {int(sol.stats.iterations)} iterations, {seconds:.1f} s (compile included)")
    cases = {}
    for level in LEVELS:
        K = paper.gains(standard, level)
        progress(f"closed-loop sensitivity under the {level} gains")
        problem = with_sensitivity(paper._problem(cfg), WEIGHT, wrt=lambda p: p.mu, feedback=K)
        sol, seconds = _timed_solve(problem, problem.simulate(solutions["sensitivity"][0].trajectory.us), cfg)
        record["solves"][f"closed-loop {level}"] = {
            "seconds": seconds,
            "result": sol.status,
            "iterations": int(sol.stats.iterations),
        }
        progress(f"  {sol.status}, {int(sol.stats.iterations)} iterations, {seconds:.1f} s (compile included)")
        trajectories = {
            "standard": standard,
            "sensitivity": sensitivity,
            "closed-loop": paper.nominal(sol),
            "ensemble": ensemble_trajectory,
        }
        case = {}
        for method, trajectory in trajectories.items():
            E, _, diverged, _ = paper.sweep(trajectory, K, ratios)
            case[method] = {"E_position": np.where(diverged, np.nan, E), "diverged": diverged}
        cases[level] = case
        bounded = {m: int(np.sum(~c["diverged"])) for m, c in case.items()}
        everywhere = np.all([~c["diverged"] for c in case.values()], axis=0) & paper.off_nominal(ratios)
        means = {m: float(np.mean(c["E_position"][everywhere])) if everywhere.any() else None for m, c in case.items()}
        record["gains"][level] = {
            "bounded": bounded,
            "all_bounded_at": int(everywhere.sum()),
            "mean_E_where_all": means,
            "E_position": {m: c["E_position"] for m, c in case.items()},
        }
        progress(
            f"  {level} gain, of {len(ratios)} frictions bounded: "
            + ", ".join(f"{m} {b}" for m, b in bounded.items())
            + f"; mean E over the {int(everywhere.sum())} where all four are: "
            + ", ".join(f"{m} {v:.4f}" for m, v in means.items() if v is not None)
        )
    os.makedirs(out_dir, exist_ok=True)
    solves = record["solves"]
    timing = (
        f"solve times, compilation included: ensemble {solves['ensemble']['seconds']:.0f} s; closed-loop "
        f"sensitivity {solves['closed-loop medium']['seconds']:.0f} s (medium gains), "
        f"{solves['closed-loop high']['seconds']:.0f} s (high gains, the medium solve's compiled program)"
    )
    plotting.figure5(os.path.join(out_dir, "fig5.png"), ratios, cases, timing)
    paper._write_json(os.path.join(out_dir, "fig5.json"), record)
    progress(f"wrote {out_dir}/fig5.png, fig5.json")
    return record
