"""The paper's experiments on the variable-inertia vehicle (`docs/vehicle.md`): Figures 1, 3 and 4.

1. Solve the standard tracking problem and the sensitivity-augmented one (state [X, dX/dmu],
   Q_bar = blkdiag(Q, I8)), the latter warm-started from the former.
2. Feedback designs (time-varying LQR on the plain vehicle, terminal weight P): none, medium
   (Q, 50 R), high (Q, R) and partial-state (medium, theta and theta' columns zeroed), under two
   protocols: "shared" (the paper's: gains around the standard optimum, used with both
   feedforwards) and "own" (its footnote 4: each trajectory with gains around itself).
3. Sweep friction mu = r mu0 over r in [0.55, 1.75] with the tracking law
   `U = U*(t) + K(t) (X*(t) - X(t))`, one vmapped call per case, and measure
   `E(r) = sqrt( integral ||(x, y) - (x*, y*)||^2 dt )` (and the same over the full state).
A rollout that goes non-finite or leaves the path by more than `DIVERGED_M` is flagged as
diverged: reported as such, never plotted as a number.
"""

import json
import os
import platform
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._bfgs import BFGS
from .._descent import AbstractDescent
from .._jit import jit
from .._newton import Newton
from .._pronto import pronto
from .._scalarize import scalarize
from .._search import Armijo
from .._simulate import l2_error, rollout
from .._solution import RESULTS, Solution
from .._sweep import sweep as sharded_sweep
from .._trajectory import Trajectory
from .._tvlqr import tvlqr
from ..models import viv

RATIOS_FIG1 = (0.55, 0.70, 0.85, 1.25, 1.50, 1.75)
DIVERGED_M = 5.0
FEEDBACK = {"none": None, "medium": 50.0, "high": 1.0, "partial": 50.0}
PARTIAL_MASK = np.array([1, 1, 0, 1, 1, 1, 0, 1])  # no theta, theta' feedback
PROTOCOLS = ("shared", "own")
METHODS = ("standard", "sensitivity")


def config(quick: bool) -> dict:
    """The run's size: `quick` halves the grid, warm-starts the sensitivity problem from the
    standard optimum of the cheapest manoeuvre only instead of all 4, and sweeps 13 frictions
    instead of 49."""
    return {
        "n_intervals": 350 if quick else 700,
        "n_ratios": 13 if quick else 49,
        "max_steps": 200 if quick else 300,
        "sensitivity_starts": 1 if quick else len(MANOEUVRES),
    }


def _compile(fn, *args):
    """Compile a jitted `fn` for `args` ahead of time: (compiled, seconds)."""
    t0 = time.perf_counter()
    compiled = fn.lower(*args).compile()
    return compiled, time.perf_counter() - t0


def _run(compiled, *args):
    """(result, seconds) of a compiled call."""
    t0 = time.perf_counter()
    out = jax.block_until_ready(compiled(*args))
    return out, time.perf_counter() - t0


# The guides' shift (m): the optima move the mass about 0.35 m; at 0.33 one guide lost its manoeuvre.
MASS_SHIFT = 0.45
MANOEUVRES = {"front, front": (1, 1), "front, back": (1, -1), "back, front": (-1, 1), "back, back": (-1, -1)}
# The vehicle as the feedback design and the sweeps evaluate it (as `viv.problem` does).
VEHICLE = scalarize(viv.dynamics)


# The sensitivity solves' second-order model: damped BFGS blocks instead of Newton's exact
# Hessian, which needs third derivatives of the vehicle and is most of each iteration. The
# four warm starts end in neighbouring minima of the same manoeuvres as exact Newton's
# (`benchmarks/sensitivity_variants.py` compares them).
SENSITIVITY_DESCENT = BFGS()
# Their line search extrapolates after a full step (`Armijo(max_step=...)`): along BFGS's steps
# the cost falls 1.3-1.5 times as much as the blocks predict.
SENSITIVITY_SEARCH = Armijo(max_step=4.0)


@jit
def _solve(problem, guess, max_steps, descent: AbstractDescent = Newton(), search=None):
    """Second-order PRONTO, the faster order on both problems once compiled: `Newton()` (the
    standard solves) or `SENSITIVITY_DESCENT`, with `SENSITIVITY_SEARCH` as `search` (None:
    `Armijo()`): on each problem the fastest of the jaxsens variants timed in the benchmarks
    that reach the lowest of their minima. The CLI keeps compiled solves in JAX's persistent
    cache."""
    return pronto(problem, guess, descent=descent, max_steps=max_steps, search=search, throw=False)


def _cheapest_first(solutions) -> list[int]:
    """Indices of `solutions` by cost, the solves that did not succeed last."""
    costs = [float(s.cost) if s.result == RESULTS.successful else np.inf for s in solutions]
    return [int(i) for i in np.argsort(costs, kind="stable")]


def _converged_costs(solutions) -> list[float]:
    """Each solve's cost, NaN where it did not succeed."""
    return [float(s.cost) if s.result == RESULTS.successful else float("nan") for s in solutions]


def _problem(cfg, **kwargs):
    """`viv.problem` on the run's grid, its parameters compiled into the solves as constants
    (`Problem.with_constant_params`: the BFGS sensitivity solve takes 1.2x less time)."""
    return viv.problem(n_intervals=cfg["n_intervals"], **kwargs).with_constant_params()


def _problems(cfg) -> dict:
    """The standard and the sensitivity problem on the run's grid."""
    return {"standard": _problem(cfg), "sensitivity": _problem(cfg, sensitivity=True)}


def _sensitivity_guess(problem, solution) -> Trajectory:
    """The standard optimum `solution` as a trajectory of the sensitivity `problem`: its
    controls simulated open loop with dX/dmu, so the solve's first iterate is that optimum
    (to rounding) with its own sensitivity."""
    return problem.simulate(solution.trajectory.us)


def _mass_at_hairpins(solution) -> list[float]:
    """Mc (m) at the middle of each hairpin: which manoeuvre a solve ended in."""
    tr = solution.trajectory
    return [float(tr.evaluate(t)[0][3]) for t in viv.HAIRPIN_TIMES]


def solve(quick: bool = False, progress=print, descent=SENSITIVITY_DESCENT, search=SENSITIVITY_SEARCH) -> dict:
    """Solve the standard and the sensitivity problems; returns solutions, problems and timings.

    The local minima found are manoeuvres of the movable mass at the two hairpins (to the front
    or to the back at each, `MANOEUVRES`), and worse ones that leave it near the centre: from
    zero controls PRONTO stops 1.6% above the best one found and IPOPT 3.2%, and white-noise
    guesses reach the best one rarely (2 of 24 on the 351-point grid,
    `benchmarks/random_starts.py`). So the standard problem is solved from zero controls and
    from each manoeuvre: first the guide problem whose reference asks for it
    (`viv.Reference`, mass shifted by `MASS_SHIFT` at each hairpin) from zero controls, then the
    real problem from the guide's optimum; all by one compiled Newton solve (exact Hessian),
    the cheapest optimum kept. The sensitivity problem's best manoeuvre is not the standard
    problem's, so it is solved from each manoeuvre's standard optimum (the
    `config(quick)["sensitivity_starts"]` cheapest manoeuvres) taken whole, states and
    sensitivity included (`_sensitivity_guess`), by second-order PRONTO with BFGS blocks
    (`descent`, default `SENSITIVITY_DESCENT`) and the extrapolating line search (`search`,
    default `SENSITIVITY_SEARCH`), the cheapest kept.
    """
    cfg = config(quick)
    problems = _problems(cfg)
    standard, sensitive = problems["standard"], problems["sensitivity"]
    N = standard.ts.shape[0]
    out: dict[str, Any] = {"problems": problems}
    zeros = jnp.zeros((N, 3), standard.x0.dtype)
    progress(
        f"standard problem ({N} grid points): Newton solves from zero controls and from "
        f"{len(MANOEUVRES)} manoeuvres of the mass (guide problem, then the real one)"
    )
    t0 = time.perf_counter()
    # The sensitivity solve is built in a thread while the standard one is compiled and run,
    # and independent solves run side by side: XLA compiles and runs outside Python's lock, and
    # a solve keeps about one core busy. JAX's tracing holds the lock, so the standard solve
    # is traced first: traced side by side, the two tracings finished together, and the
    # standard solves waited for the sensitivity one's.
    builder, pool = ThreadPoolExecutor(1), ThreadPoolExecutor(os.cpu_count() or 1)
    like = Trajectory(sensitive.ts, jnp.zeros((N, sensitive.n), zeros.dtype), zeros)
    t_build = time.perf_counter()
    lowered = _solve.lower(standard, zeros, cfg["max_steps"])
    building = builder.submit(_compile, _solve, sensitive, like, cfg["max_steps"], descent, search)
    solve_standard = lowered.compile()
    compile_s = time.perf_counter() - t_build

    def manoeuvre(signs):
        """The guide problem's optimum from zero controls, then the real problem's from it."""
        guide = _problem(cfg, mass_shift=MASS_SHIFT * np.asarray(signs))
        found, guide_s = _run(solve_standard, guide, zeros, cfg["max_steps"])
        sol, run_s = _run(solve_standard, standard, found.trajectory.us, cfg["max_steps"])
        return found, (sol, guide_s + run_s)

    from_zero = pool.submit(_run, solve_standard, standard, zeros, cfg["max_steps"])
    guided = {name: pool.submit(manoeuvre, signs) for name, signs in MANOEUVRES.items()}
    runs = {"zero controls": from_zero.result()} | {name: f.result()[1] for name, f in guided.items()}
    guides = {name: f.result()[0] for name, f in guided.items()}
    names = list(runs)
    ranked = [names[i] for i in _cheapest_first([runs[k][0] for k in names])]
    best = ranked[0]
    out["multistart"] = {
        "starts": names,
        "costs": _converged_costs([runs[k][0] for k in names]),
        "iterations": [int(runs[k][0].stats.iterations) for k in names],
        "guide_costs": _converged_costs([guides[k] for k in MANOEUVRES]),
        "mass_at_hairpins": [_mass_at_hairpins(runs[k][0]) for k in names],
        "best": best,
        "wall_s": time.perf_counter() - t0,
    }
    for k, c, mc in zip(names, out["multistart"]["costs"], out["multistart"]["mass_at_hairpins"]):
        cost = f"{c:.6f}" if np.isfinite(c) else "not converged"
        progress(f"  {k:13s}: {cost}, mass at the hairpins {np.round(mc, 2).tolist()} m")
    sol, run_s = runs[best]
    out["standard"] = (sol, compile_s, run_s)
    progress(
        f"  best: {best}, {float(sol.cost):.6f} ({int(sol.stats.iterations)} iterations, "
        f"{run_s:.2f} s with its guide, compile {compile_s:.1f} s)"
    )
    starts = [k for k in ranked if k in MANOEUVRES][: cfg["sensitivity_starts"]]
    progress(f"sensitivity problem: warm starts from the standard optima of {starts}")
    # While the sensitivity solve builds, the sweeps compile on the standard optimum (the
    # sensitivity optimum's nominal part has the same shapes, so `evaluate` finds them compiled).
    warming = pool.submit(_compile_evaluation, standard, nominal(sol), cfg)
    solve_sensitive, compile_s = building.result()

    def warm_start(k):
        return _run(
            solve_sensitive, sensitive, _sensitivity_guess(sensitive, runs[k][0]), cfg["max_steps"], descent, search
        )

    warm = {k: pool.submit(warm_start, k) for k in starts}
    warm = {k: f.result() for k, f in warm.items()}
    warming.result()
    builder.shutdown()
    pool.shutdown()
    finals = _converged_costs([warm[k][0] for k in starts])
    best_s = starts[_cheapest_first([warm[k][0] for k in starts])[0]]
    out["multistart"]["sensitivity"] = {
        "from": starts,
        "costs": finals,
        "best": best_s,
        "mass_at_hairpins": [_mass_at_hairpins(warm[k][0]) for k in starts],
    }
    sol_s, run_s = warm[best_s]
    out["sensitivity"] = (sol_s, compile_s, run_s)
    progress(
        f"  costs {np.round(finals, 4).tolist()}: best {float(sol_s.cost):.6f} (from the {best_s} "
        f"optimum, {int(sol_s.stats.iterations)} iterations, {run_s:.2f} s; built in {compile_s:.1f} s "
        f"alongside the standard solves)"
    )
    return out


SOLUTIONS_FILE = "solutions.eqx"


def save_solutions(path, solutions: dict):
    """Write the standard and sensitivity `Solution`s of `solve` to `path` (equinox leaves)."""
    eqx.tree_serialise_leaves(path, tuple(solutions[m][0] for m in METHODS))


def load_solutions(path, quick: bool = False) -> dict:
    """The `Solution`s that `save_solutions` wrote (e.g. `jaxsens reproduce`'s
    `solutions.eqx`), as `solve` returns them (without timings or the multistart's record);
    `quick=True` for a `jaxsens reproduce --quick` run's."""
    cfg = config(quick)
    problems = _problems(cfg)
    like = tuple(Solution.like(problems[m].ts, problems[m].n, 3, cfg["max_steps"]) for m in METHODS)
    try:
        loaded = eqx.tree_deserialise_leaves(path, like)
    except RuntimeError as e:
        if "changed shape" not in str(e):  # equinox's words for a leaf of another shape on disk
            raise
        raise ValueError(
            f"{path} holds solutions of another grid than `quick={quick}`'s "
            f"({cfg['n_intervals'] + 1} points): pass `quick={not quick}` for a "
            f"`jaxsens reproduce{'' if quick else ' --quick'}` run's file."
        ) from e
    return {"problems": problems, **{m: (sol, None, None) for m, sol in zip(METHODS, loaded)}}


def load_saved(path) -> tuple[bool, dict]:
    """The `Solution`s in `path` (as `load_solutions` returns them) of either grid, and whether
    it is the quick one's."""
    try:
        return False, load_solutions(path)
    except ValueError:  # the other grid's file
        return True, load_solutions(path, quick=True)


def nominal(solution) -> Trajectory:
    """The optimal trajectory of `solution` on the vehicle's own 8 states (drops dX/dmu; for
    any problem and trajectory, `jaxsens.nominal(problem, trajectory)` does the same)."""
    tr = solution.trajectory
    return Trajectory(tr.ts, tr.xs[:, :8], tr.us)


def gains(trajectory: Trajectory, feedback: str):
    """The evaluation feedback of `docs/vehicle.md` along the vehicle's trajectory `trajectory` (its 8
    states: `nominal(solution)`): K(t_k), shape (N, 3, 8), for `feedback` one of `FEEDBACK`."""
    if feedback not in FEEDBACK:
        raise ValueError(f"`feedback` must be one of {list(FEEDBACK)}, got {feedback!r}.")
    if trajectory.n != 8:
        raise ValueError(
            f"`trajectory` has {trajectory.n} states, the vehicle 8: for a sensitivity "
            f"solution pass `paper.nominal(solution)` (or `jaxsens.nominal(problem, trajectory)`)."
        )
    scale = FEEDBACK[feedback]
    if scale is None:
        return jnp.zeros((trajectory.ts.shape[0], 3, 8), trajectory.xs.dtype)
    K = _tvlqr(trajectory, jnp.asarray(scale, trajectory.xs.dtype))
    return K * PARTIAL_MASK if feedback == "partial" else K


@jit
def _tvlqr(trajectory, scale):
    # `scale` is an array, so one compiled design serves every gain level
    return tvlqr(VEHICLE, trajectory, viv.Q, scale * viv.R, viv.P, viv.Params())


def sweep(trajectory: Trajectory, K, ratios):
    """Rollouts at mu = r mu0 for every r under the gains `K`, as numpy arrays: E(r) (position
    error, m s^(1/2)), E_full(r) (over the full state), diverged(r), and the paths (x, y), shape
    (len(ratios), N, 2). One `jaxsens.sweep`: a vmapped call in one process; after
    `jax.distributed.initialize()` each process computes its share of the frictions and every
    process gets the whole arrays. A diverged rollout's E can still be a number (a path that
    left by more than `DIVERGED_M` and came back finite): mask it with `diverged`, as
    `evaluate` does."""
    ratios = jnp.asarray(ratios)
    return sharded_sweep(_rollout, ratios, (trajectory, K), chunk_size=ratios.shape[0], gather=True)


def _rollout(r, trajectory, K):
    base = viv.Params()
    sim = rollout(VEHICLE, trajectory, K, eqx.tree_at(lambda p: p.mu, base, r * base.mu))
    gap = jnp.max(jnp.linalg.norm(sim.xs[:, :2] - trajectory.xs[:, :2], axis=-1))
    diverged = ~jnp.all(jnp.isfinite(sim.xs)) | ~(gap < DIVERGED_M)
    return l2_error(sim, trajectory, (0, 1)), l2_error(sim, trajectory), diverged, sim.xs[:, :2]


def _compile_evaluation(standard, trajectory: Trajectory, cfg: dict):
    """Compile `evaluate`'s feedback design and sweeps along `trajectory`, and the standard
    problem's cost of it (`run`'s records), by running them once."""
    jax.block_until_ready(standard.cost_of(trajectory))
    K = gains(trajectory, "medium")
    for ratios in (jnp.linspace(0.55, 1.75, cfg["n_ratios"]), jnp.asarray(RATIOS_FIG1)):
        sweep(trajectory, K, ratios)


def evaluate(solutions: dict, quick: bool = False, progress=print) -> dict:
    """Every method x feedback x protocol sweep (see the module docstring)."""
    cfg = config(quick)
    ratios = jnp.linspace(0.55, 1.75, cfg["n_ratios"])
    trajs = {m: nominal(solutions[m][0]) for m in METHODS}
    results = {"ratios": np.asarray(ratios), "paths": {}, "sweeps": {}}
    for protocol in PROTOCOLS:
        results["sweeps"][protocol] = {}
        for feedback in FEEDBACK:
            t0 = time.perf_counter()
            case = {}
            for method in METHODS:
                around = trajs["standard"] if protocol == "shared" else trajs[method]
                E, E_full, diverged, _ = sweep(trajs[method], gains(around, feedback), ratios)
                case[method] = {
                    "E_position": np.where(diverged, np.nan, E),
                    "E_state": np.where(diverged, np.nan, E_full),
                    "diverged": np.asarray(diverged),
                }
            results["sweeps"][protocol][feedback] = case
            progress(
                f"  sweep {protocol:6s} {feedback:7s}: {len(ratios)} frictions x 2 methods, "
                f"{time.perf_counter() - t0:.2f} s"
            )
    fig1 = jnp.asarray(RATIOS_FIG1)
    for method in METHODS:
        results["paths"][method] = np.asarray(sweep(trajs[method], gains(trajs[method], "none"), fig1)[3])
    return results


def _solve_record(problems, name, entry) -> dict:
    sol, compile_s, run_s = entry
    record = {
        "cost": float(sol.cost),
        "iterations": int(sol.stats.iterations),
        "result": sol.status,
        "run_s": run_s,
        "compile_s": compile_s,
    }
    if name == "sensitivity":
        tracking = problems["standard"].cost_of(nominal(sol))
        record.update(tracking=float(tracking), sensitivity=float(sol.cost - tracking))
    else:
        record.update(tracking=float(sol.cost), sensitivity=0.0)
    return record


def off_nominal(ratios) -> np.ndarray:
    """Where the friction ratio is not 1 (the nominal itself, E = 0, which the means leave out)."""
    return np.abs(np.asarray(ratios) - 1.0) > 1e-9


def claims(results: dict) -> dict:
    """The paper's claims, checked on the sweeps (r = 1 excluded), as they come out: per case
    each method's mean E over its bounded runs, and `ratio_where_both`, the sensitivity
    trajectory's mean E over the standard one's on the `both_bounded` frictions where neither
    diverged (the means over each method's own bounded runs compare different sets)."""
    off = off_nominal(results["ratios"])
    out = {}
    for protocol, cases in results["sweeps"].items():
        for fb, case in cases.items():
            Es = np.asarray(case["standard"]["E_position"])[off]
            Ex = np.asarray(case["sensitivity"]["E_position"])[off]
            both = np.isfinite(Es) & np.isfinite(Ex)
            out[f"{protocol}/{fb}"] = {
                "sensitivity_lower_at": int(np.sum(Ex[both] < Es[both])),
                "of": int(off.sum()),
                "mean_E_standard": float(np.nanmean(Es)) if np.isfinite(Es).any() else None,
                "mean_E_sensitivity": float(np.nanmean(Ex)) if np.isfinite(Ex).any() else None,
                "both_bounded": int(both.sum()),
                "ratio_where_both": float(np.mean(Ex[both]) / np.mean(Es[both])) if both.any() else None,
                "diverged_standard": int(np.sum(~np.isfinite(Es))),
                "diverged_sensitivity": int(np.sum(~np.isfinite(Ex))),
            }
    return out


def summary_table(checked: dict) -> str:
    lines = [
        "| gains | feedback | mean E standard | mean E sensitivity | ratio where both bounded | sensitivity lower where both bounded | diverged (std / sens) |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for key, c in checked.items():
        protocol, fb = key.split("/")
        s, x = c["mean_E_standard"], c["mean_E_sensitivity"]
        ratio = f"{c['ratio_where_both']:.3f}" if c["ratio_where_both"] is not None else "-"
        fmt = lambda v: f"{v:.4f}" if v is not None else "all diverged"
        lines.append(
            f"| {protocol} | {fb} | {fmt(s)} | {fmt(x)} | {ratio} | "
            f"{c['sensitivity_lower_at']}/{c['both_bounded']} | {c['diverged_standard']} / {c['diverged_sensitivity']} |"
        )
    return "\n".join(lines)


def _jsonable(x):
    """`x` for `json.dump`: arrays as (nested) lists, and every non-finite float as None (JSON
    has no nan)."""
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (np.ndarray, jax.Array)):
        return _jsonable(np.asarray(x).tolist())
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, float) and not np.isfinite(x):
        return None
    return x


def _machine() -> dict:
    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "jax": jax.__version__,
        "backend": jax.default_backend(),
        "processes": jax.process_count(),
    }


def _write_json(path, record: dict):
    with open(path, "w") as f:
        json.dump(_jsonable(record), f, indent=1)


def run(out_dir, quick: bool = False, progress=print) -> dict:
    """The whole reproduction: solves, sweeps, `fig1.png`, `fig3.png`, `fig4.png`, `results.json`,
    and the optimal `Solution`s in `solutions.eqx` (read back with `load_solutions`). After
    `jax.distributed.initialize()`, every process solves (the same problems, to the same optima)
    and computes its share of the sweeps; only process 0 writes the files."""
    from .. import plotting

    t_start = time.perf_counter()
    writes = jax.process_index() == 0
    if writes:
        os.makedirs(out_dir, exist_ok=True)
    solutions = solve(quick, progress)
    if writes:
        save_solutions(os.path.join(out_dir, SOLUTIONS_FILE), solutions)
    progress("friction sweeps")
    results = evaluate(solutions, quick, progress)
    problems = solutions["problems"]
    checked = claims(results)
    record = {
        "machine": _machine(),
        "config": {**config(quick), "quick": quick},
        "solves": {m: _solve_record(problems, m, solutions[m]) for m in METHODS},
        "multistart": solutions["multistart"],
        "ratios": results["ratios"],
        "sweeps": results["sweeps"],
        "claims": checked,
    }
    if not writes:
        return record
    progress("figures")
    desired = np.asarray(viv.desired_state(jnp.linspace(0.0, viv.T_FINAL, 2001)))[:, :2]
    nominal_xy = {m: np.asarray(nominal(solutions[m][0]).xs[:, :2]) for m in METHODS}
    plotting.figure1(os.path.join(out_dir, "fig1.png"), desired, nominal_xy, results["paths"], RATIOS_FIG1)
    plotting.figure3(os.path.join(out_dir, "fig3.png"), results["ratios"], results["sweeps"])
    plotting.figure4(os.path.join(out_dir, "fig4.png"), results["ratios"], results["sweeps"])
    plotting.convergence(os.path.join(out_dir, "convergence.png"), {m: solutions[m][0] for m in METHODS})
    record["wall_s"] = time.perf_counter() - t_start
    _write_json(os.path.join(out_dir, "results.json"), record)
    table = summary_table(checked)
    progress("\nsolves:")
    for m, s in record["solves"].items():
        progress(
            f"  {m:11s} cost {s['cost']:.6f} (tracking {s['tracking']:.6f}, sensitivity "
            f"{s['sensitivity']:.6f}), {s['iterations']} iterations, {s['result']}, {s['run_s']:.2f} s"
        )
    progress("\nposition error E(r), mean over r != 1:\n" + table)
    progress(
        f"\ntotal {record['wall_s']:.1f} s; wrote {out_dir}/fig1.png, fig3.png, fig4.png, "
        f"convergence.png, results.json, {SOLUTIONS_FILE}"
    )
    return record


def run_sweeps(solutions_file, out_dir, progress=print) -> dict:
    """The friction sweeps of Figures 3 and 4 alone, over the optima in `solutions_file` (a
    reproduction's `solutions.eqx`, of either grid): `fig3.png`, `fig4.png` and `sweeps.json`
    (the frictions, every case's E(r) and the claims, as in `results.json`). After
    `jax.distributed.initialize()` each process computes its share; only process 0 writes."""
    from .. import plotting

    t_start = time.perf_counter()
    quick, solutions = load_saved(solutions_file)
    progress(f"friction sweeps of {solutions_file} ({config(quick)['n_ratios']} frictions)")
    results = evaluate(solutions, quick, progress)
    checked = claims(results)
    record = {
        "machine": _machine(),
        "config": {**config(quick), "quick": quick},
        "solutions": os.path.abspath(solutions_file),
        "ratios": results["ratios"],
        "sweeps": results["sweeps"],
        "claims": checked,
    }
    if jax.process_index() != 0:
        return record
    os.makedirs(out_dir, exist_ok=True)
    plotting.figure3(os.path.join(out_dir, "fig3.png"), results["ratios"], results["sweeps"])
    plotting.figure4(os.path.join(out_dir, "fig4.png"), results["ratios"], results["sweeps"])
    record["wall_s"] = time.perf_counter() - t_start
    _write_json(os.path.join(out_dir, "sweeps.json"), record)
    progress("\nposition error E(r), mean over r != 1:\n" + summary_table(checked))
    progress(f"\ntotal {record['wall_s']:.1f} s; wrote {out_dir}/fig3.png, fig4.png, sweeps.json")
    return record
