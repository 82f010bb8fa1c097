"""The `jaxsens` command line: `jaxsens reproduce [--out DIR] [--quick]`, `jaxsens --version`."""

import argparse
import os
import sys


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

    parser = argparse.ArgumentParser(prog="jaxsens", description=__doc__)
    parser.add_argument("--version", action="version", version=f"jaxsens {__version__}")
    sub = parser.add_subparsers(dest="command", required=True)
    rep = sub.add_parser(
        "reproduce",
        help="the paper's Figures 1, 3, 4 on the built-in vehicle",
        description="Solve the vehicle's standard and sensitivity problems and sweep friction under the four "
        "feedback cases; write fig1.png, fig3.png, fig4.png, convergence.png, results.json and solutions.eqx "
        "into --out. One to two minutes on a 2-core CPU (less with the compilation cache warm); --quick: "
        "under a minute.",
    )
    rep.add_argument("--out", default="out", help="output folder, made if missing (default: ./out)")
    rep.add_argument("--quick", action="store_true", help="351 grid points and 13 frictions instead of 701 and 49")
    rep.add_argument(
        "--cache",
        default=os.path.join(os.path.expanduser("~"), ".cache", "jaxsens"),
        help="JAX's persistent compilation cache folder",
    )
    args = parser.parse_args(argv)
    problem = _writable(args.out)
    if problem is not None:
        print(f"jaxsens reproduce: {problem}; pass a folder you can write with --out.", file=sys.stderr)
        return 2
    _enable_jax(args.cache)
    from .experiments import paper

    paper.run(args.out, quick=args.quick, progress=lambda s: print(s, flush=True))
    return 0


if __name__ == "__main__":
    sys.exit(main())
