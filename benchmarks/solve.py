"""Benchmark 2, optimization: jaxsens's PRONTO against CasADi + IPOPT on the vehicle's problems.

Both solve the vehicle model's problems on the same 701-point grid (141 with --quick) and discretization
(jaxsens: `viv.problem(...).with_constant_params()`, the vehicle's parameters compiled in as
constants, as they are in CasADi's expressions):
- "solve/standard": the tracking problem, from zero controls;
- "solve/sensitivity": the sensitivity-augmented problem (state [X, dX/dmu]), warm-started from
  the standard optimum's controls simulated open loop with dX/dmu (jaxsens: its order-2
  optimum's, `Problem.simulate`, as `jaxsens reproduce` does; IPOPT: its own optimum's, states
  from the same rollout).

Implementations (each in its own process, see `common.isolated`):
- `jaxsens order 2` / `jaxsens order 1`: `jaxsens.pronto(order=2 | 1, throw=False)` under
  `equinox.filter_jit`; `compile_s` is the time to trace and compile it, `run_s` the median
  of `repeats` calls of the compiled solve;
- `jaxsens order 2, Hessian every 2` (sensitivity problem): `pronto(descent=Newton(hessian_every=2))`,
  Newton's Lagrangian Hessian computed at every second iteration and reused at the next;
- `jaxsens order 2, BFGS`: `pronto(descent=BFGS())`, each interval's block of the
  Lagrangian Hessian estimated by damped BFGS updates (no second derivatives);
- `jaxsens order 2, BFGS, extrapolating search`: the same with `search=Armijo(max_step=4)`
  (after a full step, one trial at the quadratic fit's minimizer along the step);
- `jaxsens order 2, persistent cache`: the order-2 solve with JAX's persistent compilation
  cache (the CLI's settings) in a folder of its own, which a first process (one run, not
  timed) fills and a second one, timed, reads: its `compile_s` is what a warm cache leaves to
  do, tracing and lowering the solve and loading the executable; its `peak_mem_mb` the
  process's peak without XLA's compile;
- `ipopt`: `solve_ipopt.ipopt_solve` (`compile_s` is CasADi's build, `run_s` the median of
  `ipopt_repeats` solves from the same start: 3, or 1 with --quick).
Accuracy is the final `cost` (the same discrete cost for both); `cost_vs_ipopt` is
cost / IPOPT's cost - 1 and `ipopt_speedup` IPOPT's run_s / this run_s.
"""

import os
import shutil

import jax

jax.config.update("jax_enable_x64", True)

import common  # noqa: E402
import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import jaxsens  # noqa: E402
from jaxsens._cli import enable_persistent_cache  # noqa: E402
from jaxsens.models import viv  # noqa: E402

MAX_STEPS = 1000
CACHED = "jaxsens order 2, persistent cache"
REUSED = "jaxsens order 2, Hessian every 2"
BFGS = "jaxsens order 2, BFGS"
EXTRAPOLATING = "jaxsens order 2, BFGS, extrapolating search"
# The extrapolating search's largest step (`jaxsens.Armijo(max_step=...)`).
MAX_STEP = 4.0


def config(quick):
    """The grid (141 points with --quick, else 701) and the jaxsens and IPOPT repeats."""
    return {"n_intervals": 140 if quick else 700, "repeats": 3, "budget_s": 120, "ipopt_repeats": 1 if quick else 3}


def standard_file(workdir, n_intervals):
    """Where the jaxsens standard optimum (order 2, from zero controls) is kept for reuse."""
    return os.path.join(workdir, f"standard_{n_intervals}.npz")


def standard_optimum(workdir, n_intervals):
    """The jaxsens standard optimum's .npz (ts, xs, us), solved here if no worker saved it yet."""
    path = standard_file(workdir, n_intervals)
    if not os.path.exists(path):
        jaxsens_solve(n_intervals, sensitivity=False, order=2, repeats=1, save_file=path)
    return path


def jaxsens_solve(
    n_intervals,
    sensitivity,
    order,
    repeats,
    budget_s=None,
    guess_file=None,
    save_file=None,
    max_steps=MAX_STEPS,
    tol=1e-8,
    cache_dir=None,
    hessian_every=1,
    bfgs=False,
    max_step=1.0,
):
    """Worker: compile the PRONTO solve, then time `repeats` runs of it (fewer once they took
    `budget_s` seconds). With `cache_dir`, JAX's persistent compilation cache in that folder
    (with `jaxsens reproduce`'s settings) is read and written."""
    if cache_dir is not None:
        enable_persistent_cache(cache_dir)
    problem = viv.problem(sensitivity=sensitivity, n_intervals=n_intervals).with_constant_params()
    if guess_file is None:
        guess = jnp.zeros((n_intervals + 1, 3))
    else:
        guess = problem.simulate(jnp.asarray(np.load(guess_file)["us"]))
    if order == 1:
        descent = jaxsens.FirstOrder()
    else:
        descent = jaxsens.BFGS() if bfgs else jaxsens.Newton(hessian_every=hessian_every)
    solve = eqx.filter_jit(
        lambda problem, guess: jaxsens.pronto(
            problem,
            guess,
            descent=descent,
            max_steps=max_steps,
            tol=tol,
            throw=False,
            search=jaxsens.Armijo(max_step=max_step),
        ),
        compiler_options=jaxsens.compiler_options(),
    )
    compile_times, compiled = common.timed(lambda: solve.lower(problem, guess).compile(), 1)
    times, sol = common.timed(lambda: jax.block_until_ready(compiled(problem, guess)), repeats, budget_s)
    if save_file is not None:
        tr = sol.trajectory
        np.savez(save_file, ts=tr.ts, xs=tr.xs[:, :8], us=tr.us)
    return {
        "compile_s": compile_times[0],
        "run_times": times,
        "cost": float(sol.cost),
        "iterations": int(sol.stats.iterations),
        "status": sol.status,
    }


def plan(workdir, n, repeats, budget_s, ipopt_repeats=1):
    """(benchmark, implementation, module, function, kwargs), in an order that warm starts work."""
    standard = standard_file(workdir, n)
    ipopt_standard = os.path.join(workdir, f"ipopt_standard_{n}.npz")
    jx = dict(n_intervals=n, repeats=repeats, budget_s=budget_s)
    std2 = dict(jx, sensitivity=False, order=2)
    sens2 = dict(jx, sensitivity=True, order=2, guess_file=standard)
    cached = lambda kwargs, problem: dict(kwargs, cache_dir=os.path.join(workdir, f"jax_cache_{problem}_{n}"))
    return [
        ("solve/standard", "jaxsens order 2", "solve", "jaxsens_solve", dict(std2, save_file=standard)),
        ("solve/standard", CACHED, "solve", "jaxsens_solve", cached(std2, "standard")),
        ("solve/standard", BFGS, "solve", "jaxsens_solve", dict(std2, bfgs=True)),
        ("solve/standard", EXTRAPOLATING, "solve", "jaxsens_solve", dict(std2, bfgs=True, max_step=MAX_STEP)),
        ("solve/standard", "jaxsens order 1", "solve", "jaxsens_solve", dict(jx, sensitivity=False, order=1)),
        (
            "solve/standard",
            "ipopt",
            "solve_ipopt",
            "ipopt_solve",
            dict(n_intervals=n, sensitivity=False, repeats=ipopt_repeats, save_file=ipopt_standard),
        ),
        ("solve/sensitivity", "jaxsens order 2", "solve", "jaxsens_solve", sens2),
        ("solve/sensitivity", CACHED, "solve", "jaxsens_solve", cached(sens2, "sensitivity")),
        ("solve/sensitivity", REUSED, "solve", "jaxsens_solve", dict(sens2, hessian_every=2)),
        ("solve/sensitivity", BFGS, "solve", "jaxsens_solve", dict(sens2, bfgs=True)),
        ("solve/sensitivity", EXTRAPOLATING, "solve", "jaxsens_solve", dict(sens2, bfgs=True, max_step=MAX_STEP)),
        (
            "solve/sensitivity",
            "jaxsens order 1",
            "solve",
            "jaxsens_solve",
            dict(jx, sensitivity=True, order=1, guess_file=standard),
        ),
        (
            "solve/sensitivity",
            "ipopt",
            "solve_ipopt",
            "ipopt_solve",
            dict(n_intervals=n, sensitivity=True, repeats=ipopt_repeats, guess_file=ipopt_standard),
        ),
    ]


def compare_to_ipopt(records):
    """Add `cost_vs_ipopt` and `ipopt_speedup` to every record, per benchmark."""
    for r in records:
        ipopt = next(p for p in records if p["benchmark"] == r["benchmark"] and p["implementation"] == "ipopt")
        r["cost_vs_ipopt"] = r["cost"] / ipopt["cost"] - 1
        r["ipopt_speedup"] = ipopt["run_s"] / r["run_s"]
    return records


def run(quick, workdir, progress=print, only=None):
    """Every solve: a list of records (benchmarks "solve/standard", "solve/sensitivity"). With
    `only` (implementation names), those and what they are compared with or started from:
    IPOPT and the standard order-2 solve."""
    cfg = config(quick)
    n = cfg["n_intervals"]
    records = []
    for benchmark, name, module, function, kwargs in plan(
        workdir, n, cfg["repeats"], cfg["budget_s"], cfg["ipopt_repeats"]
    ):
        if only is not None and name not in only and module != "solve_ipopt" and "save_file" not in kwargs:
            continue
        progress(f"{benchmark}: {name} ({n + 1}-point grid)")
        if "cache_dir" in kwargs:  # an empty cache, filled by a process of its own
            shutil.rmtree(kwargs["cache_dir"], ignore_errors=True)
            common.isolated(module, function, **dict(kwargs, repeats=1))
        result = common.isolated(module, function, **kwargs)
        records.append(common.record(benchmark, name, result, n_intervals=n))
        r = records[-1]
        progress(
            f"  cost {r['cost']:.6f} in {r['iterations']} iterations ({r['status']}), "
            f"run {r['run_s']:.2f} s, compile {r['compile_s']:.1f} s, {r['peak_mem_mb']:.0f} MB"
        )
    return compare_to_ipopt(records)


if __name__ == "__main__":
    import argparse
    import tempfile

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="the 141-point grid")
    parser.add_argument(
        "--only",
        nargs="+",
        metavar="IMPLEMENTATION",
        help="these implementations (with IPOPT and the standard order-2 solve), e.g. "
        f"--only '{BFGS}' '{EXTRAPOLATING}'",
    )
    args = parser.parse_args()
    known = {name for _, name, *_ in plan("", 0, 1, None)}
    if args.only is not None and not set(args.only) <= known:
        parser.error(f"unknown implementation(s) {sorted(set(args.only) - known)}; known: {sorted(known)}")
    with tempfile.TemporaryDirectory(prefix="jaxsens-solve-") as workdir:
        records = run(args.quick, workdir, only=args.only)
    for r in records:
        print(
            f"{r['benchmark']}, {r['implementation']}: cost {r['cost']:.6f} ({100 * r['cost_vs_ipopt']:+.3f}% "
            f"vs IPOPT), run {r['run_s']:.2f} s, IPOPT time / this {r['ipopt_speedup']:.1f}x"
        )
