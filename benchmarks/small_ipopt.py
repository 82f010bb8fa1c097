"""jaxsens against CasADi + IPOPT on a small problem that IPOPT solves in few iterations.

    python benchmarks/small_ipopt.py [--rounds R]

The Van der Pol oscillator x1' = x2, x2' = (1 - x1^2) x2 - x1 + u from x0 = (0, 1) on [0, 10] s,
200 intervals, running cost x1^2 + x2^2 + u^2 (jaxsens: `QuadraticCost(2 I, 2 I)`), no terminal
cost. Both sides use the same discretization (held controls, one RK4 step per interval); their
discrete costs of the same random controls must agree to 1e-10 relative. From zero controls,
jaxsens solves by exact Newton (`order=2`, tol 1e-10; PRONTO's iteration and the lean one,
`Regulator(projection="descent")`) and IPOPT (`casadi_reference.solve_ms`, multiple shooting,
exact Hessian, tol 1e-10) twice: with the NLP's functions as built (MX, `expand=False`) and
expanded to SX before IPOPT starts (`expand=True`, the reference's default). They must reach
the same cost to 1e-8 relative. jaxsens's compile time and CasADi's build time are reported apart; one untimed round
warms every solver up, then each timed round runs every solver once in turn; the report gives
the median and minimum over the rounds and the ratios of the medians IPOPT / jaxsens (above 1,
jaxsens is faster). Prints a table and writes `small_ipopt.json` beside this file.
"""

import argparse
import json
import os
import statistics
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import casadi as ca  # noqa: E402
import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import jaxsens as js  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import casadi_reference  # noqa: E402
from common import jaxsens_iterations, machine  # noqa: E402

TS = np.linspace(0.0, 10.0, 201)
X0 = np.array([0.0, 1.0])
TOL = 1e-10

VARIANTS = jaxsens_iterations()


def problem():
    f = lambda t, x, u, p: jnp.stack([x[1], (1 - x[0] ** 2) * x[1] - x[0] + u[0]])
    return js.Problem(f, js.QuadraticCost(2 * jnp.eye(2), 2 * jnp.eye(1)), jnp.asarray(X0), jnp.asarray(TS))


# The same problem in CasADi symbols, as `casadi_reference.solve_ms`'s (f, l, m).
CASADI = (
    lambda x, u: ca.vertcat(x[1], (1 - x[0] ** 2) * x[1] - x[0] + u[0]),
    lambda t, x, u: x[0] ** 2 + x[1] ** 2 + u[0] ** 2,
    lambda x: 0.0,
)


def ipopt(expand):
    return casadi_reference.solve_ms(
        *CASADI, X0, TS, np.zeros((len(TS) - 1, 1)), ipopt_options={"tol": TOL}, expand=expand
    )


def check_discrete_cost(p):
    us = np.random.default_rng(0).normal(size=(len(TS) - 1, 1))
    theirs = casadi_reference.discrete_cost(*CASADI, X0, TS, us)
    ours = float(p.cost_of(p.simulate(jnp.vstack([us, us[-1:]]))))
    assert abs(ours - theirs) <= 1e-10 * abs(theirs), (ours, theirs)
    return abs(ours - theirs) / abs(theirs)


def _jaxsens(p, guess, regulator):
    """The compiled solve with `regulator`, and its compile time."""
    solve = eqx.filter_jit(
        lambda p, g: js.pronto(p, g, order=2, tol=TOL, max_steps=200, throw=False, regulator=regulator),
        compiler_options=js.compiler_options(),
    )
    t0 = time.perf_counter()
    compiled = solve.lower(p, guess).compile()
    return (lambda: jax.block_until_ready(compiled(p, guess))), time.perf_counter() - t0


def main(rounds=7):
    p = problem()
    cost_gap_random = check_discrete_cost(p)
    guess = jnp.zeros((len(TS), 1))
    ours = {k: _jaxsens(p, guess, r) for k, r in VARIANTS.items()}
    theirs = {"ipopt": False, "ipopt, expand": True}
    times = {k: [] for k in (*ours, *theirs)}
    builds = {k: [] for k in theirs}
    out = {}
    for r in range(rounds + 1):  # round 0 warms up, untimed
        for k, (run, _) in ours.items():
            t0 = time.perf_counter()
            out[k] = run()
            times[k] += [time.perf_counter() - t0] if r else []
        for k, expand in theirs.items():
            out[k] = ipopt(expand)
            times[k] += out[k]["solve_times"] if r else []
            builds[k] += [out[k]["build_s"]] if r else []
    for k in ours:
        assert out[k].status == "successful", (k, out[k].status)
    for k in theirs:
        assert out[k]["status"] == "Solve_Succeeded", (k, out[k]["status"])
    costs = {**{k: float(out[k].cost) for k in ours}, **{k: out[k]["cost"] for k in theirs}}
    reference = costs["ipopt, expand"]
    gaps = {k: c / reference - 1 for k, c in costs.items()}
    med = {k: statistics.median(v) for k, v in times.items()}
    record = {
        "problem": "Van der Pol, x0 = (0, 1), T = 10 s, N = 200, l = x1^2 + x2^2 + u^2",
        "random_controls_cost_gap": cost_gap_random,
        "cost": costs,
        "cost_vs_ipopt_expand": gaps,
        "iterations": {**{k: int(out[k].stats.iterations) for k in ours}, **{k: out[k]["iterations"] for k in theirs}},
        "compile_s": {**{k: c for k, (_, c) in ours.items()}, **{k: statistics.median(v) for k, v in builds.items()}},
        "median_s": med,
        "min_s": {k: min(v) for k, v in times.items()},
        "rounds": rounds,
        "ratio": {k: med["ipopt, expand"] / med[k] for k in ours},
    }
    print(
        f"Van der Pol (N = 200): jaxsens (exact Newton) against IPOPT (exact Hessian), {machine()['cpu']}, "
        f"float64; times in ms, median [min] of {rounds} rounds; ratio = IPOPT (expand) / jaxsens medians"
    )
    print("| solver | solve ms | ratio | iterations | compile / build s | cost / IPOPT's - 1 |")
    print("| --- | --- | --- | --- | --- | --- |")
    for k in times:
        ratio = f"{record['ratio'][k]:.2f}" if k in ours else ""
        print(
            f"| {k} | {1e3 * med[k]:.2f} [{1e3 * record['min_s'][k]:.2f}] | {ratio} | {record['iterations'][k]} | "
            f"{record['compile_s'][k]:.2f} | {gaps[k]:+.1e} |"
        )
    print(f"discrete costs of random controls, relative gap: {cost_gap_random:.1e}")
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "small_ipopt.json")
    with open(path, "w") as f:
        json.dump({"machine": machine(), **record}, f, indent=1)
    for k, gap in gaps.items():
        assert abs(gap) < 1e-8, f"{k} and IPOPT reach different costs: {costs[k]!r} vs {reference!r}"
    return record


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7)
    args = parser.parse_args()
    main(args.rounds)
