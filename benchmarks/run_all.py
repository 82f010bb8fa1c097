"""Run every benchmark: `python benchmarks/run_all.py [--quick]`.

Runs `solve.py`, `sweep.py`, `scaling.py` and `orders.py` (in that order: the sweep reuses the
standard optimum that the solve benchmark computes), writes the records to `benchmarks/results.json`,
prints the tables of `report.py` and writes them into `benchmarks/README.md` between the
results markers. `--quick` (a 141-point grid, fewer sizes and repeats: a smoke test, not timed;
the full run takes 25-40 minutes on the 2-core AMD EPYC machine) writes
`benchmarks/results_quick.json` and leaves the README alone, so that it never overwrites the
full results.
"""

import argparse
import json
import os
import tempfile
import time

import common
import orders
import report
import scaling
import solve
import sweep

README = os.path.join(common.HERE, "README.md")
BEGIN, END = "<!-- results:begin -->", "<!-- results:end -->"


def progress(message):
    print(message, flush=True)


def update_readme(tables):
    """Replace what is between the results markers of README.md with `tables`."""
    with open(README) as f:
        text = f.read()
    head, rest = text.split(BEGIN)
    _, tail = rest.split(END)
    with open(README, "w") as f:
        f.write(f"{head}{BEGIN}\n{tables}{END}{tail}")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes, results_quick.json, README untouched")
    args = parser.parse_args()
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="jaxsens-bench-") as workdir:
        records = []
        for benchmark in (solve, sweep, scaling, orders):
            records += benchmark.run(args.quick, workdir, progress)
    out = os.path.join(common.HERE, "results_quick.json" if args.quick else "results.json")
    with open(out, "w") as f:
        json.dump(records, f, indent=1)
    tables = report.markdown(records, args.quick)
    progress("\n" + tables)
    if not args.quick:
        update_readme(tables)
    progress(f"wrote {out}{'' if args.quick else ' and README.md'} in {time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
