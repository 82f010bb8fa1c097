import os
import shutil
import tempfile

# The tests check values, not speed: XLA compiles their programs with most optimizations off
# (about a third less compile time, which is most of the suite's), in this process and in the
# notebook kernels and `jaxsens reproduce` runs it starts. Set it to "false" to test the
# optimized programs.
os.environ.setdefault("JAX_DISABLE_MOST_OPTIMIZATIONS", "true")
# XLA's CPU compiler without its fusion emitters, as jaxsens's own calls compile
# (`jaxsens.compiler_options()`), for the programs the tests jit themselves too (the gradients'
# through the solver: 13.7 -> 5.9 s for one).
if "xla_cpu_use_fusion_emitters" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} --xla_cpu_use_fusion_emitters=false".strip()

import jax  # noqa: E402
import pytest  # noqa: E402

jax.config.update("jax_enable_x64", True)

_MADE = []


def _folder(variable: str, prefix: str) -> str:
    """The folder named by the environment `variable`: the caller's, or a temporary one that
    this process makes, sets there (for the subprocesses it starts) and removes at its end."""
    if variable not in os.environ:
        os.environ[variable] = tempfile.mkdtemp(prefix=prefix)
        _MADE.append(os.environ[variable])
    return os.environ[variable]


# One persistent compilation cache per test process, shared with the notebook kernels and the
# `jaxsens reproduce` subprocess it starts (they compile the same vehicle problems).
_folder("JAX_COMPILATION_CACHE_DIR", "jaxsens-cache-")
# Where `jaxsens reproduce --quick` writes; the vehicle notebook then loads its solutions.eqx.
_folder("JAXSENS_TEST_REPRODUCE_OUT", "jaxsens-reproduce-")


def pytest_unconfigure(config):
    """Remove the temporary folders this process made (before, each test run left its caches,
    tens of MB, in the temporary folder)."""
    for path in _MADE:
        shutil.rmtree(path, ignore_errors=True)


def pytest_collection_modifyitems(items):
    """Run the end-to-end reproduction first, then the vehicle notebook and the two-process
    command-line sweep, on one worker (the "vehicle" xdist group): they load the reproduction's
    optima (REPRODUCE_OUT/solutions.eqx) and find its compiled programs in the shared persistent
    cache, instead of solving and compiling again."""
    order = {"test_reproduce.py": 0, "vehicle_sensitivity.ipynb": 1, "test_the_cli_sweep_across": 2}

    def rank(item):
        return next((r for key, r in order.items() if key in item.nodeid), len(order))

    items.sort(key=rank)
    for item in items:
        if rank(item) < len(order):
            item.add_marker(pytest.mark.xdist_group("vehicle"))
