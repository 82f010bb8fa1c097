"""jaxsens against Crocoddyl (C++ DDP/FDDP) on Crocoddyl's own problems, in one process.

    python benchmarks/crocoddyl_solves.py [--quick] [--rounds R]

The problems are `peer_problems.py`'s (the same discrete dynamics and costs in both libraries):
the unicycle at N = 100 and 1000, an LQR with drift, cross and linear terms (10 states, 4
controls) at N = 1000, and a batch of 1000 unicycles (N = 100) from random initial states.
Both sides start from zero controls and stop on the same predicted-decrease rule: Crocoddyl's
FDDP stops where its `stop`, half its expected first-order improvement d1, falls below
`th_stop` = 1e-10; jaxsens (exact Newton, `order=2`) where -Dh.zeta, that d1, falls below
2e-10. They must reach the same cost to 1e-9 relative. jaxsens's compile time is reported apart; each timed round runs every solver
once in turn, and the report gives the median and minimum over the rounds and the ratio of the
medians (jaxsens / Crocoddyl: above 1, jaxsens is slower). The batch is one `jax.vmap`-ed call
of `pronto` against Crocoddyl solving the same problems one after another. Prints a table and
writes `crocoddyl_solves.json` beside this file.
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
from common import machine  # noqa: E402
from peer_problems import UNICYCLE_X0, crocoddyl_problem, lqr_problem, unicycle_problem  # noqa: E402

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


def _jaxsens_solver(problem, m):
    solve = eqx.filter_jit(
        lambda p: js.pronto(p, jnp.zeros((p.ts.shape[0], m)), order=2, tol=TOL, max_steps=200, throw=False),
        compiler_options=js.compiler_options(),
    )
    t0 = time.perf_counter()
    compiled = solve.lower(problem).compile()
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
    compiled, compile_s = _jaxsens_solver(ours, m)
    solver = _crocoddyl_solver(theirs)
    times = {"jaxsens": [], "crocoddyl": []}
    for _ in range(rounds):
        sol, t = _timed(lambda: jax.block_until_ready(compiled(ours)))
        times["jaxsens"].append(t)
        fddp, t = _timed(lambda: _crocoddyl_solve(solver))
        times["crocoddyl"].append(t)
    gap = abs(float(sol.cost) - fddp.cost) / abs(fddp.cost)
    assert sol.status == "successful" and gap < 1e-9, (name, sol.status, float(sol.cost), fddp.cost)
    return {
        "case": name,
        "compile_s": compile_s,
        "iterations": {"jaxsens": int(sol.stats.iterations), "crocoddyl": int(fddp.iter)},
        "cost": float(sol.cost),
        "relative_cost_gap": gap,
        **_summary(times),
    }


def batch(n_problems, n_steps, rounds):
    x0s = UNICYCLE_X0 + 0.5 * np.random.default_rng(1).standard_normal((n_problems, 3))
    base = unicycle_problem(n_steps)
    problems = jax.vmap(lambda x0: eqx.tree_at(lambda p: p.x0, base, x0))(jnp.asarray(x0s))
    solve = eqx.filter_jit(
        eqx.filter_vmap(
            lambda p: js.pronto(p, jnp.zeros((n_steps + 1, 2)), order=2, tol=TOL, max_steps=200, throw=False)
        ),
        compiler_options=js.compiler_options(),
    )
    t0 = time.perf_counter()
    compiled = solve.lower(problems).compile()
    compile_s = time.perf_counter() - t0
    theirs = [_crocoddyl_solver(crocoddyl_problem(crocoddyl.ActionModelUnicycle(), n_steps, x0)) for x0 in x0s]
    times = {"jaxsens": [], "crocoddyl": []}
    for _ in range(rounds):
        sols, t = _timed(lambda: jax.block_until_ready(compiled(problems)))
        times["jaxsens"].append(t)
        solved, t = _timed(lambda: [_crocoddyl_solve(p) for p in theirs])
        times["crocoddyl"].append(t)
    ours_cost, their_cost = np.asarray(sols.cost), np.array([s.cost for s in solved])
    gaps = np.abs(ours_cost - their_cost) / np.abs(their_cost)
    gap = float(np.max(gaps))
    converged = int(np.sum(np.asarray(sols.converged)))
    assert converged == n_problems, converged
    return {
        "case": f"{n_problems} unicycles, N = {n_steps}",
        "compile_s": compile_s,
        "iterations": {
            "jaxsens": int(np.max(np.asarray(sols.stats.iterations))),
            "crocoddyl": int(max(s.iter for s in solved)),
        },
        "converged": converged,
        "relative_cost_gap": gap,
        "same_minimum": int(np.sum(gaps < 1e-9)),
        "jaxsens_lower": int(np.sum(ours_cost < their_cost * (1 - 1e-9))),
        **_summary(times),
    }


def _summary(times):
    med = {k: statistics.median(v) for k, v in times.items()}
    return {
        "median_s": med,
        "min_s": {k: min(v) for k, v in times.items()},
        "rounds": len(times["jaxsens"]),
        "ratio": med["jaxsens"] / med["crocoddyl"],
    }


def main(quick=False, rounds=5):
    big = 200 if quick else 1000
    lqr = _lqr_model()
    x0_lqr = np.random.default_rng(2).standard_normal(10)
    cases = [
        (
            "unicycle, N = 100",
            unicycle_problem(100),
            crocoddyl_problem(crocoddyl.ActionModelUnicycle(), 100, UNICYCLE_X0),
            2,
        ),
        (
            f"unicycle, N = {big}",
            unicycle_problem(big),
            crocoddyl_problem(crocoddyl.ActionModelUnicycle(), big, UNICYCLE_X0),
            2,
        ),
        (f"LQR 10x4, N = {big}", lqr_problem(lqr, big, x0_lqr), crocoddyl_problem(lqr, big, x0_lqr), 4),
    ]
    records = [single(name, ours, theirs, m, rounds) for name, ours, theirs, m in cases]
    records.append(batch(100 if quick else 1000, 100, max(1, rounds // 2)))
    print(
        f"jaxsens (exact Newton) against Crocoddyl (FDDP), {machine()['cpu']}, float64; times in ms, "
        f"median [min] of the rounds; ratio = jaxsens / Crocoddyl medians"
    )
    print("| case | jaxsens | Crocoddyl | ratio | iterations (jaxsens / Crocoddyl) | jaxsens compile s |")
    print("| --- | --- | --- | --- | --- | --- |")
    for r in records:
        ms = lambda k: f"{1e3 * r['median_s'][k]:.1f} [{1e3 * r['min_s'][k]:.1f}]"
        its = r["iterations"]
        print(
            f"| {r['case']} | {ms('jaxsens')} | {ms('crocoddyl')} | {r['ratio']:.2f} | "
            f"{its['jaxsens']} / {its['crocoddyl']} | {r['compile_s']:.1f} |"
        )
    last = records[-1]
    print(
        f"batch: {last['same_minimum']} of {last['converged']} solves reach Crocoddyl's minimum to 1e-9, "
        f"{last['jaxsens_lower']} a lower one (the unicycle from random states has several)"
    )
    out = os.path.join(os.path.dirname(os.path.abspath(__file__)), "crocoddyl_solves.json")
    with open(out, "w") as f:
        json.dump({"machine": machine(), "records": records}, f, indent=1)
    return records


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="N = 200 instead of 1000, a batch of 100")
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    main(args.quick, args.rounds)
