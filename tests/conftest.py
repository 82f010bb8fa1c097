import os
import tempfile

import jax

jax.config.update("jax_enable_x64", True)

# One persistent compilation cache for the test session, shared with the notebook kernels and
# the `jaxsens reproduce` subprocess (they compile the same vehicle problems).
CACHE = os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", tempfile.mkdtemp(prefix="jaxsens-cache-"))
