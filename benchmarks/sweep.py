"""Benchmark 1, the friction sweep: 1000 closed-loop rollouts of the vehicle, mu = r mu0.

The nominal is the standard problem's optimum (10 s on a 1001-point grid, so that one RK4 step
per interval is the targets' dt = 0.01 s; Newton PRONTO from zero controls) and the feedback the
medium-gain time-varying LQR around it (`jaxsens.tvlqr` with Q, 50 R, P). Every implementation
simulates the same sample-and-hold law U = u*_k + K_k (x*_k - x_k) for r in
linspace(0.55, 1.75, 1000) and returns all the states (1000, 1001, 8):

- `jaxsens`: `jax.jit(jax.vmap(jaxsens.rollout))` over the frictions, one compiled call, with
  the vehicle's dynamics scalarized with sin and cos that XLA vectorizes
  (`jaxsens.scalarize(viv.dynamics, trig="polynomial")`) and RK4's stages unrolled
  (`rollout`'s default) (`compile_s` is the time to trace and compile it, `run_s` the
  compiled call's);
- `jaxsens, JAX's sin and cos` (one step per interval only): the same with
  `jaxsens.scalarize(viv.dynamics)`, whose float64 sin and cos XLA computes by a scalar call per
  element;
- `jaxsens.sweep, 2 devices`: the same rollouts through `jaxsens.sweep`, sharded over two host
  devices (`--xla_force_host_platform_device_count=2`: one per core of this machine; a single
  vmapped call gains little from the second core, `benchmarks/README.md`, 'Friction sweep';
  `compile_s` is its first call's time less `run_s`);
- `numpy batched`, `numpy loop`, `scipy solve_ivp`: see `numpy_viv.py` (the per-rollout ones
  time the 5 reference rollouts and extrapolate to 1000: `extrapolated_from`).

The RK4 implementations run twice: one step per interval (dt = 0.01 s, the targets' "RK4 with
dt = 0.01 or better", and the library's default of one step per interval) and `substeps=2`
(dt = 0.005 s).
Accuracy (`max_state_error`): the largest absolute state error, over every grid point and state
of 5 rollouts spread over the range (both ends included), against `numpy_viv.reference`.
Each implementation runs in its own process (`common.isolated`).
"""

import os
import statistics

import jax

jax.config.update("jax_enable_x64", True)

import common  # noqa: E402
import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import numpy_viv  # noqa: E402
import solve  # noqa: E402

import jaxsens  # noqa: E402
from jaxsens.models import viv  # noqa: E402

RATIOS = (0.55, 1.75)
N_INTERVALS = 1000  # dt = 10 s / 1000 = 0.01 s with one RK4 step per interval
N_REFERENCE = 5
INTEGRATORS = {1: "RK4, 1 step per interval", 2: "RK4, 2 steps per interval"}


def config(quick):
    """Grid, batch and repeats; --quick uses a 141-point grid and fewer repeats."""
    return {
        "n_intervals": 140 if quick else N_INTERVALS,
        "n_rollouts": 1000,
        "repeats": {"jaxsens": 3 if quick else 10, "numpy": 1 if quick else 3},
    }


def frictions(n_rollouts):
    """mu = r mu0 for r in linspace(0.55, 1.75, n_rollouts)."""
    return float(viv.Params().mu) * np.linspace(*RATIOS, n_rollouts)


def nominal_file(workdir, n_intervals):
    """The standard optimum with its medium gains K (N, 3, 8), as an .npz in `workdir`."""
    path = os.path.join(workdir, f"nominal_{n_intervals}.npz")
    if not os.path.exists(path):
        opt = np.load(solve.standard_optimum(workdir, n_intervals))
        traj = jaxsens.Trajectory(opt["ts"], opt["xs"], opt["us"])
        K = jaxsens.tvlqr(viv.dynamics, traj, viv.Q, 50 * viv.R, viv.P, viv.Params())
        np.savez(path, ts=opt["ts"], xs=opt["xs"], us=opt["us"], K=K)
    return path


def reference_file(workdir, nominal_path, n_rollouts):
    """All frictions, the reference rollouts' indices and their reference states, as an .npz."""
    path = nominal_path.replace("nominal_", "reference_").replace(".npz", f"_{n_rollouts}.npz")
    if not os.path.exists(path):
        mus = frictions(n_rollouts)
        index = np.unique(np.round(np.linspace(0, n_rollouts - 1, N_REFERENCE)).astype(int))
        xs = numpy_viv.reference(dict(np.load(nominal_path)), mus[index])
        np.savez(path, mus=mus, index=index, xs=xs)
    return path


def _rollouts(nominal_file, reference_file, substeps, trig):
    """What both jaxsens workers share: the nominal, its gains, the frictions, the reference
    and `simulate(mu, trajectory, K)`, one rollout's states (`trig`: `scalarize`'s)."""
    nominal, ref = np.load(nominal_file), np.load(reference_file)
    traj = jaxsens.Trajectory(nominal["ts"], nominal["xs"], nominal["us"])
    base = viv.Params()
    dynamics = jaxsens.scalarize(viv.dynamics, trig=trig)

    def simulate(mu, traj, K):
        params = eqx.tree_at(lambda p: p.mu, base, mu)
        return jaxsens.rollout(dynamics, traj, K, params, substeps=substeps).xs

    return traj, jnp.asarray(nominal["K"]), jnp.asarray(ref["mus"]), ref, simulate


def jaxsens_sweep(nominal_file, reference_file, substeps, repeats, trig="polynomial"):
    """Worker: every rollout in one `jax.jit(jax.vmap(rollout))` call."""
    traj, K, mus, ref, simulate = _rollouts(nominal_file, reference_file, substeps, trig)
    compile_times, compiled = common.timed(
        lambda: (
            jax.jit(jax.vmap(simulate, in_axes=(0, None, None)), compiler_options=jaxsens.compiler_options())
            .lower(mus, traj, K)
            .compile()
        ),
        1,
    )
    times, xs = common.timed(lambda: compiled(mus, traj, K).block_until_ready(), repeats)
    return {
        "compile_s": compile_times[0],
        "run_times": times,
        "max_state_error": common.max_error(np.asarray(xs)[ref["index"]], ref["xs"]),
    }


SHARDED_DEVICES = 2


def jaxsens_sharded(nominal_file, reference_file, substeps, repeats):
    """Worker: every rollout through `jaxsens.sweep`, sharded over the host devices."""
    traj, K, mus, ref, simulate = _rollouts(nominal_file, reference_file, substeps, "polynomial")
    assert len(jax.devices()) == SHARDED_DEVICES, jax.devices()
    chunk = len(mus) // SHARDED_DEVICES
    run = lambda: jax.block_until_ready(jaxsens.sweep(simulate, mus, (traj, K), chunk_size=chunk))
    first, _ = common.timed(run, 1)  # traces and compiles, then runs
    times, xs = common.timed(run, repeats)
    return {
        "compile_s": first[0] - statistics.median(times),
        "run_times": times,
        "max_state_error": common.max_error(np.asarray(xs)[ref["index"]], ref["xs"]),
    }


def implementations(nominal, reference, repeats):
    """(implementation, integrator, module, function, kwargs) of every sweep to run."""
    paths = {"nominal_file": nominal, "reference_file": reference}
    out = []
    for substeps, integrator in INTEGRATORS.items():
        rk4 = dict(paths, substeps=substeps)
        jx = dict(rk4, repeats=repeats["jaxsens"])
        out.append(("jaxsens", integrator, "sweep", "jaxsens_sweep", jx))
        if substeps == 1:
            out.append(("jaxsens, JAX's sin and cos", integrator, "sweep", "jaxsens_sweep", dict(jx, trig="jax")))
        out += [
            (
                "jaxsens.sweep, 2 devices",
                integrator,
                "sweep",
                "jaxsens_sharded",
                dict(jx, env={"XLA_FLAGS": f"--xla_force_host_platform_device_count={SHARDED_DEVICES}"}),
            ),
            ("numpy batched", integrator, "numpy_viv", "batched", dict(rk4, repeats=repeats["numpy"])),
            ("numpy loop", integrator, "numpy_viv", "looped", dict(rk4, repeats=repeats["numpy"])),
        ]
    out.append(
        (
            "scipy solve_ivp",
            "RK45 adaptive, rtol = atol = 1e-8",
            "numpy_viv",
            "scipy_ivp",
            dict(paths, repeats=repeats["numpy"]),
        )
    )
    return out


def run(quick, workdir, progress=print):
    """Every sweep implementation: a list of records (benchmark "sweep")."""
    cfg = config(quick)
    n, B = cfg["n_intervals"], cfg["n_rollouts"]
    progress(f"sweep: nominal and medium gains ({n + 1}-point grid)")
    nominal = nominal_file(workdir, n)
    progress(f"sweep: reference rollouts (DOP853, rtol = atol = 1e-11, {N_REFERENCE} frictions)")
    reference = reference_file(workdir, nominal, B)
    records = []
    for name, integrator, module, function, kwargs in implementations(nominal, reference, cfg["repeats"]):
        result = common.isolated(module, function, **kwargs)
        substeps = kwargs.get("substeps")
        records.append(
            common.record(
                "sweep",
                name,
                result,
                integrator=integrator,
                n_rollouts=B,
                n_intervals=n,
                dt=None if substeps is None else 10.0 / (n * substeps),
            )
        )
        r = records[-1]
        progress(
            f"  {name:16s} {integrator:26s} run {r['run_s']:9.4f} s  compile {r['compile_s']:5.1f} s  "
            f"error {r['max_state_error']:.2e}  {r['peak_mem_mb']:.0f} MB"
        )
    return records
