"""The optimization benchmark's peer: CasADi + IPOPT (`casadi_reference.solve_viv`), as a worker.

Multiple shooting on the same grid and discretization as jaxsens (zero-order-hold controls, one
RK4 step per interval, the same cost quadrature), IPOPT with the exact Hessian, tol 1e-10.
`compile_s` is CasADi's build of the NLP and the solver (`build_s`), `run_s` the median of
IPOPT's `repeats` solves from the same start.
No JAX here, so the process's peak memory is CasADi's and IPOPT's own.
"""

import casadi_reference
import numpy as np


def ipopt_solve(n_intervals, sensitivity, repeats, guess_file=None, save_file=None):
    """Worker: `repeats` IPOPT solves from zero controls or from `guess_file`'s controls `us`."""
    ts = casadi_reference.viv_grid(n_intervals)
    guess = None if guess_file is None else np.load(guess_file)["us"][:n_intervals]
    res = casadi_reference.solve_viv(ts, sensitivity=sensitivity, u_guess=guess, repeats=repeats)
    if save_file is not None:
        np.savez(save_file, us=res["us"])
    return {
        "compile_s": res["build_s"],
        "run_times": res["solve_times"],
        "cost": res["cost"],
        "iterations": res["iterations"],
        "status": res["status"],
    }
