"""The results as markdown: one table per benchmark, and the targets, met or missed.

Targets (1 GB is read as 1024 MiB, the unit of `peak_mem_mb`):
- the sweep of 1000 rollouts at dt = 0.01 s (RK4, 1 step per interval) in <= 0.2 s, and
  >= 5x faster than numpy batched on the same integrator;
- the standard solve >= 20x faster than IPOPT, at a cost at most 1% above IPOPT's;
- the sensitivity solve >= 20x faster than IPOPT, in <= 1 GB peak memory;
- compilation <= 20 s for any solve, cold, and "much less" with JAX's persistent compilation
  cache (read here as at most a fifth of the cold compile);
- the orders claim: from a common start, exact Newton PRONTO reaches first order's optimum
  (cost within 1e-6 relative) in several (>= 3) times fewer iterations, on both problems.
Every jaxsens solver variant (order 2 and order 1) and sweep path is checked on its own.
"""

SWEEP_TARGET_INTEGRATOR = "RK4, 1 step per interval"
FINER_INTEGRATOR = "RK4, 2 steps per interval"
ORDERS_CLAIM = "jaxsens order 2, exact Hessian"
CACHED = "jaxsens order 2, persistent cache"


def _find(records, benchmark, implementation, **fields):
    return next(
        r
        for r in records
        if r["benchmark"] == benchmark
        and r["implementation"] == implementation
        and all(r.get(k) == v for k, v in fields.items())
    )


def _jaxsens_solves(records):
    return [r for r in records if r["benchmark"].startswith("solve/") and r["implementation"] != "ipopt"]


def _target(name, value, limit, at_most, unit):
    """A target row: `value` against `limit` (an upper bound if `at_most`), with its margin."""
    met = value <= limit if at_most else value >= limit
    if unit == "%":
        gap = f"{abs(limit - value):.2f} percentage points"
        margin = f"{gap} to spare" if met else f"missed by {gap}"
        shown = f"{value:+.2f}%"
    else:
        factor = limit / value if at_most else value / limit
        shown_factor = factor if met else 1 / factor
        digits = 2 if shown_factor < 1.1 else 1  # "missed by 1.04x", not "1.0x"
        margin = f"{shown_factor:.{digits}f}x to spare" if met else f"missed by {shown_factor:.{digits}f}x"
        shown = {"s": f"{value:.3g} s", "x": f"{value:.2f}x", "MiB": f"{value:.0f} MiB", "rel": f"{value:.1e}"}[unit]
    return {"target": name, "measured": shown, "met": met, "margin": margin}


def targets(records):
    """The targets, each with its measured value, met or not, and the margin."""
    npb = _find(records, "sweep", "numpy batched", integrator=SWEEP_TARGET_INTEGRATOR)
    rows = []
    for jx in (
        r
        for r in records
        if r["benchmark"] == "sweep"
        and r["implementation"].startswith("jaxsens")
        and r["integrator"] == SWEEP_TARGET_INTEGRATOR
    ):
        who = jx["implementation"]
        rows += [
            _target(
                f"sweep of {jx['n_rollouts']} rollouts, dt = {jx['dt']:g} s, <= 0.2 s ({who})",
                jx["run_s"],
                0.2,
                True,
                "s",
            ),
            _target(f"sweep >= 5x faster than numpy batched ({who})", npb["run_s"] / jx["run_s"], 5, False, "x"),
        ]
    cold = [r for r in _jaxsens_solves(records) if r["implementation"] != CACHED]
    for r in cold:
        problem, who = r["benchmark"].split("/")[1], r["implementation"]
        rows.append(_target(f"{problem} solve ({who}) >= 20x faster than IPOPT", r["ipopt_speedup"], 20, False, "x"))
        if problem == "standard":
            rows.append(_target(f"standard cost ({who}) <= 1% above IPOPT's", 100 * r["cost_vs_ipopt"], 1, True, "%"))
        else:
            rows.append(_target(f"sensitivity solve ({who}) peak memory <= 1 GB", r["peak_mem_mb"], 1024, True, "MiB"))
    slowest = max(cold, key=lambda r: r["compile_s"])
    rows.append(
        _target(
            f"compile <= 20 s for any solve, cold (slowest: {slowest['benchmark']}, {slowest['implementation']})",
            slowest["compile_s"],
            20,
            True,
            "s",
        )
    )
    for r in (r for r in records if r["implementation"] == CACHED):
        problem = r["benchmark"].split("/")[1]
        first = _find(records, r["benchmark"], "jaxsens order 2")
        rows.append(
            _target(
                f"{problem} solve: compile with the persistent cache <= 1/5 of cold "
                f"({r['compile_s']:.1f} s against {first['compile_s']:.1f} s)",
                first["compile_s"] / r["compile_s"],
                5,
                False,
                "x",
            )
        )
        if problem == "sensitivity":
            rows.append(
                _target(f"sensitivity solve ({CACHED}) peak memory <= 1 GB", r["peak_mem_mb"], 1024, True, "MiB")
            )
    for r in records:
        if r["benchmark"].startswith("orders/") and r["implementation"] == ORDERS_CLAIM:
            problem = r["benchmark"].split("/")[1]
            rows.append(
                _target(
                    f"{problem}: exact Newton's optimum within 1e-6 of order 1's (relative)",
                    r["rel_cost_gap"],
                    1e-6,
                    True,
                    "rel",
                )
            )
            rows.append(
                _target(
                    f"{problem}: exact Newton in >= 3x fewer iterations than order 1",
                    r["iteration_ratio"],
                    3,
                    False,
                    "x",
                )
            )
    return rows


def _table(header, rows):
    lines = ["| " + " | ".join(header) + " |", "|" + " --- |" * len(header)]
    return "\n".join(lines + ["| " + " | ".join(str(c) for c in row) + " |" for row in rows])


def _sweep_table(records):
    sweeps = [r for r in records if r["benchmark"] == "sweep"]
    rows = []
    for r in sweeps:
        same = r["integrator"] if r["dt"] else FINER_INTEGRATOR  # scipy: against the finer RK4
        jx = _find(records, "sweep", "jaxsens", integrator=same)
        vs = f"{r['run_s'] / jx['run_s']:.2f}x" + ("" if r["dt"] else " (vs 2 steps)")
        extra = f" (from {r['extrapolated_from']})" if "extrapolated_from" in r else ""
        step = f", dt = {r['dt']:g} s" if r["dt"] else ""
        rows.append(
            [
                r["implementation"],
                r["integrator"] + step,
                f"{r['run_s']:.4g}{extra}",
                f"{r['compile_s']:.1f}",
                r["repeats"],
                f"{r['peak_mem_mb']:.0f}",
                f"{r['max_state_error']:.1e}",
                vs,
            ]
        )
    return _table(
        [
            "implementation",
            "integrator",
            "run (s)",
            "compile (s)",
            "repeats",
            "peak (MiB)",
            "max state error",
            "time / jaxsens's",
        ],
        rows,
    )


def _solve_table(records):
    rows = [
        [
            r["benchmark"].split("/")[1],
            r["implementation"],
            f"{r['cost']:.6f}",
            f"{100 * r['cost_vs_ipopt']:+.3f}%",
            r["iterations"],
            r["status"],
            f"{r['run_s']:.3g}",
            f"{r['compile_s']:.1f}",
            r["repeats"],
            f"{r['peak_mem_mb']:.0f}",
            f"{r['ipopt_speedup']:.1f}x",
        ]
        for r in records
        if r["benchmark"].startswith("solve/")
    ]
    return _table(
        [
            "problem",
            "implementation",
            "cost",
            "cost vs IPOPT",
            "iterations",
            "status",
            "run (s)",
            "compile (s)",
            "repeats",
            "peak (MiB)",
            "IPOPT time / this",
        ],
        rows,
    )


def _orders_table(records):
    rows = []
    for r in (r for r in records if r["benchmark"].startswith("orders/")):
        gap = f"{r['rel_cost_gap']:.1e}" if "rel_cost_gap" in r else ""
        ratio = f"{r['iteration_ratio']:.1f}x" if "iteration_ratio" in r else ""
        start = f"{r['start_cost']:.6f} ({r['start_iterations']} its)" if "start_cost" in r else ""
        rows.append(
            [
                r["benchmark"].split("/")[1],
                r["implementation"],
                start,
                f"{r['cost']:.10f}",
                gap,
                r["iterations"],
                ratio,
                r["status"],
                f"{r['run_s']:.3g}",
                f"{r['compile_s']:.1f}",
                r["repeats"],
                f"{r['peak_mem_mb']:.0f}",
            ]
        )
    return _table(
        [
            "problem",
            "implementation",
            "common start: cost",
            "cost",
            "gap to order 1",
            "iterations",
            "order 1 iterations / these",
            "status",
            "run (s)",
            "compile (s)",
            "repeats",
            "peak (MiB)",
        ],
        rows,
    )


def _iteration_table(records):
    rows = [
        [
            r["n_intervals"] + 1,
            f"{1e3 * r['run_s']:.2f}",
            f"{1e3 * r['run_s'] / (r['n_intervals'] + 1):.4f}",
            f"{r['compile_s']:.1f}",
            r["repeats"],
            f"{r['peak_mem_mb']:.0f}",
            f"{r['cost']:.4f}",
        ]
        for r in records
        if r["benchmark"] == "scaling/pronto_iteration"
    ]
    return _table(
        [
            "grid points",
            "ms per iteration",
            "ms per iteration and point",
            "compile (s)",
            "repeats",
            "peak (MiB)",
            "cost after 5 steps",
        ],
        rows,
    )


def _batch_table(records):
    scaling = [r for r in records if r["benchmark"] == "scaling/sweep"]
    rows = []
    for B in sorted({r["n_rollouts"] for r in scaling}):
        jx, npb = (
            next(r for r in scaling if r["n_rollouts"] == B and r["implementation"] == name)
            for name in ("jaxsens", "numpy batched")
        )
        rows.append(
            [
                B,
                f"{jx['run_s']:.4g}",
                f"{1e3 * jx['run_s'] / B:.3f}",
                f"{jx['peak_mem_mb']:.0f}",
                f"{npb['run_s']:.4g}",
                f"{npb['peak_mem_mb']:.0f}",
                f"{npb['run_s'] / jx['run_s']:.1f}x",
                f"{max(jx['max_state_error'], npb['max_state_error']):.1e}",
            ]
        )
    return _table(
        [
            "rollouts",
            "jaxsens (s)",
            "jaxsens ms per rollout",
            "jaxsens peak (MiB)",
            "numpy batched (s)",
            "numpy peak (MiB)",
            "numpy / jaxsens",
            "max state error (both)",
        ],
        rows,
    )


def _targets_table(records):
    rows = [[t["target"], t["measured"], "yes" if t["met"] else "**no**", t["margin"]] for t in targets(records)]
    return _table(["target", "measured", "met", "margin"], rows)


def _machine(records):
    m = records[0]["machine"]
    loads = [r["machine"]["load_avg_1m"] for r in records]
    return (
        f"Machine: {m['cpu']}, {m['cpus']} CPUs, {m['platform']}; Python {m['python']}, JAX {m['jax']}, "
        f"numpy {m['numpy']}, scipy {m['scipy']}, CasADi {m['casadi']}. Load average (1 min) when each "
        f"result was recorded: {min(loads):.2f} to {max(loads):.2f} (the machine is shared)."
    )


def markdown(records, quick=False):
    """Every table, and the machine they were measured on."""
    n = next(r["n_intervals"] for r in records if r["benchmark"] == "sweep")
    m = next(r["n_intervals"] for r in records if r["benchmark"].startswith("orders/"))
    dt = next(r["dt"] for r in records if r["benchmark"] == "scaling/sweep")
    sections = [
        ("Targets" + (" (quick run: smaller sizes than the targets assume)" if quick else ""), _targets_table),
        (f"Friction sweep ({n + 1}-point grid, 1000 rollouts)", _sweep_table),
        ("Optimization", _solve_table),
        (f"First against second order from a common start ({m + 1}-point grid)", _orders_table),
        ("Scaling: time per first-order PRONTO iteration against the grid", _iteration_table),
        (f"Scaling: sweep time against the number of rollouts (RK4, dt = {dt:g} s)", _batch_table),
    ]
    body = "\n\n".join(f"### {title}\n\n{table(records)}" for title, table in sections)
    return f"{body}\n\n{_machine(records)}\n"
