"""`jaxsens.sweep`: sharded across (forced) host devices, chunked, and equal to a plain vmap."""

import json
import os
import pathlib
import re
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import sweep_worker
from jax.sharding import Mesh

import jaxsens as js

HERE = pathlib.Path(__file__).parent


def run_worker(B, devices, out):
    env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={devices}", PYTHONPATH=str(HERE))
    proc = subprocess.run(
        [sys.executable, str(HERE / "sweep_worker.py"), str(B), str(out)],
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_sweep_equals_vmap_and_rejects_bad_batches():
    nominal = sweep_worker.nominal()
    c = sweep_worker.damping(37)  # not a multiple of the chunk: padding and remainder
    E = js.sweep(sweep_worker.error, c, nominal, chunk_size=8)
    ref = jax.vmap(lambda c: sweep_worker.error(c, *nominal))(c)
    np.testing.assert_allclose(E, ref, rtol=1e-12)
    gathered = js.sweep(sweep_worker.error, c, nominal, chunk_size=8, gather=True)
    assert isinstance(gathered, np.ndarray) and np.array_equal(gathered, np.asarray(E))
    with pytest.raises(ValueError, match="same leading size"):
        js.sweep(lambda b: b["a"], {"a": c, "b": c[:3]})
    with pytest.raises(ValueError, match=r"got a list of 3 scalars: `jnp.asarray\(batch\)`"):
        js.sweep(lambda b: b, [0.4, 0.5, 0.6])
    dicts = [{"m": 0.4, "c": 0.1}, {"m": 0.5, "c": 0.2}]
    advice = "jax.tree.map(lambda *v: jnp.stack(v), *batch)"
    with pytest.raises(ValueError, match=r"got a list of 2 dicts of scalars: `" + re.escape(advice)):
        js.sweep(lambda b: b["m"] * b["c"], dicts)
    with pytest.raises(ValueError, match=r"got \[\{'m': 0.4\}, 0.5\]"):  # mixed: no advice to stack
        js.sweep(lambda b: b, [{"m": 0.4}, 0.5])
    stacked = eval(advice, {"jax": jax, "jnp": jnp, "batch": dicts})  # the advice, as printed, works
    np.testing.assert_allclose(js.sweep(lambda b: b["m"] * b["c"], stacked), [0.04, 0.1])
    with pytest.raises(TypeError, match="args"):
        js.sweep(sweep_worker.error, c, nominal[0])
    with pytest.raises(ValueError, match="chunk_size"):
        js.sweep(sweep_worker.error, c, nominal, chunk_size=0)
    with pytest.raises(ValueError, match="chunk_size"):
        js.sweep(sweep_worker.error, c, nominal, chunk_size=2.5)


def test_a_scalarized_function_swept_under_two_meshes():
    """`scalarize` keeps one program per mesh: a program traced inside one `shard_map` failed
    when replayed inside another (\"context mesh ... should match the aval mesh\")."""
    f = js.scalarize(lambda x: jnp.sin(x) * x[0])
    x = jnp.linspace(0.0, 1.0, 12).reshape(3, 4)
    other = js.sweep(f, x, mesh=Mesh(np.asarray(jax.devices()), ("other",)))
    default = js.sweep(f, x)
    ref = jax.vmap(lambda x: jnp.sin(x) * x[0])(x)
    np.testing.assert_allclose(other, ref, rtol=1e-14)
    np.testing.assert_allclose(default, ref, rtol=1e-14)


def test_sharded_sweep_on_four_devices_matches_and_memory_is_bounded(tmp_path):
    """100,000 rollouts on 4 forced host devices give the single-device numbers, and the peak
    memory of 100,000 is that of 10,000 (all trajectories at once would need > 300 MB more)."""
    big = run_worker(100_000, 4, tmp_path / "big.npy")
    small = run_worker(10_000, 4, tmp_path / "small.npy")
    assert big["devices"] == 4
    E = js.sweep(sweep_worker.error, sweep_worker.damping(100_000), sweep_worker.nominal(), chunk_size=1000)
    np.testing.assert_allclose(np.load(tmp_path / "big.npy"), E, rtol=1e-12)
    materialized_mb = 90_000 * 201 * 2 * 8 / 2**20
    assert big["peak_rss_mb"] - small["peak_rss_mb"] < 0.2 * materialized_mb, (big, small)
