"""`sweep` across two local processes on `jax.distributed` (gloo collectives on CPU) gives the
one-process results: the vehicle's closed-loop rollouts over frictions and pronto solves over
initial states (`distributed_sweeps.py`)."""

import os
import socket
import subprocess
import sys
from pathlib import Path

import distributed_sweeps as sweeps
import numpy as np
import pytest

HERE = Path(__file__).parent
TIMEOUT_S = 300


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_two_processes_sweep_as_one(tmp_path):
    out = tmp_path / "two.npz"
    port = _free_port()
    env = {**os.environ, "XLA_FLAGS": ""}  # one CPU device per process, whatever the caller forces
    processes = [
        subprocess.Popen(
            [sys.executable, str(HERE / "distributed_sweeps.py"), str(port), str(i), str(out)],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        for i in range(2)
    ]
    try:
        logs = [p.communicate(timeout=TIMEOUT_S)[0] for p in processes]
    finally:
        for p in processes:  # ended whatever happens: a hang, a failure, an interrupt
            if p.poll() is None:
                p.kill()
                p.wait()
    for i, (p, log) in enumerate(zip(processes, logs)):
        assert p.returncode == 0, f"process {i} exited with {p.returncode}:\n{log[-3000:]}"
    two = np.load(out)
    assert int(two["devices"]) == 2  # one mesh over both processes' devices
    np.testing.assert_allclose(two["rollout_errors"], np.asarray(sweeps.rollout_errors()), rtol=1e-14, atol=0)
    np.testing.assert_allclose(two["solve_costs"], np.asarray(sweeps.solve_costs()), rtol=1e-14, atol=0)
