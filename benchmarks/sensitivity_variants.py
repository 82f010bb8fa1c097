"""How the reproduction's sensitivity optimum depends on the solver that reaches it.

    python benchmarks/sensitivity_variants.py [--quick]

Runs `jaxsens reproduce`'s solves and sweeps (`paper.solve`, `paper.evaluate`, `paper.claims`)
with the sensitivity problem's four warm starts solved three ways: BFGS blocks with the
extrapolating line search (the reproduction's choice, `paper.SENSITIVITY_DESCENT` and
`paper.SENSITIVITY_SEARCH`), BFGS blocks with backtracking only, and exact Newton steps with
backtracking only. It prints each way's four minima and the claims that sit near a stability
boundary (the high-gain sweeps), so that the statements of `docs/vehicle.md` about the
neighbouring minima can be rerun. Run on its own, not by `run_all.py`: it measures the
problem, not the speed.
"""

import argparse

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

from jaxsens import BFGS, Armijo, Newton  # noqa: E402
from jaxsens.experiments import paper  # noqa: E402

VARIANTS = {
    "BFGS, extrapolating search (reproduce)": (paper.SENSITIVITY_DESCENT, paper.SENSITIVITY_SEARCH),
    "BFGS, backtracking only": (BFGS(), Armijo()),
    "exact Newton, backtracking only": (Newton(), Armijo()),
}


def main(quick):
    for name, (descent, search) in VARIANTS.items():
        solutions = paper.solve(quick, progress=lambda *_: None, descent=descent, search=search)
        checked = paper.claims(paper.evaluate(solutions, quick, progress=lambda *_: None))
        warm = solutions["multistart"]["sensitivity"]
        sol = solutions["sensitivity"][0]
        print(f"{name}:")
        print(f"  minima from {warm['from']}: {np.round(warm['costs'], 6).tolist()}")
        print(f"  best {float(sol.cost):.9f} from {warm['best']} ({int(sol.stats.iterations)} iterations)")
        for key in ("shared/high", "own/high"):
            c = checked[key]
            print(
                f"  {key}: sensitivity lower at {c['sensitivity_lower_at']} of the {c['both_bounded']} "
                f"frictions where both stay bounded, diverged {c['diverged_standard']} (standard) / "
                f"{c['diverged_sensitivity']} (sensitivity) of {c['of']}"
            )


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="the reproduction's --quick grid")
    main(parser.parse_args().quick)
