"""jaxsens against Crocoddyl (C++ DDP/FDDP) on Crocoddyl's own problems, in one process.

    python benchmarks/crocoddyl_solves.py [--quick] [--rounds R] [--horizons]

The problems are `peer_problems.py`'s (the same discrete dynamics and costs in both libraries):
the unicycle at N = 100 and 1000, an LQR with drift, cross and linear terms (10 states, 4
controls) at N = 1000, example-robot-data's double pendulum swinging up at N = 100 and 1000
(its dynamics as written, and scalarized by `jaxsens.scalarize`), and two batches of 1000
unicycles (N = 100): from random initial states, and with the time step dt, the model's
parameter, swept over [0.05, 0.15]; with `--horizons`, also the unicycle at N = 1e4 and 1e5.
Before timing, the pendulum's accelerations on both sides are checked against pinocchio's
`aba`.

Both sides start from zero controls and stop on the same predicted-decrease rule: Crocoddyl's
FDDP stops where its `stop`, half its expected first-order improvement d1, falls below
`th_stop` = 1e-10; jaxsens (exact Newton, `order=2`) where -Dh.zeta, that d1, falls below
2e-10. jaxsens runs twice: projected by the regulator's gains (PRONTO's iteration) and by
Newton's own LQ gains (`Regulator(projection="descent")`, the lean iteration). They must reach
the same cost to 1e-9 relative. jaxsens's compile time is reported apart; each timed round runs
every solver once in turn, and the report gives the median and minimum over the rounds and the
ratio of the medians (jaxsens / Crocoddyl: above 1, jaxsens is slower). A batch is one
`jax.vmap`-ed call of `pronto` against Crocoddyl solving the same problems one after another.
Prints a table and writes `crocoddyl_solves.json` beside this file.
"""

import argparse
import json
import os
import statistics
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import crocoddyl  # noqa: E402
import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import jaxsens as js  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import jaxsens_iterations, machine  # noqa: E402
from peer_problems import (  # noqa: E402
    UNICYCLE_X0,
    crocoddyl_pendulum,
    crocoddyl_problem,
    lqr_problem,
    pendulum_acceleration_gaps,
    pendulum_problem,
    unicycle_problem,
)

TH_STOP = 1e-10  # Crocoddyl's threshold on d1 / 2
TOL = 2 * TH_STOP  # jaxsens's on -Dh.zeta = d1


def _lqr_model(seed=0, n=10, m=4):
    """A stable-ish random LQR with drift, a positive definite joint weight, cross and linear terms."""
    rng = np.random.default_rng(seed)
    A = np.eye(n) + 0.05 * rng.standard_normal((n, n))
    B = 0.1 * rng.standard_normal((n, m))
    M = rng.standard_normal((n + m, n + m))
    W = M @ M.T / (n + m) + 0.1 * np.eye(n + m)
    return crocoddyl.ActionModelLQR(
        A,
        B,
        W[:n, :n],
        W[n:, n:],
        W[:n, n:],
        0.1 * rng.standard_normal(n),
        rng.standard_normal(n),
        rng.standard_normal(m),
    )


VARIANTS = jaxsens_iterations()


def _pronto(p, m, regulator):
    return js.pronto(
        p, jnp.zeros((p.ts.shape[0], m)), order=2, tol=TOL, max_steps=200, throw=False, regulator=regulator
    )


def _compiled(fn, *args):
    solve = eqx.filter_jit(fn, compiler_options=js.compiler_options())
    t0 = time.perf_counter()
    compiled = solve.lower(*args).compile()
    return compiled, time.perf_counter() - t0


def _crocoddyl_solver(problem):
    """FDDP on `problem`, made once (its data allocated); each `solve` starts again from zero controls."""
    fddp = crocoddyl.SolverFDDP(problem)
    fddp.th_stop = TH_STOP
    return fddp


def _crocoddyl_solve(fddp):
    fddp.solve([], [], 200)
    return fddp


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - t0


def single(name, ours, theirs, m, rounds):
    compiled = {k: _compiled(lambda p, r=r: _pronto(p, m, r), ours) for k, r in VARIANTS.items()}
    solver = _crocoddyl_solver(theirs)
    times = {k: [] for k in (*VARIANTS, "crocoddyl")}
    sols = {}
    for _ in range(rounds):
        for k, (solve, _) in compiled.items():
            sols[k], t = _timed(lambda: jax.block_until_ready(solve(ours)))
            times[k].append(t)
        fddp, t = _timed(lambda: _crocoddyl_solve(solver))
        times["crocoddyl"].append(t)
    gaps = {k: abs(float(sol.cost) - fddp.cost) / abs(fddp.cost) for k, sol in sols.items()}
    return {
        "case": name,
        "status": {k: sol.status for k, sol in sols.items()},
        "compile_s": {k: c for k, (_, c) in compiled.items()},
        "iterations": {**{k: int(sol.stats.iterations) for k, sol in sols.items()}, "crocoddyl": int(fddp.iter)},
        "cost": float(fddp.cost),
        "relative_cost_gap": max(gaps.values()),
        **_summary(times),
    }


def _unicycles(n_problems, n_steps, vary):
    """Batches of unicycles (N = `n_steps`) from random initial states (`vary="x0"`) or with
    time steps dt spread over [0.05, 0.15] (`vary="dt"`, a parameter sweep), as one batched
    jaxsens problem and a list of Crocoddyl problems."""
    base = unicycle_problem(n_steps)
    if vary == "x0":
        x0s = UNICYCLE_X0 + 0.5 * np.random.default_rng(1).standard_normal((n_problems, 3))
        problems = jax.vmap(lambda x0: eqx.tree_at(lambda p: p.x0, base, x0))(jnp.asarray(x0s))
        theirs = [crocoddyl_problem(crocoddyl.ActionModelUnicycle(), n_steps, x0) for x0 in x0s]
        return f"{n_problems} unicycles from random states, N = {n_steps}", problems, theirs
    dts = np.linspace(0.05, 0.15, n_problems)
    problems = jax.vmap(lambda dt: eqx.tree_at(lambda p: p.params, base, dt))(jnp.asarray(dts))
    models = [crocoddyl.ActionModelUnicycle() for _ in dts]
    for model, dt in zip(models, dts):
        model.dt = dt
    theirs = [crocoddyl_problem(model, n_steps, UNICYCLE_X0) for model in models]
    return f"{n_problems} unicycles, dt from 0.05 to 0.15, N = {n_steps}", problems, theirs


def batch(name, problems, theirs, rounds):
    compiled = {k: _compiled(eqx.filter_vmap(lambda p, r=r: _pronto(p, 2, r)), problems) for k, r in VARIANTS.items()}
    theirs = [_crocoddyl_solver(p) for p in theirs]
    n_problems = len(theirs)
    times = {k: [] for k in (*VARIANTS, "crocoddyl")}
    sols = {}
    for _ in range(rounds):
        for k, (solve, _) in compiled.items():
            sols[k], t = _timed(lambda: jax.block_until_ready(solve(problems)))
            times[k].append(t)
        solved, t = _timed(lambda: [_crocoddyl_solve(p) for p in theirs])
        times["crocoddyl"].append(t)
    their_cost = np.array([s.cost for s in solved])
    record = {"case": name, "compile_s": {k: c for k, (_, c) in compiled.items()}}
    record["iterations"] = {k: int(np.max(np.asarray(sol.stats.iterations))) for k, sol in sols.items()}
    record["iterations"]["crocoddyl"] = int(max(s.iter for s in solved))
    for k, sol in sols.items():
        ours_cost = np.asarray(sol.cost)
        gaps = np.abs(ours_cost - their_cost) / np.abs(their_cost)
        converged = int(np.sum(np.asarray(sol.converged)))
        assert converged == n_problems, (k, converged)
        record[k] = {
            "converged": converged,
            "relative_cost_gap": float(np.max(gaps)),
            "same_minimum": int(np.sum(gaps < 1e-9)),
            "jaxsens_lower": int(np.sum(ours_cost < their_cost * (1 - 1e-9))),
        }
    return {**record, **_summary(times)}


def _summary(times):
    med = {k: statistics.median(v) for k, v in times.items()}
    return {
        "median_s": med,
        "min_s": {k: min(v) for k, v in times.items()},
        "rounds": len(times["crocoddyl"]),
        "ratio": {k: med[k] / med["crocoddyl"] for k in VARIANTS},
    }


def _unicycle(steps):
    return (
        f"unicycle, N = {steps}",
        unicycle_problem(steps),
        crocoddyl_problem(crocoddyl.ActionModelUnicycle(), steps, UNICYCLE_X0),
        2,
    )


def _pendulums(steps):
    theirs = crocoddyl_pendulum(steps)
    return [
        (f"double pendulum, N = {steps}", pendulum_problem(steps), theirs, 2),
        (f"double pendulum, N = {steps}, scalarized", pendulum_problem(steps, scalarized=True), theirs, 2),
    ]


def main(quick=False, rounds=5, horizons=False):
    big = 200 if quick else 1000
    lqr = _lqr_model()
    x0_lqr = np.random.default_rng(2).standard_normal(10)
    gaps = pendulum_acceleration_gaps()
    assert max(gaps) < 1e-12, f"accelerations off pinocchio's aba by {gaps} (Crocoddyl, jaxsens): check libpinocchio"
    cases = [
        _unicycle(100),
        _unicycle(big),
        (f"LQR 10x4, N = {big}", lqr_problem(lqr, big, x0_lqr), crocoddyl_problem(lqr, big, x0_lqr), 4),
        *_pendulums(100),
        *_pendulums(big),
    ]
    records = [single(name, ours, theirs, m, rounds) for name, ours, theirs, m in cases]
    if horizons:  # the unicycle at long horizons, fewer rounds
        records += [single(*_unicycle(steps), max(1, rounds // 2)) for steps in (10_000, 100_000)]
    for vary in ("x0", "dt"):
        records.append(batch(*_unicycles(100 if quick else 1000, 100, vary), max(1, rounds // 2)))
    print(
        f"jaxsens (exact Newton; lean: projected with its own LQ gains) against Crocoddyl (FDDP), "
        f"{machine()['cpu']}, float64; times in ms, median [min] of the rounds; ratio = jaxsens / Crocoddyl medians"
    )
    print("| case | jaxsens | jaxsens, lean | Crocoddyl | ratios | iterations | jaxsens compile s |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for r in records:
        ms = lambda k: f"{1e3 * r['median_s'][k]:.1f} [{1e3 * r['min_s'][k]:.1f}]"
        cells = " / ".join
        print(
            f"| {r['case']} | {ms('jaxsens')} | {ms('jaxsens, lean')} | {ms('crocoddyl')} | "
            f"{cells(f'{v:.2f}' for v in r['ratio'].values())} | {cells(str(v) for v in r['iterations'].values())} | "
            f"{cells(f'{v:.1f}' for v in r['compile_s'].values())} |"
        )
    for r, k in ((r, k) for r in records[-2:] for k in VARIANTS):
        print(
            f"{r['case']}, {k}: {r[k]['same_minimum']} of {r[k]['converged']} solves reach Crocoddyl's minimum "
            f"to 1e-9, {r[k]['jaxsens_lower']} a lower one"
        )
    out = os.path.join(os.path.dirname(os.path.abspath(__file__)), "crocoddyl_solves.json")
    with open(out, "w") as f:
        json.dump({"machine": machine(), "pendulum_acceleration_gaps": gaps, "records": records}, f, indent=1)
    missed = [(r["case"], r["status"], r["relative_cost_gap"]) for r in records if "status" in r]
    missed = [m for m in missed if m[2] > 1e-9 or set(m[1].values()) != {"successful"}]
    assert not missed, f"jaxsens did not reach Crocoddyl's optimum to 1e-9: {missed}"
    return records


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="N = 200 instead of 1000, a batch of 100")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--horizons", action="store_true", help="also the unicycle at N = 1e4 and 1e5")
    args = parser.parse_args()
    main(args.quick, args.rounds, args.horizons)
