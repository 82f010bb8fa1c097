"""What the vehicle's automatic derivatives cost (run on its own, not by `run_all.py`).

    python benchmarks/autodiff_costs.py [STEP ...]   # steps 1-8 below, default all

1. One batched evaluation of the vehicle's dynamics, of its Jacobian and of the Hessian of
   lambda' f (1000 random states, controls and frictions): `viv.dynamics` (Euler-Lagrange
   equations by autodiff of the Lagrangian, `lagrangian_dynamics(scalar_coordinates=True)`),
   the same scalarized (`jaxsens.scalarize(viv.dynamics)`, what `viv.problem` and the sweeps
   use; its derivatives by `jax.jacfwd` and `jax.hessian` of it), the same with array
   coordinates, and the hand-derived closed form `viv_equations.rhs` in jnp, all
   `jax.jit(jax.vmap(...))`: median of 100 calls, and XLA's count of floating-point
   operations per state (`cost_analysis`, which does not depend on the machine's load).
2. Compiling the exact Newton weights of the sensitivity problem (141-point grid): the Hessian
   of the discrete Lagrangian c_k + lambda_{k+1}' Phi_k in (x_k, u_k), vmapped over the grid,
   as forward-over-reverse (`jax.hessian`, what `_linearize.lagrangian_weights` uses) with
   XLA's default options and with `jaxsens.compiler_options()` (what jaxsens compiles with),
   then forward-over-forward and reverse-over-reverse with the latter: compile time, then the
   median run time.
3. Where a solve's compile time goes: the reproduction's Newton solve (`paper._solve`) of the
   standard and of the sensitivity problem on the 351-point grid, JAX's tracing and lowering
   (`.lower`, which JAX's persistent compilation cache cannot skip), the size of the lowered
   program (lines of StableHLO text: unlike the times, it does not depend on the machine's
   load), then XLA's compile of it with `jaxsens.compiler_options()` (what `paper._solve`
   uses) and with XLA's default options, with the process's memory after each, then three
   runs of each, alternating.
4. The same size for the pieces per grid point: the dynamics f, the sensitivity dynamics
   fbar, its Jacobian and the Hessian of lambda' fbar (what the exact Newton step needs).
5. The friction sweep's 1000 rollouts (dt = 1/140 s, about a constant-thrust rollout with its
   medium gains) compiled with `jaxsens.compiler_options()` and with XLA's defaults, run
   alternately: compile times, best and median run times, and the largest state difference.
6. What `scalarize` does to the solves: the reproduction's Newton solve of each problem
   (351 points, from zero controls) with `viv.problem`'s scalarized dynamics and with the same
   dynamics unscalarized: lowering and compile times, program sizes, the memory each build
   adds, then three runs of each, alternating.
7. Where one Newton iteration's time goes, on the benchmarks' 701-point grid: each piece of a
   `pronto(order=2)` iteration compiled on its own (`jaxsens.compiler_options()`) and timed
   (median of 7) at the solves' starts of `solve.py` (the standard problem's projected zero
   controls; the sensitivity problem's rollout of the standard optimum's controls, with
   dX/dmu): the linearization, the regulator's gains, the costate and the exact Hessian
   weights, one LQ (Riccati) solve, the nine damped candidates in one vmapped solve (run where
   Newton's model is indefinite), and one projection (once per line-search trial); with XLA's
   flops per grid interval of the Hessian weights.
8. Building a gradient through a solve: `jax.jit(jax.grad(...))` of the standard problem's
   optimal cost in mu (exact Newton from zero controls, implicit adjoint, 351 points):
   tracing and lowering, lines of StableHLO, XLA's compile, the median of 3 runs.
"""

import statistics
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import viv_equations  # noqa: E402
import worker  # noqa: E402

import jaxsens  # noqa: E402
from jaxsens import _pronto  # noqa: E402
from jaxsens._linearize import costate, discrete_lagrangian, lagrangian_weights, linearize, metric_weights  # noqa: E402
from jaxsens._newton import NEWTON_DAMPING  # noqa: E402
from jaxsens._projection import projection  # noqa: E402
from jaxsens._riccati import lq_solve  # noqa: E402
from jaxsens.models import viv  # noqa: E402

# What `jaxsens.compiler_options()` turns off, set back to XLA's default (steps 2, 3 and 5).
XLA_DEFAULT = {"xla_cpu_use_fusion_emitters": True}


def _resident_gb():
    """The process's resident memory, VmRSS in kB / 1e6."""
    return worker.memory_mib("VmRSS") * 1024 / 1e6


def _alternate(runs: dict, repeats):
    """Call each of `runs` (label -> no-argument function) `repeats` times, taking turns, so that
    the machine's load falls on all alike: (label -> wall times, label -> last result)."""
    times, results = {label: [] for label in runs}, {}
    for _ in range(repeats):
        for label, run in runs.items():
            t0 = time.perf_counter()
            results[label] = jax.block_until_ready(run())
            times[label].append(time.perf_counter() - t0)
    return times, results


def _print_runs(times, solutions):
    """Each label's run times, with its solution's cost and iterations (steps 3 and 6)."""
    for label, t in times.items():
        sol = solutions[label]
        print(
            f"  runs with {label}: {', '.join(f'{x:.2f}' for x in t)} s (cost {float(sol.cost):.10f}, "
            f"{int(sol.stats.iterations)} iterations)",
            flush=True,
        )


def _median_time(fn, *args, repeats):
    jax.block_until_ready(fn(*args))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def dynamics_cost(batch=1000):
    p = viv.Params()
    key_x, key_u = jax.random.split(jax.random.PRNGKey(0))
    x = 0.3 * jax.random.normal(key_x, (batch, 8))
    u = jax.random.normal(key_u, (batch, 3))
    mus = jnp.linspace(0.4, 1.2, batch)
    xu = jnp.concatenate([x, u], axis=1)
    lam = jnp.linspace(-1.0, 1.0, 8)
    fields = {k: getattr(p, k) for k in ("m_b", "J_b", "m_m", "a", "b", "g", "c_lat", "c_lon")}
    arrays = jaxsens.lagrangian_dynamics(viv.lagrangian, viv.generalized_force, n_kinematic=1)
    vehicle = lambda xu, mu: viv.dynamics(0.0, xu[:8], xu[8:], eqx.tree_at(lambda q: q.mu, p, mu))
    forms = {
        "autodiff, scalar coordinates (viv.dynamics)": vehicle,
        "the same, scalarized": jaxsens.scalarize(vehicle),
        "autodiff, array coordinates": lambda xu, mu: arrays(0.0, xu[:8], xu[8:], eqx.tree_at(lambda q: q.mu, p, mu)),
        "closed form (viv_equations)": lambda xu, mu: jnp.stack(
            viv_equations.rhs(list(xu[:8]), list(xu[8:]), dict(fields, mu=mu), jnp.sin, jnp.cos)
        ),
    }
    reference = jax.jit(jax.vmap(forms["closed form (viv_equations)"]))(xu, mus)
    print(
        f"per {batch} states, us (and XLA's flops per state): f, its Jacobian (jax.jacfwd), "
        f"the Hessian of lambda' f (jax.hessian)"
    )
    for name, f in forms.items():
        gap = float(jnp.max(jnp.abs(jax.jit(jax.vmap(f))(xu, mus) - reference)))
        pieces = (f, jax.jacfwd(f), jax.hessian(lambda xu, mu, f=f: lam @ f(xu, mu)))
        compiled = [
            jax.jit(jax.vmap(g), compiler_options=jaxsens.compiler_options()).lower(xu, mus).compile() for g in pieces
        ]
        cells = [f"{1e6 * _median_time(c, xu, mus, repeats=100):6.0f} ({_flops(c) / batch:5.0f})" for c in compiled]
        print(f"  {name:44s} " + "  ".join(cells) + f"   (f vs closed form {gap:.1e})")


def _flops(compiled):
    """XLA's count of floating-point operations of a compiled program."""
    cost = compiled.cost_analysis()
    return (cost[0] if isinstance(cost, list) else cost).get("flops", float("nan"))


def hessian_compile(n_intervals=140):
    problem = viv.problem(sensitivity=True, n_intervals=n_intervals)
    n = problem.n
    value = lambda k, xu, lam: discrete_lagrangian(problem, n)(k, xu, lam)[0]
    k = jnp.arange(n_intervals)
    xu, lam = jnp.full((n_intervals, n + 3), 0.1), jnp.full((n_intervals, n), 0.01)
    forward_over_reverse = jax.hessian(value, argnums=1)
    reference = None
    for name, H, options in [
        ("forward-over-reverse (jax.hessian), XLA's default options", forward_over_reverse, XLA_DEFAULT),
        ("forward-over-reverse (jax.hessian)", forward_over_reverse, jaxsens.compiler_options()),
        ("forward-over-forward", jax.jacfwd(jax.jacfwd(value, argnums=1), argnums=1), jaxsens.compiler_options()),
        ("reverse-over-reverse", jax.jacrev(jax.jacrev(value, argnums=1), argnums=1), jaxsens.compiler_options()),
    ]:
        t0 = time.perf_counter()
        compiled = jax.jit(jax.vmap(H), compiler_options=options).lower(k, xu, lam).compile()
        compile_s = time.perf_counter() - t0
        run_s = _median_time(compiled, k, xu, lam, repeats=3)
        values = compiled(k, xu, lam)
        reference = values if reference is None else reference
        gap = float(jnp.max(jnp.abs(values - reference)) / jnp.max(jnp.abs(reference)))
        print(
            f"exact Hessian, sensitivity problem, {n_intervals + 1} points, {name}: "
            f"compile {compile_s:.0f} s, run {1e3 * run_s:.0f} ms (relative gap to the first {gap:.0e})",
            flush=True,
        )


def graph_sizes(batch=560):
    """Lines of StableHLO of the vehicle's dynamics f, the sensitivity dynamics fbar, its
    Jacobian, and the Hessian of lambda' fbar in (x, u), each vmapped over `batch` points: how
    the derivative order, not the grid, sets the size of what XLA compiles."""
    from jaxsens._sensitivity import augment_sensitivity

    p = viv.Params()
    fbar = augment_sensitivity(viv.dynamics, lambda q: q.mu)
    key = jax.random.PRNGKey(0)
    xb, nu = 0.1 * jax.random.normal(key, (batch, 16)), jax.random.normal(key, (batch, 16))
    u = jnp.full((batch, 3), 0.1)
    weighted = lambda w, nu: nu @ fbar(0.0, w[:16], w[16:], p)
    parts = {
        "f": lambda xb, u, nu: viv.dynamics(0.0, xb[:8], u, p),
        "fbar": lambda xb, u, nu: fbar(0.0, xb, u, p),
        "Jacobian of fbar": lambda xb, u, nu: jax.jacfwd(lambda xb: fbar(0.0, xb, u, p))(xb),
        "Hessian of lambda' fbar": lambda xb, u, nu: jax.hessian(weighted)(jnp.concatenate([xb, u]), nu),
    }
    sizes = {name: len(jax.jit(jax.vmap(fn)).lower(xb, u, nu).as_text().splitlines()) for name, fn in parts.items()}
    print(
        "lines of StableHLO, per-point functions vmapped over the grid: "
        + ", ".join(f"{name} {lines}" for name, lines in sizes.items()),
        flush=True,
    )


def trace_and_compile(n_intervals=350):
    from jaxsens.experiments import paper

    for sensitivity in (False, True):
        problem = viv.problem(sensitivity=sensitivity, n_intervals=n_intervals)
        guess = jnp.zeros((problem.ts.shape[0], 3))
        t0 = time.perf_counter()
        lowered = paper._solve.lower(problem, guess, 200)
        lower_s = time.perf_counter() - t0
        lines = len(lowered.as_text().splitlines())
        name = "sensitivity" if sensitivity else "standard"
        print(
            f"Newton solve, {name} problem, {n_intervals + 1} points: trace and lower {lower_s:.0f} s, "
            f"{lines} lines of StableHLO; memory {_resident_gb():.2f} GB",
            flush=True,
        )
        # jaxsens's options first, so that the memory after its compile is not the other's;
        # then the runs alternate, so that the machine's load falls on both alike
        compiled = {}
        for label, options in (("jaxsens.compiler_options()", None), ("XLA's default options", XLA_DEFAULT)):
            t0 = time.perf_counter()
            compiled[label] = lowered.compile(compiler_options=options)
            print(
                f"  XLA compile with {label}: {time.perf_counter() - t0:.0f} s (memory then {_resident_gb():.2f} GB)",
                flush=True,
            )
        _print_runs(*_alternate({label: lambda fn=fn: fn(problem, guess, 200) for label, fn in compiled.items()}, 3))


def sweep_options(n_rollouts=1000, repeats=12):
    """The 1000-rollout friction sweep (dt = 1/140 s) about a constant-thrust rollout with its
    medium gains, compiled with jaxsens's options and with XLA's defaults, run alternately."""
    p = viv.Params()
    ts = viv.grid(700)
    us = jnp.zeros((ts.shape[0], 3)).at[:, 0].set(0.3)
    nominal = jaxsens.rollout(viv.dynamics, jaxsens.Trajectory(ts, jnp.tile(viv.x0, (ts.shape[0], 1)), us), None, p)
    K = jaxsens.tvlqr(viv.dynamics, nominal, viv.Q, 50 * viv.R, viv.P, p)
    mus = p.mu * jnp.linspace(0.55, 1.75, n_rollouts)
    simulate = jax.vmap(
        lambda mu: jaxsens.rollout(viv.dynamics, nominal, K, eqx.tree_at(lambda q: q.mu, p, mu), substeps=2).xs
    )
    compiled = {}
    for label, options in (
        ("jaxsens.compiler_options()", jaxsens.compiler_options()),
        ("XLA's default options", XLA_DEFAULT),
    ):
        t0 = time.perf_counter()
        compiled[label] = jax.jit(simulate, compiler_options=options).lower(mus).compile()
        print(f"sweep of {n_rollouts} rollouts, compile with {label}: {time.perf_counter() - t0:.1f} s", flush=True)
    for fn in compiled.values():  # the first run of each, untimed
        jax.block_until_ready(fn(mus))
    times, xs = _alternate({label: lambda fn=fn: fn(mus) for label, fn in compiled.items()}, repeats)
    gap = float(jnp.max(jnp.abs(xs["jaxsens.compiler_options()"] - xs["XLA's default options"])))
    for label, t in times.items():
        print(f"  run with {label}: best {min(t):.3f} s, median {statistics.median(t):.3f} s of {repeats}", flush=True)
    print(f"  largest state difference between the two: {gap:.1e}", flush=True)


def scalarized_solves(n_intervals=350, repeats=3):
    """The reproduction's Newton solve (`paper._solve`, from zero controls) of the standard and
    the sensitivity problem with `viv.problem`'s scalarized dynamics and with the same dynamics
    unscalarized: lowering and compile times, program sizes and the resident memory each build
    adds, then `repeats` runs of each, alternating."""
    from jaxsens.experiments import paper

    for sensitivity in (False, True):
        scalarized = viv.problem(sensitivity=sensitivity, n_intervals=n_intervals)
        problems = {
            "scalarized": scalarized,
            "plain": eqx.tree_at(lambda p: p.dynamics, scalarized, scalarized.dynamics.fn),
        }
        guess = jnp.zeros((n_intervals + 1, 3))
        name = "sensitivity" if sensitivity else "standard"
        compiled = {}
        for label, problem in problems.items():
            t0, before = time.perf_counter(), _resident_gb()
            lowered = paper._solve.lower(problem, guess, 200)
            lower_s, lines = time.perf_counter() - t0, len(lowered.as_text().splitlines())
            compiled[label] = lowered.compile()
            print(
                f"Newton solve, {name} problem, {n_intervals + 1} points, {label} dynamics: lowered in "
                f"{lower_s:.0f} s ({lines} lines of StableHLO), compiled in {time.perf_counter() - t0 - lower_s:.0f} s; "
                f"resident memory +{_resident_gb() - before:.2f} GB",
                flush=True,
            )
        _print_runs(
            *_alternate(
                {
                    f"the {label} dynamics": lambda label=label: compiled[label](problems[label], guess, 200)
                    for label in problems
                },
                repeats,
            )
        )


def iteration_pieces(n_intervals=700, repeats=7):
    """The pieces of one exact Newton PRONTO iteration, each compiled and timed on its own, at
    the start of each problem's solve in `solve.py` (see the module docstring, step 7)."""
    jit = lambda f: eqx.filter_jit(f, compiler_options=jaxsens.compiler_options())
    standard = viv.problem(n_intervals=n_intervals)
    zeros = jnp.zeros((n_intervals + 1, 3))
    optimum = jaxsens.pronto(standard, zeros, order=2, max_steps=1000)  # as solve.py's, raising if it fails
    sensitive = viv.problem(sensitivity=True, n_intervals=n_intervals)
    curves = {
        "standard": (standard, _pronto._as_guess(standard, zeros)),
        "sensitivity": (sensitive, sensitive.simulate(optimum.trajectory.us)),
    }
    taus = jnp.asarray(NEWTON_DAMPING)

    def weights(problem, trajectory, lin, gains):
        return lagrangian_weights(problem, trajectory, costate(lin, gains)[1:], "exact")

    def solve(problem, trajectory, lin, tau, W2):
        W1, WP1 = metric_weights(problem, trajectory, "cost")
        return lq_solve(lin.A, lin.B, W1 + tau * (W2[0] - W1), WP1 + tau * (W2[1] - WP1), lin.q, lin.r, lin.p)

    regulator = lambda problem, trajectory, lin: jaxsens.Regulator().gains(problem, trajectory, lin)
    for name, (problem, curve) in curves.items():
        gains = jit(jaxsens.Regulator().gains_along)(problem, curve.xs, curve.us)
        trajectory = jit(lambda *a: projection(*a)[0])(problem, curve.xs, curve.us, gains)  # the first iterate
        lin = jit(linearize)(problem, trajectory)
        gains = jit(regulator)(problem, trajectory, lin)  # the regulator along it, as the loop's
        W2 = jit(weights)(problem, trajectory, lin, gains)
        pieces = {
            "linearization (jax.jacfwd of the interval maps)": (linearize, (problem, trajectory)),
            "regulator gains (a Riccati recursion)": (regulator, (problem, trajectory, lin)),
            "costate and exact Hessian weights": (weights, (problem, trajectory, lin, gains)),
            "one LQ solve (Riccati, affine, forward)": (solve, (problem, trajectory, lin, taus[0], W2)),
            "the nine damped LQ solves, vmapped": (
                jax.vmap(solve, in_axes=(None, None, None, 0, None)),
                (problem, trajectory, lin, taus[1:], W2),
            ),
            "one projection (a line-search trial)": (
                lambda *a: projection(*a)[1],
                (problem, trajectory.xs, trajectory.us, gains),
            ),
        }
        print(
            f"one Newton iteration's pieces, {name} problem ({problem.n} states, {n_intervals + 1} points), "
            f"ms (median of {repeats}):",
            flush=True,
        )
        for label, (fn, args) in pieces.items():
            print(f"  {label:48s} {1e3 * _median_time(jit(fn), *args, repeats=repeats):8.1f}", flush=True)
        arrays, static = eqx.partition((problem, trajectory, lin, gains), eqx.is_array)
        hessian = (
            jax.jit(lambda arrays: weights(*eqx.combine(arrays, static)), compiler_options=jaxsens.compiler_options())
            .lower(arrays)
            .compile()
        )
        print(
            f"  the costate and Hessian weights: {_flops(hessian) / n_intervals:,.0f} flops per interval (XLA's count)",
            flush=True,
        )


def gradient_build(n_intervals=350, repeats=3):
    """d J*/d mu through the standard problem's Newton solve (implicit adjoint, from zero
    controls): tracing and lowering, program size, XLA compile, median run."""
    problem = viv.problem(n_intervals=n_intervals)
    guess = jnp.zeros((problem.ts.shape[0], 3))

    def optimal_cost(mu):
        return jaxsens.pronto(eqx.tree_at(lambda p: p.params.mu, problem, mu), guess, order=2, throw=False).cost

    t0 = time.perf_counter()
    lowered = jax.jit(jax.grad(optimal_cost), compiler_options=jaxsens.compiler_options()).lower(0.7)
    lower_s = time.perf_counter() - t0
    lines = len(lowered.as_text().splitlines())
    t0 = time.perf_counter()
    compiled = lowered.compile()
    compile_s = time.perf_counter() - t0
    run_s, gradient = _median_time(compiled, 0.7, repeats=repeats), compiled(0.7)
    print(
        f"gradient of the Newton solve's optimal cost in mu, {n_intervals + 1} points: trace and lower "
        f"{lower_s:.1f} s, {lines} lines of StableHLO, XLA compile {compile_s:.1f} s, run {run_s:.2f} s "
        f"(dJ*/dmu = {float(gradient):.10g})",
        flush=True,
    )


STEPS = {
    "1": dynamics_cost,
    "2": hessian_compile,
    "3": trace_and_compile,
    "4": graph_sizes,
    "5": sweep_options,
    "6": scalarized_solves,
    "7": iteration_pieces,
    "8": gradient_build,
}

if __name__ == "__main__":
    chosen = sys.argv[1:] or list(STEPS)
    unknown = [s for s in chosen if s not in STEPS]
    if unknown:
        sys.exit(f"unknown step(s) {unknown}: choose from {list(STEPS)} (default: all)")
    for step in chosen:
        STEPS[step]()
