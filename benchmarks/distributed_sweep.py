"""A friction sweep in one process and across two on `jax.distributed`, on this machine's CPUs.

    python benchmarks/distributed_sweep.py [--rollouts 1000] [--repeats 5]

The sweep: `jaxsens.sweep` of the vehicle's closed-loop rollouts (TV-LQR gains along a
constant-control run, 10 s at dt = 0.01 s, RK4) over `--rollouts` frictions. Each process
times `jax.distributed.initialize` (for two), the first call (compile and run) and the median
of `--repeats` further calls; the result is gathered to every process. Process 0's times are
printed and written to `benchmarks/distributed_sweep.json`, with the largest difference
between the two runs' errors.
"""

import argparse
import json
import os
import socket
import statistics
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))


def worker(port, process_id, processes, rollouts, repeats, out):
    import jax

    jax.config.update("jax_enable_x64", True)
    t0 = time.perf_counter()
    if processes > 1:
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
        jax.distributed.initialize(f"127.0.0.1:{port}", num_processes=processes, process_id=process_id)
    init_s = time.perf_counter() - t0

    import equinox as eqx
    import jax.numpy as jnp

    import jaxsens as js
    from jaxsens.experiments import paper
    from jaxsens.models import viv

    problem = viv.problem(n_intervals=1000)
    nominal = problem.simulate(jnp.full((1001, 3), 0.1))
    gains = js.tvlqr(paper.VEHICLE, nominal, viv.Q, viv.R, viv.P, viv.Params())
    base = viv.Params()

    def error(r, trajectory, gains):
        p = eqx.tree_at(lambda p: p.mu, base, r * base.mu)
        return js.l2_error(js.rollout(paper.VEHICLE, trajectory, gains, p), trajectory, states=(0, 1))

    ratios = jnp.linspace(0.55, 1.75, rollouts)

    def run():
        return js.sweep(error, ratios, (nominal, gains), chunk_size=256, gather=True)

    t0 = time.perf_counter()
    E = run()
    first_s = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run()
        times.append(time.perf_counter() - t0)
    if process_id == 0:
        with open(out, "w") as f:
            json.dump({"init_s": init_s, "first_s": first_s, "run_s": times, "E": E.tolist()}, f)
    if processes > 1:
        jax.distributed.shutdown()


def launch(processes, rollouts, repeats, out):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    command = [sys.executable, __file__, "--worker", str(port), "--processes", str(processes)]
    command += ["--rollouts", str(rollouts), "--repeats", str(repeats), "--out", out]
    children = [subprocess.Popen([*command, "--id", str(i)]) for i in range(processes)]
    try:
        for child in children:
            if child.wait(timeout=900) != 0:
                raise SystemExit(f"a process of the {processes}-process run failed (exit {child.returncode})")
    finally:
        for child in children:
            if child.poll() is None:
                child.kill()
    with open(out) as f:
        return json.load(f)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rollouts", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--worker", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--id", type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument("--processes", type=int, default=1, help=argparse.SUPPRESS)
    parser.add_argument("--out", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker is not None:
        return worker(args.worker, args.id, args.processes, args.rollouts, args.repeats, args.out)
    import numpy as np

    record = {"rollouts": args.rollouts, "repeats": args.repeats}
    for processes in (1, 2):
        out = os.path.join(HERE, f".distributed_{processes}.json")
        record[processes] = launch(processes, args.rollouts, args.repeats, out)
        os.remove(out)
    one, two = record[1], record[2]
    record["max_difference"] = float(np.max(np.abs(np.asarray(one.pop("E")) - np.asarray(two.pop("E")))))
    print("| processes | initialize (s) | first call (s) | median call (s) | speed-up |")
    print("| --- | --- | --- | --- | --- |")
    for processes in (1, 2):
        r = record[processes]
        r["median_s"] = statistics.median(r["run_s"])
        speedup = record[1]["median_s"] / r["median_s"]
        print(f"| {processes} | {r['init_s']:.2f} | {r['first_s']:.2f} | {r['median_s']:.3f} | {speedup:.2f}x |")
    print(f"largest difference between the runs' errors: {record['max_difference']:.1e}")
    with open(os.path.join(HERE, "distributed_sweep.json"), "w") as f:
        json.dump({str(k): v for k, v in record.items()}, f, indent=1)


if __name__ == "__main__":
    main()
