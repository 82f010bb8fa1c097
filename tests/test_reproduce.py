"""`jaxsens reproduce --quick` end to end: figures, results.json, diverged flags."""

import json
import os
import pathlib
import subprocess
import sys

import jax.numpy as jnp
import numpy as np
import pytest

import jaxsens as js
from jaxsens.experiments import paper
from jaxsens.models import viv


@pytest.mark.slow
def test_reproduce_quick():
    tmp_path = pathlib.Path(os.environ["JAXSENS_TEST_REPRODUCE_OUT"])
    subprocess.run(
        [
            sys.executable,
            "-m",
            "jaxsens",
            "reproduce",
            "--quick",
            "--out",
            str(tmp_path),
            "--cache",
            os.environ["JAX_COMPILATION_CACHE_DIR"],
        ],
        check=True,
    )
    for name in ("fig1.png", "fig3.png", "fig4.png", "results.json", "solutions.eqx"):
        assert (tmp_path / name).stat().st_size > 0
    rec = json.loads((tmp_path / "results.json").read_text())
    assert set(rec["solves"]) == {"standard", "sensitivity"}
    for s in rec["solves"].values():
        assert s["result"] == "successful"
        assert abs(s["tracking"] + s["sensitivity"] - s["cost"]) < 1e-9 * s["cost"]
    # the guided multistart reaches the manoeuvre (mass to the back at both hairpins) whose
    # minimum is more than 1% below the one zero controls end in
    ms = rec["multistart"]
    assert ms["starts"] == ["zero controls", "front, front", "front, back", "back, front", "back, back"]
    best = ms["starts"].index(ms["best"])
    assert ms["best"] == "back, back" and max(ms["mass_at_hairpins"][best]) < -0.2
    assert ms["costs"][best] < 0.99 * ms["costs"][0]
    assert rec["solves"]["standard"]["cost"] == ms["costs"][best]
    assert ms["sensitivity"]["from"] == ["back, back"]
    assert rec["solves"]["sensitivity"]["cost"] == min(c for c in ms["sensitivity"]["costs"] if c is not None)
    assert len(rec["ratios"]) == 13
    for protocol in ("shared", "own"):
        for fb in ("none", "medium", "high", "partial"):
            for m in ("standard", "sensitivity"):
                case = rec["sweeps"][protocol][fb][m]
                assert len(case["E_position"]) == 13
                # a diverged element is flagged and carries no number
                for E, bad in zip(case["E_position"], case["diverged"]):
                    assert (E is None) == bad


def test_results_json_has_no_nan():
    """Non-finite numbers, in arrays or in lists at any depth, are written as null (JSON has
    no nan)."""
    record = {"costs": [1.0, float("nan")], "sweep": np.array([[np.nan, 1.0], [np.inf, 2.0]]), "n": 3}
    assert paper._jsonable(record) == {"costs": [1.0, None], "sweep": [[None, 1.0], [None, 2.0]], "n": 3}
    json.dumps(paper._jsonable(record), allow_nan=False)


def test_claims_compare_the_methods_where_both_stay_bounded():
    """`claims` gives each method's mean E over its own bounded runs, and the ratio and the
    count of lower errors over the frictions where neither diverged. Here the means over each
    method's own runs read 0.35 (1.05 against 3.0), but at the one friction where both stay
    bounded the sensitivity trajectory's error is twice the standard one's."""
    E = {"standard": [5.0, 9.0, 1.0, np.nan], "sensitivity": [np.nan, 9.0, 2.0, 0.1]}
    results = {
        "ratios": np.array([0.5, 1.0, 1.5, 2.0]),
        "sweeps": {"shared": {"high": {m: {"E_position": np.array(e)} for m, e in E.items()}}},
    }
    c = paper.claims(results)["shared/high"]
    assert c["of"] == 3 and c["both_bounded"] == 1 and c["sensitivity_lower_at"] == 0
    assert c["mean_E_standard"] == 3.0 and c["mean_E_sensitivity"] == 1.05  # r = 1 excluded
    assert c["ratio_where_both"] == 2.0
    assert c["diverged_standard"] == 1 and c["diverged_sensitivity"] == 1
    results["sweeps"]["shared"]["high"]["sensitivity"]["E_position"][0] = 1.0
    c = paper.claims(results)["shared/high"]
    assert c["both_bounded"] == 2 and c["sensitivity_lower_at"] == 1 and c["ratio_where_both"] == 0.5
    assert "| shared | high | 3.0000 | 1.0333 | 0.500 | 1/2 | 1 / 0 |" in paper.summary_table(paper.claims(results))


def test_paper_tools_name_their_misuse(tmp_path):
    """`paper.gains` refuses an unknown feedback (listing the known ones) and a sensitivity
    trajectory (naming `paper.nominal`); `paper.load_solutions` of a file of the other grid
    names the `quick` to pass."""
    N = 351
    zeros = lambda n: js.Trajectory(viv.grid(N - 1), jnp.zeros((N, n)), jnp.zeros((N, 3)))
    with pytest.raises(ValueError, match=r"`feedback` must be one of \['none', 'medium', 'high', 'partial'\]"):
        paper.gains(zeros(8), "low")
    with pytest.raises(ValueError, match=r"has 16 states, the vehicle 8: .* `paper.nominal\(solution\)`"):
        paper.gains(zeros(16), "medium")
    quick = paper._problems(paper.config(True))
    paper.save_solutions(
        tmp_path / "s.eqx", {m: (js.Solution.like(quick[m].ts, quick[m].n, 3, 200), None, None) for m in paper.METHODS}
    )
    with pytest.raises(ValueError, match=r"pass `quick=True` for a `jaxsens reproduce --quick` run's file"):
        paper.load_solutions(tmp_path / "s.eqx")
    assert paper.load_solutions(tmp_path / "s.eqx", quick=True)["standard"][0].trajectory.xs.shape == (N, 8)


def test_cli_cache_keeps_small_compilations(tmp_path):
    """The CLI's persistent cache keeps every compilation, also one that takes milliseconds
    (JAX's default keeps only those of a second or more): a warm reproduction's dozens of small
    programs load instead of compiling again. In a subprocess, as the cache is process-wide."""
    code = (
        "import sys, jax; from jaxsens._cli import enable_persistent_cache; "
        "enable_persistent_cache(sys.argv[1]); jax.jit(lambda x: 2 * x + 1)(1.0)"
    )
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    subprocess.run([sys.executable, "-c", code, str(tmp_path)], check=True, env=env)
    assert any(path.is_file() for path in tmp_path.rglob("*"))
