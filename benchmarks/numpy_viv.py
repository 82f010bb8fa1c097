"""The friction sweep's peers: the vehicle and its sample-and-hold closed loop in plain numpy/scipy.

No JAX here, so that a subprocess running one of these implementations measures numpy's own
memory. The vehicle is the vehicle model's, written by hand in closed form: the Euler-Lagrange equations
M(q) q'' = Q - h solved by eliminating x'', y'' (`viv_equations.rhs`, shared with the CasADi
reference), with every component taken along the last axis, so one function serves a single
state (8,) and a batch (B, 8).

Every implementation simulates the same law as `jaxsens.rollout`: on interval k the control

    u_k = u*_k + K_k (x*_k - x_k)

is held while the vehicle is integrated from t_k to t_{k+1}:
- `batched`: classical RK4, `substeps` steps per interval, all rollouts at once ((B, 8) arrays);
- `looped`: the same RK4, one rollout after another ((8,) arrays);
- `scipy_ivp`: `scipy.integrate.solve_ivp` (adaptive RK45) restarted on every interval;
- `reference`: the same with DOP853 at rtol = atol = 1e-11, the accuracy reference.

The worker functions (`batched`, `looped`, `scipy_ivp`) load the nominal trajectory, gains and
frictions from `.npz` files and return `worker.py`'s dict: run times, extrapolation, error.
"""

import common
import numpy as np
import viv_equations
from scipy.integrate import solve_ivp

PARAMS = dict(
    m_b=2.0 * np.sqrt(10.0), J_b=0.04 * np.sqrt(10.0), m_m=np.sqrt(10.0), a=0.15, b=0.10, g=9.81, c_lat=1.0, c_lon=0.1
)
SCIPY_TOL = dict(method="RK45", rtol=1e-8, atol=1e-8)
REFERENCE_TOL = dict(method="DOP853", rtol=1e-11, atol=1e-11)


def dynamics(x, u, mu, p=PARAMS):
    """X' of the vehicle for states x (..., 8), controls u (..., 3), frictions mu (...)."""
    parts = viv_equations.rhs(
        [x[..., i] for i in range(8)], [u[..., i] for i in range(3)], {**p, "mu": mu}, np.sin, np.cos
    )
    return np.stack(np.broadcast_arrays(*parts), axis=-1)


def rk4_closed_loop(nominal, mu, substeps=1):
    """States (..., N, 8) of the tracking law, `substeps` RK4 steps per interval; mu () or (B,)."""
    ts, xs_star, us_star, K = nominal["ts"], nominal["xs"], nominal["us"], nominal["K"]
    x = np.broadcast_to(xs_star[0], np.shape(mu) + (8,)).copy()
    out = np.empty(np.shape(mu) + xs_star.shape)
    out[..., 0, :] = x
    for k in range(len(ts) - 1):
        u = us_star[k] + (xs_star[k] - x) @ K[k].T
        h = (ts[k + 1] - ts[k]) / substeps
        for _ in range(substeps):
            k1 = dynamics(x, u, mu)
            k2 = dynamics(x + h / 2 * k1, u, mu)
            k3 = dynamics(x + h / 2 * k2, u, mu)
            k4 = dynamics(x + h * k3, u, mu)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out[..., k + 1, :] = x
    return out


def ivp_closed_loop(nominal, mu, tolerances):
    """States (N, 8) of the tracking law for one friction, `solve_ivp` restarted per interval."""
    ts, xs_star, us_star, K = nominal["ts"], nominal["xs"], nominal["us"], nominal["K"]
    out = np.empty(xs_star.shape)
    out[0] = x = xs_star[0]
    for k in range(len(ts) - 1):
        u = us_star[k] + K[k] @ (xs_star[k] - x)
        sol = solve_ivp(lambda t, y: dynamics(y, u, mu), (ts[k], ts[k + 1]), x, **tolerances)
        out[k + 1] = x = sol.y[:, -1]
    return out


def reference(nominal, mus):
    """The accuracy reference (n_ref, N, 8): DOP853 at rtol = atol = 1e-11, per interval."""
    return np.stack([ivp_closed_loop(nominal, mu, REFERENCE_TOL) for mu in mus])


def _load(nominal_file, reference_file):
    return dict(np.load(nominal_file)), dict(np.load(reference_file))


def batched(nominal_file, reference_file, substeps, repeats):
    """Worker: all rollouts in one (B, 8) RK4 loop."""
    nominal, ref = _load(nominal_file, reference_file)
    times, xs = common.timed(lambda: rk4_closed_loop(nominal, ref["mus"], substeps), repeats)
    return {"compile_s": 0.0, "run_times": times, "max_state_error": common.max_error(xs[ref["index"]], ref["xs"])}


def _per_rollout(simulate, ref, repeats):
    """Time the reference rollouts one by one and extrapolate to the whole batch."""
    subset = ref["mus"][ref["index"]]
    times, xs = common.timed(lambda: np.stack([simulate(mu) for mu in subset]), repeats)
    scale = len(ref["mus"]) / len(subset)
    return {
        "compile_s": 0.0,
        "run_times": [t * scale for t in times],
        "extrapolated_from": len(subset),
        "max_state_error": common.max_error(xs, ref["xs"]),
    }


def looped(nominal_file, reference_file, substeps, repeats):
    """Worker: the RK4 loop once per rollout (a subset, extrapolated)."""
    nominal, ref = _load(nominal_file, reference_file)
    return _per_rollout(lambda mu: rk4_closed_loop(nominal, mu, substeps), ref, repeats)


def scipy_ivp(nominal_file, reference_file, repeats):
    """Worker: `solve_ivp` (RK45, rtol = atol = 1e-8) per interval, per rollout (a subset)."""
    nominal, ref = _load(nominal_file, reference_file)
    return _per_rollout(lambda mu: ivp_closed_loop(nominal, mu, SCIPY_TOL), ref, repeats)
