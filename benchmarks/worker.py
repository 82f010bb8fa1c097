"""Run one benchmark implementation in this process and write its result as JSON.

    python benchmarks/worker.py MODULE FUNCTION KWARGS_JSON OUT_JSON

imports MODULE (a file of benchmarks/), calls FUNCTION(**KWARGS), adds the process's peak
resident set size (`peak_mem_mb`, from `resource.getrusage(RUSAGE_SELF).ru_maxrss`) and writes
the dict to OUT_JSON. `common.isolated` is the caller.
"""

import importlib
import json
import resource
import sys


def main(module, function, kwargs, out):
    result = getattr(importlib.import_module(module), function)(**json.loads(kwargs))
    result["peak_mem_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # KiB on Linux
    with open(out, "w") as f:
        json.dump(result, f)


if __name__ == "__main__":
    main(*sys.argv[1:])
