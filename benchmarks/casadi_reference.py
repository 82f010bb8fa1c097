"""An independent CasADi + IPOPT reference ("peer") for jaxsens's optimal-control problems.

Discretization (the same as the library's, so that the discrete costs of the same controls
agree to rounding, `tests/test_casadi.py`):

- grid t_0 < ... < t_N (the given `ts`); zero-order-hold controls, u(t) = u_k on [t_k, t_{k+1});
- on interval k, `substeps` classical RK4 steps of size h = (t_{k+1} - t_k) / substeps integrate
  the augmented ODE  z = (x, c),  x' = f(x, u_k),  c' = l(t, x, u_k),  from (x_k, 0); with stage
  times t, t + h/2, t + h (the last substep's t + h taken as the float just below t_{k+1}, so
  that a time dependence jumping at grid points, the vehicle's corners, is the interval's own),

      k1 = F(t, z),            k2 = F(t + h/2, z + h/2 k1),
      k3 = F(t + h/2, z + h/2 k2), k4 = F(t + h, z + h k3),
      z <- z + h/6 (k1 + 2 k2 + 2 k3 + k4);

  this gives the interval map (x_k, u_k) -> (Phi_k(x_k, u_k), c_k(x_k, u_k));
- discrete cost  J = sum_k c_k + m(x_N);
- multiple shooting NLP: min J over x_0..x_N, u_0..u_{N-1} subject to x_0 = x0 (bounds) and
  x_{k+1} = Phi_k(x_k, u_k), k = 0..N-1; the interval map is one SX Function, `map`ped over the
  N intervals; IPOPT with the exact Hessian of the Lagrangian unless told otherwise.

The variable-inertia vehicle (VIV) of `docs/vehicle.md` is written here by hand (`viv_dynamics`, the
Euler-Lagrange equations solved in closed form) so that it cross-checks the library's
autodiff-derived model; `solve_viv` poses the vehicle model's standard and sensitivity problems.

Run `python benchmarks/casadi_reference.py [--sensitivity]` to solve the VIV problem on the
default grid from zero controls, or add `--from-solutions out/solutions.eqx` to start IPOPT
from the controls of the optimum that `jaxsens reproduce --out out` found for that problem, or
`--random-guess SEED` to start from white-noise controls; it prints the optimum's cost and
where the movable mass sits at the two hairpins (the manoeuvre, `paper.MANOEUVRES`).
"""

import argparse
import time

import casadi as ca
import numpy as np
import viv_equations

VIV_PARAMS = dict(
    mu=0.7,
    m_b=2.0 * np.sqrt(10.0),
    J_b=0.04 * np.sqrt(10.0),
    m_m=np.sqrt(10.0),
    a=0.15,
    b=0.10,
    g=9.81,
    c_lat=1.0,
    c_lon=0.1,
)
VIV_Q = np.diag([15.0, 15.0, 100.0, 45.0, 0.5, 0.5, 0.1, 1.0])
VIV_R = np.diag([1.0 / 4000.0, 900.0 / np.pi, 1.0])
VIV_P = np.diag([2.5, 2.5, 50.0, 25.0, 2.5, 2.5, 0.25, 2.0])
VIV_X0 = np.array([0.0, 0.0, 0.0, 0.0, 0.7, 0.0, 0.0, 0.0])

_SPEED = 0.7
# Desired path segments: (start time, start point, unit direction, heading theta_d). The corners
# are at arc lengths 2, 2.5, 4.5, 5 m, i.e. t = 20/7, 25/7, 45/7, 50/7 s; at a corner time
# exactly the desired state is that of the segment that starts there (t >= corner).
_SEGMENTS = (
    (0.0, (0.0, 0.0), (1.0, 0.0), 0.0),
    (20.0 / 7.0, (2.0, 0.0), (0.0, 1.0), np.pi / 2),
    (25.0 / 7.0, (2.0, 0.5), (-1.0, 0.0), np.pi),
    (45.0 / 7.0, (0.0, 0.5), (0.0, 1.0), np.pi / 2),
    (50.0 / 7.0, (0.0, 1.0), (1.0, 0.0), 0.0),
)


# Mid-hairpin times (s): halfway along the 0.5 m segments.
HAIRPIN_TIMES = ((20 / 7 + 25 / 7) / 2, (45 / 7 + 50 / 7) / 2)


def viv_grid(n_intervals=700):
    """the vehicle model's grid on [0, 10] s, uniform; with a multiple of 14 intervals laid out segment by
    segment, so that each corner is a grid point to the float."""
    if n_intervals % 14:
        return np.linspace(0.0, 10.0, n_intervals + 1)
    breaks = [0.0] + [seg[0] for seg in _SEGMENTS[1:]] + [10.0]
    per = n_intervals // 14
    pieces = [np.linspace(a, b, k * per, endpoint=False) for a, b, k in zip(breaks[:-1], breaks[1:], (4, 1, 4, 1, 4))]
    return np.concatenate([*pieces, [10.0]])


def _rk4_interval(f, l, n, m, substeps):
    """The SX Function (x_k, u_k, t_k, dt_k, t_end_k) -> (Phi_k, c_k) of `substeps` RK4 steps;
    t_end_k is the last stage's time (the float just below t_{k+1}, `_interval_times`)."""
    x = ca.SX.sym("x", n)
    u = ca.SX.sym("u", m)
    t0 = ca.SX.sym("t0")
    dt = ca.SX.sym("dt")
    t_end = ca.SX.sym("t_end")
    h = dt / substeps

    def rhs(t, z):
        return ca.vertcat(f(z[:n], u), l(t, z[:n], u))

    z = ca.vertcat(x, 0)
    for j in range(substeps):
        t = t0 + j * h
        k1 = rhs(t, z)
        k2 = rhs(t + h / 2, z + h / 2 * k1)
        k3 = rhs(t + h / 2, z + h / 2 * k2)
        k4 = rhs(t_end if j == substeps - 1 else t + h, z + h * k3)
        z = z + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("interval", [x, u, t0, dt, t_end], [z[:n], z[n]])


def _interval_times(ts):
    """The rows (t_k, dt_k, t_end_k), k = 0..N-1, that `_rk4_interval`'s map takes."""
    return ts[:-1][None, :], np.diff(ts)[None, :], np.nextafter(ts[1:], ts[:-1])[None, :]


def solve_ms(
    f,
    l,
    m,
    x0,
    ts,
    u_guess,
    x_guess=None,
    substeps=1,
    ipopt_options=None,
    repeats=1,
    x_bounds=None,
    u_bounds=None,
    expand=True,
):
    """Solve min sum_k c_k + m(x_N) by multiple shooting with IPOPT (see the module docstring).

    `f(x, u)`, `l(t, x, u)`, `m(x)` take CasADi symbols; `x0` (n,), `ts` (N+1,), `u_guess`
    (N, m), `x_guess` (N+1, n) defaults to the RK4 rollout of `u_guess` from `x0`; the same
    solve runs `repeats` times (for timing). `x_bounds` and `u_bounds`, pairs (lower, upper) of
    (n,) and (m,) arrays (+-inf where unbounded), bound the states at the grid points after x0
    and the controls of every interval. `expand`: CasADi expands the NLP's functions to scalar
    expressions (SX) before IPOPT starts, which makes each evaluation cheaper (the Van der Pol
    solve of `small_ipopt.py` 2.3x faster) for a longer build.
    Returns a dict: ts, xs (N+1, n), us (N, m), cost (the discrete cost at the solution),
    defect (max |x_{k+1} - Phi_k|), status, iterations, solve_times (one per repeat), solve_s
    (their median), build_s, hessian.
    """
    start = time.perf_counter()
    ts = np.asarray(ts, dtype=float)
    x0 = np.asarray(x0, dtype=float)
    u_guess = np.asarray(u_guess, dtype=float)
    N, (n, nu) = len(ts) - 1, (len(x0), u_guess.shape[1])
    interval = _rk4_interval(f, l, n, nu, substeps)
    times = _interval_times(ts)
    if x_guess is None:
        x_path = interval.mapaccum(N)(x0, u_guess.T, *times)[0]
        x_guess = np.vstack([x0, np.array(x_path).T])

    X = ca.MX.sym("X", n, N + 1)
    U = ca.MX.sym("U", nu, N)
    X_next, c = interval.map(N)(X[:, :N], U, *times)
    cost = ca.sum2(c) + m(X[:, N])
    defects = ca.vec(X_next - X[:, 1:])
    w = ca.veccat(X, U)
    options = {"tol": 1e-10, "max_iter": 1000, "print_level": 0}
    options.update(ipopt_options or {})
    solver = ca.nlpsol(
        "ms",
        "ipopt",
        {"x": w, "f": cost, "g": defects},
        {"ipopt": options, "print_time": False, "expand": expand},
    )
    lbw = np.full(w.shape[0], -np.inf)
    ubw = np.full(w.shape[0], np.inf)
    lbw[:n] = ubw[:n] = x0
    if x_bounds is not None:
        lbw[n : n * (N + 1)] = np.tile(np.asarray(x_bounds[0], float), N)
        ubw[n : n * (N + 1)] = np.tile(np.asarray(x_bounds[1], float), N)
    if u_bounds is not None:
        lbw[n * (N + 1) :] = np.tile(np.asarray(u_bounds[0], float), N)
        ubw[n * (N + 1) :] = np.tile(np.asarray(u_bounds[1], float), N)
    w_guess = np.concatenate([np.asarray(x_guess, float).ravel(), u_guess.ravel()])
    build_s = time.perf_counter() - start

    solve_times = []
    for _ in range(repeats):
        start = time.perf_counter()
        sol = solver(x0=w_guess, lbx=lbw, ubx=ubw, lbg=0.0, ubg=0.0)
        solve_times.append(time.perf_counter() - start)
    stats = solver.stats()
    w_opt = np.array(sol["x"]).ravel()
    return dict(
        ts=ts,
        xs=w_opt[: n * (N + 1)].reshape(N + 1, n),
        us=w_opt[n * (N + 1) :].reshape(N, nu),
        cost=float(sol["f"]),
        defect=float(np.max(np.abs(np.array(sol["g"])))),
        status=stats["return_status"],
        iterations=int(stats["iter_count"]),
        solve_times=solve_times,
        solve_s=float(np.median(solve_times)),
        build_s=build_s,
        hessian=options.get("hessian_approximation", "exact"),
    )


def viv_dynamics(x, u, params):
    """The VIV's X' = [x', y', theta', Mc', x'', y'', theta'', nu] in CasADi symbols
    (`viv_equations.rhs`, the hand-derived closed form)."""
    return ca.vertcat(*viv_equations.rhs([x[i] for i in range(8)], [u[i] for i in range(3)], params, ca.sin, ca.cos))


def _desired(t, where):
    """the vehicle model's desired state built with `where(cond, a, b)` (numpy or CasADi)."""
    out = None
    for t_s, (x_s, y_s), (dx, dy), heading in _SEGMENTS:
        seg = [
            x_s + _SPEED * dx * (t - t_s),
            y_s + _SPEED * dy * (t - t_s),
            heading,
            0.0,
            _SPEED * dx,
            _SPEED * dy,
            0.0,
            0.0,
        ]
        out = seg if out is None else [where(t >= t_s, a, b) for a, b in zip(seg, out)]
    return out


def viv_desired_state(t):
    """The desired state Xd(t) (8,) of `docs/vehicle.md` at a float time t."""
    return np.array(_desired(float(t), lambda cond, a, b: a if cond else b), dtype=float)


def viv_desired_state_casadi(t):
    """The desired state Xd(t) as an (8, 1) CasADi expression of a symbolic time t."""
    return ca.vertcat(*_desired(t, ca.if_else))


def viv_problem(ts, sensitivity=False, params=None):
    """the vehicle model's VIV problem on the grid `ts`, standard or (sensitivity=True) sensitivity-
    augmented, as `solve_ms`'s `(f, l, m, x0)`.

    Standard: l = 1/2 (X - Xd)' Q (X - Xd) + 1/2 U' R U, m = 1/2 (X(T) - Xd(T))' P (X(T) - Xd(T)).
    Sensitivity: state [X, S], S = dX/dmu, S' = f_x S + f_mu, S(0) = 0; l adds 1/2 S' S, m is
    unchanged (zero terminal weight on S).
    """
    params = dict(VIV_PARAMS, **(params or {}))
    xd_T = viv_desired_state(ts[-1])

    def m(x):
        d = x[:8] - xd_T
        return 0.5 * ca.bilin(VIV_P, d, d)

    if sensitivity:
        # fbar(X, S, U) = [f; f_x S + f_mu] at the nominal mu, f_x S as a Jacobian-vector product.
        X, S, U, mu = ca.SX.sym("X", 8), ca.SX.sym("S", 8), ca.SX.sym("U", 3), ca.SX.sym("mu")
        f_of_mu = viv_dynamics(X, U, dict(params, mu=mu))
        S_dot = ca.jtimes(f_of_mu, X, S) + ca.jacobian(f_of_mu, mu)
        fbar = ca.Function("fbar", [X, S, U, mu], [ca.vertcat(f_of_mu, S_dot)])
        x0 = np.concatenate([VIV_X0, np.zeros(8)])
    else:
        x0 = VIV_X0

    def f(x, u):
        if sensitivity:
            return fbar(x[:8], x[8:], u, params["mu"])
        return viv_dynamics(x, u, params)

    def l(t, x, u):
        d = x[:8] - viv_desired_state_casadi(t)
        run = 0.5 * ca.bilin(VIV_Q, d, d) + 0.5 * ca.bilin(VIV_R, u, u)
        return run + 0.5 * ca.sumsqr(x[8:]) if sensitivity else run

    return f, l, m, x0


def solve_viv(ts=None, sensitivity=False, u_guess=None, substeps=1, ipopt_options=None, params=None, repeats=1):
    """`viv_problem` on `ts` (default `viv_grid()`) solved by `solve_ms` from `u_guess` (default
    zero controls); returns `solve_ms`'s dict (`repeats` solves)."""
    ts = viv_grid() if ts is None else np.asarray(ts, dtype=float)
    u_guess = np.zeros((len(ts) - 1, 3)) if u_guess is None else u_guess
    f, l, m, x0 = viv_problem(ts, sensitivity, params)
    return solve_ms(f, l, m, x0, ts, u_guess, substeps=substeps, ipopt_options=ipopt_options, repeats=repeats)


def discrete_cost(f, l, m, x0, ts, us, substeps=1):
    """The discrete cost sum_k c_k + m(x_N) of the controls `us` (N, m), rolled out from `x0`."""
    ts = np.asarray(ts, dtype=float)
    interval = _rk4_interval(f, l, len(x0), us.shape[1], substeps)
    xs, cs = interval.mapaccum(len(ts) - 1)(x0, np.asarray(us, float).T, *_interval_times(ts))
    return float(np.sum(np.array(cs))) + float(m(ca.DM(np.array(xs)[:, -1])))


def jaxsens_controls(path, method):
    """The controls u_0..u_{N-1} of jaxsens's `method` optimum in a full run's `solutions.eqx`."""
    import jax

    jax.config.update("jax_enable_x64", True)
    from jaxsens.experiments import paper

    sol = paper.load_solutions(path)[method][0]
    return np.asarray(sol.trajectory.us)[:-1]


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sensitivity", action="store_true", help="the augmented problem")
    parser.add_argument("--limited-memory", action="store_true", help="L-BFGS Hessian")
    parser.add_argument(
        "--from-solutions",
        metavar="FILE",
        help="start from the controls of jaxsens's optimum in FILE (solutions.eqx of a full reproduce)",
    )
    parser.add_argument(
        "--random-guess",
        metavar="SEED",
        type=int,
        help="start from white-noise controls of scale (5 N, 0.1 rad, 0.5 m/s^2), as "
        "`random_starts.py`'s, drawn with numpy's generator of this seed",
    )
    args = parser.parse_args()
    options = {"print_level": 5}
    if args.limited_memory:
        options["hessian_approximation"] = "limited-memory"
    u_guess = None
    if args.from_solutions:
        u_guess = jaxsens_controls(args.from_solutions, "sensitivity" if args.sensitivity else "standard")
        print(
            f"start: jaxsens's {'sensitivity' if args.sensitivity else 'standard'} optimum from {args.from_solutions}"
        )
    elif args.random_guess is not None:
        u_guess = np.random.default_rng(args.random_guess).normal(size=(len(viv_grid()) - 1, 3)) * [5.0, 0.1, 0.5]
    result = solve_viv(sensitivity=args.sensitivity, u_guess=u_guess, ipopt_options=options)
    for key in ("cost", "defect", "status", "iterations", "build_s", "solve_s", "hessian"):
        print(f"{key}: {result[key]}")
    hairpins = [np.argmin(np.abs(result["ts"] - t)) for t in HAIRPIN_TIMES]
    print(f"mass at the hairpins: {np.round(result['xs'][hairpins, 3], 2).tolist()} m")
