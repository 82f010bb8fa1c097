"""Benchmark 4, first against second order: the same optimum from a common basin, and the cost.

From zero controls the two orders take different paths and can end in different local minima
of the vehicle's problems (measured on the 351-point grid: 45.6924193 with order 2, 45.6805399
with order 1, each a minimum: started from the other's optimum, neither moves). So both start
here from one common point in one basin: Newton PRONTO from the problem's usual start (zero
controls for the standard problem; for the sensitivity problem, the standard optimum's controls
simulated with dX/dmu, `Problem.simulate`, as `jaxsens reproduce` starts it)
stopped at the loose tolerance -Dh.zeta < `START_TOL` (exact Newton steps). From there, to
-Dh.zeta < `TOL`, each variant of `VARIANTS`:

- `order 2, exact Hessian`: `pronto(descent=Newton(hessian="exact"))`, Newton's step of the discrete
  problem; the same compiled solve made the start (the tolerance is an argument of it);
- `order 2, sampled Hessian`: `pronto(descent=Newton(hessian="sampled"))`, continuous PRONTO's
  Hessian sampled at the nodes (cheaper per step, not the discrete problem's own);
- `order 2, BFGS`: `pronto(descent=BFGS())`, the Hessian's blocks estimated by damped
  BFGS updates from the first-order metric (no second derivatives; a convex model);
- `order 1`: `pronto(order=1)`, the paper's step.

Each record has the cost, iterations, `compile_s`, `run_s` (median of `repeats`), `peak_mem_mb`
and, for the second-order variants, `rel_cost_gap` = |cost / order 1's cost - 1| and
`iteration_ratio` = order 1's iterations / this one's. `report.targets` checks the orders claim
for exact Newton: the gap <= 1e-6 and several (>= 3) times fewer iterations.

    python benchmarks/orders.py [--quick]    (this benchmark alone; run_all.py runs it too)

Run alone, it exits with status 1 when exact Newton misses the claim on either problem.
"""

import os

import jax

jax.config.update("jax_enable_x64", True)

import common  # noqa: E402
import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import solve  # noqa: E402

import jaxsens  # noqa: E402
from jaxsens.models import viv  # noqa: E402

START_TOL = 1.0
TOL = 1e-10
VARIANTS = {
    "order 2, exact Hessian": dict(descent=jaxsens.Newton(hessian="exact"), max_steps=300),
    "order 2, sampled Hessian": dict(descent=jaxsens.Newton(hessian="sampled"), max_steps=300),
    "order 2, BFGS": dict(descent=jaxsens.BFGS(), max_steps=1000),
    "order 1": dict(descent=jaxsens.FirstOrder(), max_steps=3000),
}
MAKES_START = "order 2, exact Hessian"
PROBLEMS = ("standard", "sensitivity")


def config(quick):
    """The grid (141 points with --quick, else 351: the grid of `jaxsens reproduce --quick`),
    the repeats, and the time after which no further repeat starts."""
    return {"n_intervals": 140 if quick else 350, "repeats": 1 if quick else 3, "budget_s": 120}


def _compiled_solve(problem, guess, variant):
    """PRONTO `variant` compiled for `problem`, the tolerance an argument: (fn, compile_s)."""
    fn = eqx.filter_jit(
        lambda problem, guess, tol: jaxsens.pronto(problem, guess, tol=tol, throw=False, **VARIANTS[variant]),
        compiler_options=jaxsens.compiler_options(),
    )
    times, compiled = common.timed(lambda: fn.lower(problem, guess, jnp.asarray(TOL)).compile(), 1)
    return compiled, times[0]


def _save(path, trajectory):
    np.savez(path, ts=trajectory.ts, xs=trajectory.xs, us=trajectory.us)


def _load(path):
    f = np.load(path)
    return jaxsens.Trajectory(jnp.asarray(f["ts"]), jnp.asarray(f["xs"]), jnp.asarray(f["us"]))


def jaxsens_orders(n_intervals, sensitivity, variant, repeats, budget_s, start_file, standard_file=None):
    """Worker. `MAKES_START` first makes the common start (and saves it to `start_file`), the
    others read it; then `repeats` timed solves from the start to `TOL`."""
    problem = viv.problem(sensitivity=sensitivity, n_intervals=n_intervals)
    if variant == MAKES_START:
        N = n_intervals + 1
        if standard_file is None:  # zero controls, as the curve pronto makes of a control guess
            usual = jaxsens.Trajectory(problem.ts, jnp.broadcast_to(problem.x0, (N, problem.n)), jnp.zeros((N, 3)))
        else:
            usual = problem.simulate(jnp.asarray(np.load(standard_file)["us"]))
        compiled, compile_s = _compiled_solve(problem, usual, variant)
        loose = compiled(problem, usual, jnp.asarray(START_TOL))
        _save(start_file, loose.trajectory)
        start = loose.trajectory
        extra = {"start_cost": float(loose.cost), "start_iterations": int(loose.stats.iterations)}
    else:
        start = _load(start_file)
        compiled, compile_s = _compiled_solve(problem, start, variant)
        extra = {}
    times, sol = common.timed(
        lambda: jax.block_until_ready(compiled(problem, start, jnp.asarray(TOL))), repeats, budget_s
    )
    return {
        "compile_s": compile_s,
        "run_times": times,
        "cost": float(sol.cost),
        "iterations": int(sol.stats.iterations),
        "status": sol.status,
        **extra,
    }


def compare_orders(records):
    """Add `rel_cost_gap` and `iteration_ratio` (against order 1 on the same problem) to the
    second-order records."""
    for r in records:
        if r["implementation"] != "jaxsens order 1":
            first = next(
                p for p in records if p["benchmark"] == r["benchmark"] and p["implementation"] == "jaxsens order 1"
            )
            r["rel_cost_gap"] = abs(r["cost"] / first["cost"] - 1)
            r["iteration_ratio"] = first["iterations"] / max(r["iterations"], 1)
    return records


def run(quick, workdir, progress=print):
    """Both orders on both problems from their common start: records "orders/standard", "orders/sensitivity"."""
    cfg = config(quick)
    n = cfg["n_intervals"]
    records = []
    for name in PROBLEMS:
        sensitivity = name == "sensitivity"
        start_file = os.path.join(workdir, f"orders_start_{name}_{n}.npz")
        standard = solve.standard_optimum(workdir, n) if sensitivity else None
        for variant in VARIANTS:  # MAKES_START first
            progress(f"orders/{name}: jaxsens {variant} from the common start ({n + 1}-point grid)")
            result = common.isolated(
                "orders",
                "jaxsens_orders",
                n_intervals=n,
                sensitivity=sensitivity,
                variant=variant,
                repeats=cfg["repeats"],
                budget_s=cfg["budget_s"],
                start_file=start_file,
                standard_file=standard,
            )
            records.append(common.record(f"orders/{name}", f"jaxsens {variant}", result, n_intervals=n))
            r = records[-1]
            start = (
                f" (start: {r['start_iterations']} Newton iterations, cost {r['start_cost']:.6f})"
                if variant == MAKES_START
                else ""
            )
            progress(
                f"  cost {r['cost']:.10f} in {r['iterations']} iterations ({r['status']}), run {r['run_s']:.2f} s, "
                f"compile {r['compile_s']:.1f} s, {r['peak_mem_mb']:.0f} MB{start}"
            )
    return compare_orders(records)


if __name__ == "__main__":
    import argparse
    import sys
    import tempfile

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="the 141-point grid, one repeat")
    with tempfile.TemporaryDirectory(prefix="jaxsens-orders-") as workdir:
        records = run(parser.parse_args().quick, workdir)
    for r in records:
        if "rel_cost_gap" in r:
            print(
                f"{r['benchmark']}, {r['implementation']}: relative cost gap {r['rel_cost_gap']:.2e}, "
                f"order 1 iterations / these {r['iteration_ratio']:.1f}"
            )
    claim = [r for r in records if r["implementation"] == "jaxsens " + MAKES_START]
    sys.exit(0 if all(r["rel_cost_gap"] <= 1e-6 and r["iteration_ratio"] >= 3 for r in claim) else 1)
