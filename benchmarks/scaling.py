"""Benchmark 3, scaling: PRONTO's time per iteration against the grid, the sweep's against the batch.

- "scaling/pronto_iteration": the standard problem on n_intervals in (140, 350, 700, 1400), from
  zero controls, first-order PRONTO with `max_steps=5, tol=0` (so it always takes 5 steps);
  `run_s` is the compiled solve's median time divided by its iterations (the initial projection
  is spread over the 5 steps). Accuracy: the cost after 5 steps.
- "scaling/sweep": the friction sweep of `sweep.py` at dt = 0.01 s (RK4, one step per
  interval) for 10, 100, 1000 and 10000 rollouts, jaxsens against numpy batched; accuracy as in
  `sweep.py` (5 reference rollouts spread over each batch's frictions).
Each point runs in its own process (`common.isolated`).
"""

import common
import solve
import sweep

STEPS = 5
SUBSTEPS = 1


def config(quick):
    """The sizes (fewer and smaller with --quick) and the repeats."""
    if quick:
        return {"grids": (140, 350), "batches": (10, 100), "sweep_grid": 140, "repeats": 1}
    return {
        "grids": (140, 350, 700, 1400),
        "batches": (10, 100, 1000, 10000),
        "sweep_grid": sweep.N_INTERVALS,
        "repeats": 3,
    }


def pronto_iteration(n_intervals, repeats):
    """Worker: seconds per first-order PRONTO iteration on an `n_intervals` grid."""
    out = solve.jaxsens_solve(n_intervals, sensitivity=False, order=1, repeats=repeats, max_steps=STEPS, tol=0.0)
    out["run_times"] = [t / out["iterations"] for t in out["run_times"]]
    return out


def iteration_records(cfg, progress):
    records = []
    for n in cfg["grids"]:
        result = common.isolated("scaling", "pronto_iteration", n_intervals=n, repeats=cfg["repeats"])
        records.append(common.record("scaling/pronto_iteration", "jaxsens order 1", result, n_intervals=n))
        progress(
            f"  {n + 1:5d} grid points: {records[-1]['run_s'] * 1e3:8.2f} ms per iteration, "
            f"compile {records[-1]['compile_s']:.1f} s"
        )
    return records


def sweep_records(cfg, workdir, progress):
    n = cfg["sweep_grid"]
    nominal = sweep.nominal_file(workdir, n)
    records = []
    for B in cfg["batches"]:
        paths = {
            "nominal_file": nominal,
            "reference_file": sweep.reference_file(workdir, nominal, B),
            "substeps": SUBSTEPS,
        }
        repeats = cfg["repeats"] if B <= 1000 else 1  # 10000 rollouts: about 4 s (jaxsens) and 10 s (numpy)
        for name, module, function in (
            ("jaxsens", "sweep", "jaxsens_sweep"),
            ("numpy batched", "numpy_viv", "batched"),
        ):
            result = common.isolated(module, function, **paths, repeats=repeats)
            records.append(
                common.record(
                    "scaling/sweep",
                    name,
                    result,
                    n_rollouts=B,
                    n_intervals=n,
                    integrator=sweep.INTEGRATORS[SUBSTEPS],
                    dt=10.0 / (n * SUBSTEPS),
                )
            )
            progress(f"  {B:6d} rollouts, {name:14s}: {records[-1]['run_s']:9.4f} s")
    return records


def run(quick, workdir, progress=print):
    """Both scalings: a list of records."""
    cfg = config(quick)
    progress("scaling: time per PRONTO iteration against the grid")
    records = iteration_records(cfg, progress)
    progress("scaling: sweep time against the number of rollouts")
    return records + sweep_records(cfg, workdir, progress)
