"""The README's example runs as printed and computes what it says; the docs show the reproduction's numbers."""

import re
from pathlib import Path

import numpy as np
import pytest

README = Path(__file__).parents[1] / "README.md"


@pytest.mark.slow
def test_readme_example_runs_and_its_gradient_equals_finite_differences():
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), re.S)
    assert len(blocks) == 1, "the README's example is its one ```python block"
    namespace = {}
    exec(compile(blocks[0], str(README), "exec"), namespace)
    assert namespace["sol"].status == "successful" and namespace["sol_s"].status == "successful"
    assert namespace["sol_s"].trajectory.n == 4  # the state [x, dx/dc]
    E = np.asarray(namespace["E"])
    assert E.shape == (100_000,) and np.all(np.isfinite(E)) and np.all(E >= 0)
    # h = 1e-2: the central difference's error 9e-8 (relative); at 1e-3 the re-solves'
    # tolerance (-Dh.zeta < 1e-8) shows, 4e-5
    optimal_cost, h = namespace["optimal_cost"], 1e-2
    fd = (optimal_cost(9.81 + h) - optimal_cost(9.81 - h)) / (2 * h)
    np.testing.assert_allclose(namespace["dJ_dg"], fd, rtol=1e-6)


def test_vehicle_page_claims_table_is_that_of_docs_results():
    """The vehicle page's table of the reproduction's claims is `summary_table` of the claims in
    `docs/results.json`, as `jaxsens reproduce` prints it."""
    import json

    from jaxsens.experiments import paper

    claims = json.loads((README.parent / "docs" / "results.json").read_text())["claims"]
    assert paper.summary_table(claims) in (README.parent / "docs" / "vehicle.md").read_text()
