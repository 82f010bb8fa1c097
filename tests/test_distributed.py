"""Sweeps across two local processes on `jax.distributed` (gloo collectives on CPU) give the
one-process results: `jaxsens.sweep` of pronto solves (`distributed_sweeps.py`), and the
command line's friction sweeps of the vehicle, where only process 0 prints and writes. A
process that never meets its coordinator, and processes passing different batches, end with
one line that says what to check."""

import json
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
# one CPU device per process, whatever the caller forces; XLA's compile flags as conftest's
ENV = {**os.environ, "XLA_FLAGS": "--xla_cpu_use_fusion_emitters=false"}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _run_together(commands) -> list[tuple[int, str]]:
    """Start every command at once; their exit codes and outputs (stdout and stderr), each
    process ended whatever happens (a hang, a failure, an interrupt)."""
    processes = [
        subprocess.Popen(c, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True) for c in commands
    ]
    try:
        logs = [p.communicate(timeout=TIMEOUT_S)[0] for p in processes]
    finally:
        for p in processes:
            if p.poll() is None:
                p.kill()
                p.wait()
    return [(p.returncode, log) for p, log in zip(processes, logs)]


def _succeeded(runs):
    for i, (code, log) in enumerate(runs):
        assert code == 0, f"process {i} exited with {code}:\n{log[-3000:]}"


@pytest.mark.slow
def test_two_processes_sweep_as_one(tmp_path):
    out, port = tmp_path / "two.npz", _free_port()
    script = str(HERE / "distributed_sweeps.py")
    _succeeded(_run_together([[sys.executable, script, str(port), str(i), str(out)] for i in range(2)]))
    two = np.load(out)
    assert int(two["devices"]) == 2  # one mesh over both processes' devices
    np.testing.assert_allclose(two["solve_costs"], np.asarray(sweeps.solve_costs()), rtol=1e-14, atol=0)
    message = str(two["mismatch"])
    assert "`batch` differs between processes (6 elements on process 0, 5 on process 1)" in message
    assert "every process must pass the same `batch`" in message


def _jaxsens(*args, process_id=None, port=None):
    command = [sys.executable, "-m", "jaxsens", *args, "--cache", os.environ["JAX_COMPILATION_CACHE_DIR"]]
    if process_id is not None:
        command += ["--coordinator", f"127.0.0.1:{port}", "--num-processes", "2", "--process-id", str(process_id)]
    return command


@pytest.mark.slow
def test_the_cli_sweep_across_two_processes_writes_what_one_process_did(tmp_path):
    """`jaxsens sweep` of the optima that `jaxsens reproduce --quick` saved (test_reproduce.py
    runs it first, on this worker), as two processes: process 0 writes the sweeps that the
    one-process reproduction wrote, process 1 nothing. Within 1e-12: each process vmaps over
    its half of the frictions, and a different vmap width rounds differently (~1e-15), which
    the high-gain loops near instability amplify."""
    reproduced = Path(os.environ["JAXSENS_TEST_REPRODUCE_OUT"])
    port, outs = _free_port(), [tmp_path / "process0", tmp_path / "process1"]
    runs = _run_together(
        [
            _jaxsens("sweep", str(reproduced / "solutions.eqx"), "--out", str(outs[i]), process_id=i, port=port)
            for i in range(2)
        ]
    )
    _succeeded(runs)
    assert "friction sweeps of" in runs[0][1] and "wrote" in runs[0][1]
    assert "friction sweeps" not in runs[1][1] and not outs[1].exists()
    two = json.loads((outs[0] / "sweeps.json").read_text())
    one = json.loads((reproduced / "results.json").read_text())
    assert two["machine"]["processes"] == 2 and two["config"] == one["config"]
    assert two["claims"].keys() == one["claims"].keys()
    for protocol, cases in one["sweeps"].items():
        for feedback, methods in cases.items():
            for method, case in methods.items():
                got = two["sweeps"][protocol][feedback][method]
                assert got["diverged"] == case["diverged"]
                for key in ("E_position", "E_state"):
                    a, b = (np.array(c[key], dtype=float) for c in (got, case))  # None (diverged) -> nan
                    np.testing.assert_allclose(a, b, rtol=1e-12, atol=0, err_msg=f"{protocol}/{feedback}/{method}")
    for name in ("fig3.png", "fig4.png"):
        assert (outs[0] / name).stat().st_size > 0


def test_a_process_without_its_coordinator_ends_with_one_line(tmp_path):
    saved = tmp_path / "solutions.eqx"
    saved.write_bytes(b"")  # never read: joining comes first
    args = ("sweep", str(saved), "--out", str(tmp_path / "out"), "--join-timeout", "3")
    [(code, log)] = _run_together([_jaxsens(*args, process_id=1, port=_free_port())])
    lines = [line for line in log.splitlines() if line.strip()]
    assert code == 3 and len(lines) == 1, log
    assert lines[0].startswith("jaxsens: not every process joined 127.0.0.1:") and "--coordinator" in lines[0]
