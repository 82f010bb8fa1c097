"""The vehicle with bounded inputs: the standard and the sensitivity problem of `paper` under
|F| <= F_MAX, |Psi| <= PSI_MAX, |nu| <= NU_MAX (about a third of what the unconstrained optima
use at the hairpins), each solved by the barrier method from the unconstrained optimum (which
violates the bounds), and the friction sweep of the medium-gain loop along both (each
trajectory with TV-LQR gains designed around itself, `paper`'s "own" protocol).

`run(out_dir, solutions_file)` writes `bounded.png` (the controls against their bounds,
unconstrained and bounded) and `bounded.json`; `jaxsens bounded` runs it.
"""

import os
import time

import jax
import jax.numpy as jnp
import numpy as np

from .._barrier import Barrier
from .._constraints import Bounds
from .._jit import jit
from .._newton import Newton
from .._problem import Problem
from .._pronto import pronto
from . import paper

U_MAX = np.array([150.0, 0.3, 1.0])  # thrust F (N), steering Psi (rad), the mass's acceleration nu (m/s^2)
CONTROLS = ("thrust F [N]", "steering Psi [rad]", "mass acceleration nu [m/s^2]")


def bounded(problem: Problem) -> Problem:
    """`problem` with |u_i| <= U_MAX_i."""
    u_max = jnp.asarray(U_MAX, problem.x0.dtype)
    return Problem(
        problem.dynamics,
        problem.cost,
        problem.x0,
        problem.ts,
        problem.params,
        solver=problem.solver,
        substeps=problem.substeps,
        constraints=[Bounds(u_min=-u_max, u_max=u_max)],
    )


DESCENTS = {"standard": Newton(), "sensitivity": paper.SENSITIVITY_DESCENT}  # as `paper` solves them


@jit
def _solve(problem, guess, descent):
    return pronto(problem, guess, descent=descent, max_steps=200, barrier=Barrier(weight=1.0), throw=False)


def run(out_dir, solutions_file, progress=print) -> dict:
    """Solve both bounded problems from the optima in `solutions_file` (a reproduction's
    `solutions.eqx`, of either grid), sweep friction under the medium gains along each, and
    write `bounded.png` and `bounded.json` into `out_dir`."""
    from .. import plotting

    quick, solutions = paper.load_saved(solutions_file)
    cfg = paper.config(quick)
    ratios = jnp.linspace(0.55, 1.75, cfg["n_ratios"])
    record = {"u_max": U_MAX.tolist(), "config": {**cfg, "quick": quick}, "ratios": ratios, "solves": {}}
    controls = {}
    for method in paper.METHODS:
        free = solutions[method][0]
        problem = bounded(solutions["problems"][method])
        t0 = time.perf_counter()
        sol = jax.block_until_ready(_solve(problem, free.trajectory, DESCENTS[method]))
        seconds = time.perf_counter() - t0
        trajectory = paper.nominal(sol)
        E = {}
        for name, along in (("bounded", trajectory), ("unconstrained", paper.nominal(free))):
            errors, _, diverged, _ = paper.sweep(along, paper.gains(along, "medium"), ratios)
            E[name] = np.where(diverged, np.nan, errors)
        off = paper.off_nominal(ratios)
        record["solves"][method] = {
            "cost": float(sol.cost),
            "unconstrained_cost": float(free.cost),
            "tracking": float(solutions["problems"]["standard"].cost_of(trajectory)),
            "result": sol.status,
            "max_violation": float(sol.max_violation),
            "stage_iterations": np.asarray(sol.stage_iterations).tolist(),
            "seconds": seconds,
            "unconstrained_peak": np.max(np.abs(np.asarray(free.trajectory.us)), axis=0).tolist(),
            "E_medium": E["bounded"],
            "E_medium_unconstrained": E["unconstrained"],
            "mean_E_medium": float(np.nanmean(E["bounded"][off])),
            "mean_E_medium_unconstrained": float(np.nanmean(E["unconstrained"][off])),
        }
        controls[method] = (np.asarray(free.trajectory.us), np.asarray(sol.trajectory.us))
        s = record["solves"][method]
        progress(
            f"  {method:11s} bounded: cost {s['cost']:.4f} (unconstrained {s['unconstrained_cost']:.4f}), "
            f"{s['result']}, max violation {s['max_violation']:.1e}, descent steps per stage "
            f"{s['stage_iterations']}, {seconds:.1f} s (compile included); medium-gain mean E "
            f"{s['mean_E_medium']:.4f} (unconstrained {s['mean_E_medium_unconstrained']:.4f})"
        )
    os.makedirs(out_dir, exist_ok=True)
    ts = np.asarray(solutions["problems"]["standard"].ts)
    plotting.bounded_controls(os.path.join(out_dir, "bounded.png"), ts, controls, U_MAX, CONTROLS)
    paper._write_json(os.path.join(out_dir, "bounded.json"), record)
    progress(f"wrote {out_dir}/bounded.png, bounded.json")
    return record
