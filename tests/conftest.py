import os
import tempfile

import jax
import pytest

jax.config.update("jax_enable_x64", True)

# One persistent compilation cache for the test session, shared with the notebook kernels and
# the `jaxsens reproduce` subprocess (they compile the same vehicle problems).
CACHE = os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", tempfile.mkdtemp(prefix="jaxsens-cache-"))


def pytest_collection_modifyitems(items):
    """Run the end-to-end reproduction first and the vehicle notebook after it, on one worker
    (the "vehicle" xdist group): the notebook then finds the reproduction's compiled solves in
    the shared persistent cache instead of compiling them again."""
    order = {"test_reproduce.py": 0, "vehicle_sensitivity.ipynb": 1}

    def rank(item):
        return next((r for key, r in order.items() if key in item.nodeid), len(order))

    items.sort(key=rank)
    for item in items:
        if rank(item) < len(order):
            item.add_marker(pytest.mark.xdist_group("vehicle"))
