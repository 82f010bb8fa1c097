"""Where an iteration's time goes: jaxsens's exact-Newton iteration against Crocoddyl's FDDP one,
part by part, on the same problem and the same iterate.

    python benchmarks/iteration_breakdown.py [--steps N] [--rounds R] [--pendulum]

The unicycle of `peer_problems.py` (default N = 1000), at the rollout of zero controls (where
both solvers start). With `--pendulum`, the double pendulum of `peer_problems.py` instead, its
dynamics as written and scalarized (`jaxsens.scalarize`), each part with a rollout of the
dynamics added, and no whole iterations (`crocoddyl_solves.py` times the solves).

jaxsens's parts, each compiled on its own (`jaxsens.compiler_options()`): the linearization
(A_k, B_k and the cost's gradients), the regulator's Riccati recursion (the projection's gains,
which the lean iteration, `Regulator(projection="descent")`, skips), Newton's weights (the
costate and the Lagrangian's Hessian), the LQ solve of the descent direction, and one
projection (a line-search trial); each part's time includes a call's own cost, measured on an
empty program. A whole iteration of each of jaxsens's solves is measured as the difference of
two solves, 3 and 1 steps, halved. Crocoddyl's parts: `calcDiff`, `backwardPass`, `forwardPass`
with its line search's first step that does not diverge (1 on the unicycle), and its whole
iteration as a full solve's time over its iterations. Medians of the rounds, ms. Prints a table
and writes `iteration_breakdown.json` (with `--pendulum`, `iteration_breakdown_pendulum.json`)
beside this file.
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
from jaxsens._descent import Iterate, lq_direction  # noqa: E402
from jaxsens._linearize import linearize  # noqa: E402
from jaxsens._newton import newton_weights  # noqa: E402
from jaxsens._pronto import _trial  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from common import jaxsens_iterations, machine  # noqa: E402
from crocoddyl_solves import TH_STOP, TOL  # noqa: E402
from peer_problems import (  # noqa: E402
    UNICYCLE_X0,
    crocoddyl_pendulum,
    crocoddyl_problem,
    pendulum_problem,
    unicycle_problem,
)

VARIANTS = jaxsens_iterations()


def _median_ms(fn, rounds):
    times = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times)


def _jitted(fn, *args):
    compiled = eqx.filter_jit(fn, compiler_options=js.compiler_options()).lower(*args).compile()
    jax.block_until_ready(compiled(*args))
    return lambda: compiled(*args)


def jaxsens_parts(problem, start, rounds, with_rollout=False):
    """The parts of one exact-Newton iteration at `start`, ms."""
    lin = linearize(problem, start)
    gains = js.Regulator().gains(problem, start, lin)
    iterate = Iterate(start, lin, gains, jnp.array(1), jnp.array(False), jnp.array(TOL))
    W, WP = newton_weights(problem, iterate, "exact")
    direction = lq_direction(lin, W, WP, 1.0, False)
    parts = {
        "linearize": _jitted(linearize, problem, start),
        "regulator's Riccati recursion": _jitted(
            lambda p, t, lin: js.Regulator().gains(p, t, lin), problem, start, lin
        ),
        "Newton's weights (costate, Hessian)": _jitted(lambda p, it: newton_weights(p, it, "exact"), problem, iterate),
        "LQ solve (direction and its gains)": _jitted(
            lambda lin, W, WP: lq_direction(lin, W, WP, 1.0, False), lin, W, WP
        ),
        "one projection (a trial)": _jitted(lambda p, t, d: _trial(p, t, d, d.gains, 1.0), problem, start, direction),
        "(a call's own cost: an empty program)": _jitted(lambda t: t.xs[0], start),
    }
    if with_rollout:
        parts["rollout of the dynamics"] = _jitted(lambda p, us: p.simulate(us), problem, start.us)
    return {name: _median_ms(fn, rounds) for name, fn in parts.items()}


def jaxsens_iteration(problem, start, regulator, rounds):
    """One iteration of the solve with `regulator`, ms: (3 steps - 1 step) / 2."""
    solve = lambda steps: _jitted(
        lambda p, s: js.pronto(p, s, order=2, tol=TOL, max_steps=steps, throw=False, regulator=regulator),
        problem,
        start,
    )
    one, three = solve(1), solve(3)
    return (_median_ms(three, rounds) - _median_ms(one, rounds)) / 2


def _forward_pass_runs(fddp, step):
    try:
        fddp.forwardPass(step)
    except Exception:  # Crocoddyl's "forward_error": the rollout diverged
        return False
    return True


def crocoddyl_parts(problem, start, rounds):
    """`calcDiff`, `backwardPass`, `forwardPass` of FDDP at `start` (with the largest step of its
    line search, 1, 1/2, ..., that does not diverge), and a whole iteration, ms."""
    fddp = crocoddyl.SolverFDDP(problem)
    xs, us = [np.asarray(x) for x in start.xs], [np.zeros(2)] * problem.T
    fddp.setCandidate(xs, us, True)
    parts = {}
    for name, fn in (("calcDiff", fddp.calcDiff), ("backwardPass", fddp.backwardPass)):
        parts[name] = _median_ms(fn, rounds)
    step = next(a for a in 0.5 ** np.arange(20) if _forward_pass_runs(fddp, a))  # its line search's first
    parts[f"forwardPass({step:g})"] = _median_ms(lambda: fddp.forwardPass(step), rounds)
    fddp.th_stop = TH_STOP
    times = []
    for _ in range(rounds):
        t0 = time.perf_counter()
        fddp.solve(xs, us, 200)
        times.append((time.perf_counter() - t0) / fddp.iter)
    parts["whole iteration (solve / iterations)"] = 1e3 * statistics.median(times)
    return parts


def _unicycle_record(steps, rounds):
    ours = unicycle_problem(steps)
    start = ours.simulate(jnp.zeros((steps + 1, 2)))
    return {
        "case": f"unicycle, N = {steps}",
        "rounds": rounds,
        "jaxsens": jaxsens_parts(ours, start, rounds),
        "jaxsens_iteration": {k: jaxsens_iteration(ours, start, r, max(5, rounds // 4)) for k, r in VARIANTS.items()},
        "crocoddyl": crocoddyl_parts(
            crocoddyl_problem(crocoddyl.ActionModelUnicycle(), steps, UNICYCLE_X0), start, rounds
        ),
    }


def _pendulum_record(steps, rounds):
    ours, scalarized = pendulum_problem(steps), pendulum_problem(steps, scalarized=True)
    start = ours.simulate(jnp.zeros((steps + 1, 2)))
    return {
        "case": f"double pendulum, N = {steps}",
        "rounds": rounds,
        "jaxsens": jaxsens_parts(ours, start, rounds, with_rollout=True),
        "jaxsens, scalarized": jaxsens_parts(scalarized, start, rounds, with_rollout=True),
        "crocoddyl": crocoddyl_parts(crocoddyl_pendulum(steps), start, rounds),
    }


def main(steps=1000, rounds=20, pendulum=False):
    record = (_pendulum_record if pendulum else _unicycle_record)(steps, rounds)
    ours_name = "jaxsens (as written / scalarized)" if pendulum else "jaxsens (exact Newton)"
    print(f"One iteration at the zero-control rollout, {record['case']}, {machine()['cpu']}, float64; ms, medians")
    print(f"| {ours_name} | ms | Crocoddyl (FDDP) | ms |")
    print("| --- | --- | --- | --- |")
    if pendulum:
        ours_rows = [(k, f"{v:.2f} / {record['jaxsens, scalarized'][k]:.2f}") for k, v in record["jaxsens"].items()]
    else:
        ours_rows = [(k, f"{v:.2f}") for k, v in record["jaxsens"].items()]
        ours_rows += [(f"whole iteration, {k}", f"{v:.2f}") for k, v in record["jaxsens_iteration"].items()]
    theirs_rows = list(record["crocoddyl"].items())
    for i in range(max(len(ours_rows), len(theirs_rows))):
        left = ours_rows[i] if i < len(ours_rows) else ("", "")
        right = theirs_rows[i] if i < len(theirs_rows) else ("", None)
        print(f"| {left[0]} | {left[1]} | {right[0]} | {'' if right[1] is None else f'{right[1]:.2f}'} |")
    name = "iteration_breakdown_pendulum.json" if pendulum else "iteration_breakdown.json"
    out = os.path.join(os.path.dirname(os.path.abspath(__file__)), name)
    with open(out, "w") as f:
        json.dump({"machine": machine(), "records": [record]}, f, indent=1)
    return record


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--rounds", type=int, default=20)
    parser.add_argument("--pendulum", action="store_true", help="the double pendulum instead of the unicycle")
    args = parser.parse_args()
    main(args.steps, args.rounds, args.pendulum)
