"""What every benchmark shares: timing, isolation in a subprocess, and the result records.

- Timing: `timed` runs a function several times (wall clock, `time.perf_counter`; fewer when a
  time budget is spent); a record's `run_s` is the median, `repeats` how many runs it is the
  median of.
- Memory: each implementation runs in its own Python process (`isolated` starts `worker.py`),
  which reports its peak resident set size (VmHWM, see `worker.py`) when it is done: the whole
  process's peak, interpreter, imports, compilation and data included. The child's environment
  drops `JAX_COMPILATION_CACHE_DIR`, so every JAX compilation in it is cold.
- Records: one dict per (benchmark, implementation) with `benchmark`, `implementation`,
  `compile_s`, `run_s`, `repeats`, `peak_mem_mb`, an accuracy figure and `machine`.
"""

import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))


def timed(fn, repeats, budget_s=None):
    """Call `fn()` `repeats` times, or fewer (at least once) once the runs so far took more than
    `budget_s` seconds: (the wall times in seconds, the last result)."""
    times = []
    while len(times) < repeats and (budget_s is None or not times or sum(times) < budget_s):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return times, out


def max_error(xs, reference):
    """The largest absolute difference between two state arrays (NaN if either is not finite)."""
    err = np.abs(np.asarray(xs) - np.asarray(reference))
    return float(np.max(err)) if np.all(np.isfinite(err)) else float("nan")


def isolated(module, function, env=None, **kwargs):
    """Run `module.function(**kwargs)` in a fresh Python process (`worker.py`), with the extra
    environment variables `env`: its result dict."""
    env = {**{k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}, **(env or {})}
    with tempfile.NamedTemporaryFile(suffix=".json") as out:
        cmd = [sys.executable, os.path.join(HERE, "worker.py"), module, function, json.dumps(kwargs), out.name]
        done = subprocess.run(cmd, env=env, capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(f"{module}.{function}({kwargs}) failed:\n{done.stderr[-4000:]}")
        with open(out.name) as f:
            return json.load(f)


def machine():
    """The machine and software the numbers were taken on, and its load at the time."""
    import casadi
    import jax
    import scipy

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next(line.split(":", 1)[1].strip() for line in f if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return {
        "cpu": cpu,
        "cpus": os.cpu_count(),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "jax": jax.__version__,
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "casadi": casadi.__version__,
        "load_avg_1m": round(os.getloadavg()[0], 2),
    }


def record(benchmark, implementation, result, **extra):
    """A result record from a worker's dict (`compile_s`, `run_times`, `peak_mem_mb`, ...)."""
    result = dict(result)
    times = result.pop("run_times")
    return {
        "benchmark": benchmark,
        "implementation": implementation,
        "compile_s": result.pop("compile_s"),
        "run_s": statistics.median(times),
        "repeats": len(times),
        "peak_mem_mb": result.pop("peak_mem_mb"),
        **result,
        **extra,
        "machine": machine(),
    }


def jaxsens_iterations():
    """The regulators of jaxsens's two iterations, by name: PRONTO's, projecting with the
    regulator's gains (a second Riccati recursion per iteration), and the lean one, projecting
    with the descent's own LQ gains (`Regulator(projection="descent")`, DDP's forward pass)."""
    import jaxsens as js

    return {"jaxsens": js.Regulator(), "jaxsens, lean": js.Regulator(projection="descent")}
