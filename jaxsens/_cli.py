"""The `jaxsens` command line: `jaxsens reproduce [--out DIR] [--quick]`, `jaxsens sweep
SOLUTIONS [--out DIR]`, `jaxsens bounded SOLUTIONS [--out DIR]`, `jaxsens figure5 SOLUTIONS
[--out DIR]`, `jaxsens --version`; `reproduce` and `sweep` also across processes with
`--coordinator HOST:PORT --num-processes N --process-id I` (or `--distributed` on a cluster
whose variables JAX reads, such as SLURM's)."""

import argparse
import os
import sys
import threading


def enable_persistent_cache(cache_dir: str):
    """JAX's persistent compilation cache in `cache_dir`, for every compilation (the CLI's
    setting; `benchmarks/solve.py` times solves with it). JAX's default keeps only those of a
    second or more; a reproduction also compiles dozens of smaller programs (the problems'
    checks, the feedback designs, the sweeps, the guesses' rollouts), and keeping them too made
    a warm `jaxsens reproduce` 2-5 s faster (32.4 and 31.0 against 34.5 and 35.9 s, alternating
    runs) at the same cold time (50.1 and 47.5 against 50.6 and 46.8 s)."""
    import jax

    jax.config.update("jax_compilation_cache_dir", cache_dir)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)


def _enable_jax(cache_dir: str):
    import jax

    jax.config.update("jax_enable_x64", True)
    enable_persistent_cache(cache_dir)


def _join(args) -> str | None:
    """`jax.distributed.initialize` with the command's process flags; why it failed, or None.
    JAX ends the process from C++ (a multi-line abort) when the processes do not all join in
    time, so a watchdog ends it first, after `--join-timeout` seconds, with one line."""
    import jax

    explicit = (args.coordinator, args.num_processes, args.process_id)
    if not args.distributed and all(v is None for v in explicit):
        return None
    jax.config.update("jax_cpu_collectives_implementation", "gloo")  # CPU's; a GPU's stay NCCL
    joined = threading.Event()

    def watchdog():
        if not joined.wait(args.join_timeout):
            where = args.coordinator or "the coordinator that JAX detected"
            print(
                f"jaxsens: not every process joined {where} within {args.join_timeout:g} s: check that all "
                f"{args.num_processes or 'the'} processes are started with the same --coordinator (process 0's "
                "address and a free port), distinct --process-id values, and that the port is reachable.",
                file=sys.stderr,
                flush=True,
            )
            os._exit(3)

    threading.Thread(target=watchdog, daemon=True).start()
    try:
        jax.distributed.initialize(
            coordinator_address=args.coordinator,
            num_processes=args.num_processes,
            process_id=args.process_id,
            initialization_timeout=int(args.join_timeout) + 60,  # the watchdog's, not JAX's abort
        )
    except (ValueError, RuntimeError) as e:  # e.g. no cluster detected for --distributed
        return f"cannot start the processes: {str(e).splitlines()[0]}"
    finally:
        joined.set()
    return None


def _writable(out: str) -> str | None:
    """Why `out` cannot take the reproduction's files, or None where it can (made if missing)."""
    try:
        os.makedirs(out, exist_ok=True)
    except OSError as e:
        return f"cannot create the output folder {out!r}: {e.strerror}"
    if not os.access(out, os.W_OK | os.X_OK):
        return f"cannot write into the output folder {out!r}: permission denied"
    return None


def main(argv=None):
    from . import __version__

    processes = argparse.ArgumentParser(add_help=False)
    group = processes.add_argument_group(
        "across processes",
        "each process computes its share of the friction sweeps; only process 0 prints and writes. "
        "Start one command per process, with the same --coordinator.",
    )
    group.add_argument("--coordinator", metavar="HOST:PORT", help="process 0's address and a free port")
    group.add_argument("--num-processes", type=int, metavar="N", help="how many processes take part")
    group.add_argument("--process-id", type=int, metavar="I", help="this process's number, 0 to N-1")
    group.add_argument(
        "--distributed",
        action="store_true",
        help="let JAX find the coordinator and this process's place from the cluster (e.g. under SLURM's srun)",
    )
    group.add_argument(
        "--join-timeout", type=float, default=300.0, metavar="S", help="seconds to wait for every process (300)"
    )
    cache = argparse.ArgumentParser(add_help=False)
    cache.add_argument(
        "--cache",
        default=os.path.join(os.path.expanduser("~"), ".cache", "jaxsens"),
        help="JAX's persistent compilation cache folder",
    )

    parser = argparse.ArgumentParser(prog="jaxsens", description=__doc__)
    parser.add_argument("--version", action="version", version=f"jaxsens {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    rep = sub.add_parser(
        "reproduce",
        parents=[cache, processes],
        help="the paper's Figures 1, 3, 4 on the built-in vehicle",
        description="Solve the vehicle's standard and sensitivity problems and sweep friction under the four "
        "feedback cases; write fig1.png, fig3.png, fig4.png, convergence.png, results.json and solutions.eqx "
        "into --out. One to two minutes on a 2-core CPU (less with the compilation cache warm); --quick: "
        "under a minute.",
    )
    rep.add_argument("--out", default="out", help="output folder, made if missing (default: ./out)")
    rep.add_argument("--quick", action="store_true", help="351 grid points and 13 frictions instead of 701 and 49")
    on_saved_optima = (
        (
            "sweep",
            [cache, processes],
            "Figures 3 and 4's friction sweeps of saved optima",
            "Sweep friction under the four feedback cases along the optima; write fig3.png, fig4.png and "
            "sweeps.json into --out.",
        ),
        (
            "bounded",
            [cache],
            "the vehicle with bounded inputs, solved by the barrier method",
            "Solve the standard and the sensitivity problem with |F| <= 150 N, |Psi| <= 0.3 rad, "
            "|nu| <= 1 m/s^2 from the unconstrained optima; write bounded.png and bounded.json into --out.",
        ),
        (
            "figure5",
            [cache],
            "the standard, open- and closed-loop sensitivity and ensemble optima under the tracking loop",
            "Solve the vehicle's closed-loop sensitivity problem under the medium and the high tracking "
            "gains and its ensemble problem, and sweep friction for them and the saved optima; write "
            "fig5.png and fig5.json into --out.",
        ),
    )
    for name, parents, summary, description in on_saved_optima:
        command = sub.add_parser(
            name,
            parents=parents,
            help=summary,
            description=description + " The optima are those that `jaxsens reproduce` saved (its "
            "solutions.eqx, of either grid).",
        )
        command.add_argument("solutions", help="a solutions.eqx that `jaxsens reproduce` wrote")
        command.add_argument("--out", default="out", help="output folder, made if missing (default: ./out)")
    args = parser.parse_args(argv)
    if args.command != "reproduce" and not os.path.isfile(args.solutions):
        return _fail(args, f"no file {args.solutions!r}; pass the solutions.eqx that `jaxsens reproduce` wrote")
    _enable_jax(args.cache)
    failure = _join(args) if args.command in ("reproduce", "sweep") else None
    if failure is not None:
        return _fail(args, failure)
    import jax

    first = jax.process_index() == 0
    if first:
        problem = _writable(args.out)
        if problem is not None:
            return _fail(args, f"{problem}; pass a folder you can write with --out")
    progress = (lambda s: print(s, flush=True)) if first else (lambda s: None)
    from .experiments import paper

    if args.command == "reproduce":
        paper.run(args.out, quick=args.quick, progress=progress)
    elif args.command == "sweep":
        paper.run_sweeps(args.solutions, args.out, progress=progress)
    elif args.command == "bounded":
        from .experiments import bounded

        bounded.run(args.out, args.solutions, progress=progress)
    else:
        from .experiments import figure5

        figure5.run(args.out, args.solutions, progress=progress)
    return 0


def _fail(args, why: str) -> int:
    print(f"jaxsens {args.command}: {why}.", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
