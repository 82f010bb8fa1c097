"""The notebooks run top to bottom (the vehicle one on its quick grid)."""

import os
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = Path(__file__).parents[1] / "notebooks"


@pytest.mark.slow
@pytest.mark.parametrize("name", ["quickstart.ipynb", "vehicle_sensitivity.ipynb", "tuning.ipynb"])
def test_notebook_runs(name, monkeypatch):
    monkeypatch.setenv("JAXSENS_QUICK", "1")
    monkeypatch.setenv("MPLBACKEND", "Agg")
    solutions = Path(os.environ["JAXSENS_TEST_REPRODUCE_OUT"]) / "solutions.eqx"
    if name == "vehicle_sensitivity.ipynb" and solutions.exists():  # written by test_reproduce
        monkeypatch.setenv("JAXSENS_SOLUTIONS", str(solutions))
    nb = nbformat.read(NOTEBOOKS / name, as_version=4)
    NotebookClient(nb, timeout=900, kernel_name="python3", resources={"metadata": {"path": str(NOTEBOOKS)}}).execute()
