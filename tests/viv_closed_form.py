"""Hand-derived equations of motion of the variable-inertia vehicle (VIV) of `docs/vehicle.md`.

Pure numpy, derived by hand, to cross-check the library's autodiff-derived model.

Generalized coordinates q = (x, y, theta) are dynamic; s = Mc is kinematic with s'' = nu.
With c = cos(theta), sn = sin(theta) and M = m_b + m_m, expanding the square in the vehicle model's
Lagrangian (the cross term 2 (s' c)(-s theta' sn) + 2 (s' sn)(s theta' c) vanishes):

    L = 1/2 M (x'^2 + y'^2) + 1/2 (J_b + m_m s^2) theta'^2 + 1/2 m_m s'^2
      + m_m x' (s' c - s theta' sn) + m_m y' (s' sn + s theta' c)

Momenta and the Euler-Lagrange equations d/dt dL/dq' - dL/dq = Q:

    dL/dx'     = M x' + m_m (s' c - s theta' sn),          dL/dx = 0
    dL/dy'     = M y' + m_m (s' sn + s theta' c),          dL/dy = 0
    dL/dtheta' = (J_b + m_m s^2) theta' + m_m s (y' c - x' sn)
    dL/dtheta  = -m_m x' (s' sn + s theta' c) + m_m y' (s' c - s theta' sn)

    EL_x:      M x'' - m_m s sn theta''  = Q_x - m_m (nu c  - 2 s' theta' sn - s theta'^2 c)
    EL_y:      M y'' + m_m s c  theta''  = Q_y - m_m (nu sn + 2 s' theta' c  - s theta'^2 sn)
    EL_theta:  -m_m s sn x'' + m_m s c y'' + (J_b + m_m s^2) theta'' = Q_theta - 2 m_m s s' theta'

(in EL_theta the x' s', x' theta', y' s', y' theta' terms of d/dt dL/dtheta' cancel exactly
against dL/dtheta). So M(q) q'' = Q - h with the symmetric mass matrix

    M(q) = [[M, 0, -m_m s sn], [0, M, m_m s c], [-m_m s sn, m_m s c, J_b + m_m s^2]]

which is solved numerically here (np.linalg.solve).

Generalized forces (`docs/vehicle.md`): thrust F along e = (cos(theta+Psi), sin(theta+Psi)), no torque;
normal loads N_f, N_r = (M g / 4)(1 +- x_cm / a) with x_cm = m_m s / M; at each contact point
r_i = R(theta) (a_i, b_i), (a_i, b_i) in {(+a,+b), (+a,-b), (-a,+b), (-a,-b)}, the velocity is
v_i = (x' - theta' r_iy, y' + theta' r_ix) and the friction
F_i = -mu N_i (c_lat (v_i.n) n + c_lon (v_i.e) e), n = (-sin(theta+Psi), cos(theta+Psi)),
adds F_i to (Q_x, Q_y) and r_ix F_iy - r_iy F_ix to Q_theta (= F_i . dp_i/dtheta).
"""

import numpy as np

DEFAULTS = dict(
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


def mass_matrix(theta, s, params):
    """The 3x3 mass matrix of (x, y, theta) given heading theta and mass position s = Mc."""
    p = params
    M = p["m_b"] + p["m_m"]
    ms_sn = p["m_m"] * s * np.sin(theta)
    ms_c = p["m_m"] * s * np.cos(theta)
    return np.array(
        [
            [M, 0.0, -ms_sn],
            [0.0, M, ms_c],
            [-ms_sn, ms_c, p["J_b"] + p["m_m"] * s**2],
        ]
    )


def generalized_force(x, u, params):
    """Q = (Q_x, Q_y, Q_theta) from thrust and the four tyres' viscous friction."""
    p = params
    _, _, theta, s, vx, vy, omega, _ = x
    F, psi, _ = u
    c, sn = np.cos(theta), np.sin(theta)
    e = np.array([np.cos(theta + psi), np.sin(theta + psi)])  # rolling direction
    n = np.array([-np.sin(theta + psi), np.cos(theta + psi)])  # lateral direction
    M = p["m_b"] + p["m_m"]
    x_cm = p["m_m"] * s / M
    Q = np.zeros(3)
    Q[:2] = F * e  # thrust: Q_x += F cos(theta+Psi), Q_y += F sin(theta+Psi), no torque
    for a_i in (p["a"], -p["a"]):
        N_i = M * p["g"] / 4.0 * (1.0 + np.sign(a_i) * x_cm / p["a"])  # N_f or N_r
        for b_i in (p["b"], -p["b"]):
            r = np.array([a_i * c - b_i * sn, a_i * sn + b_i * c])  # R(theta) (a_i, b_i)
            v = np.array([vx - omega * r[1], vy + omega * r[0]])  # v_i = v + omega x r_i
            F_i = -p["mu"] * N_i * (p["c_lat"] * (v @ n) * n + p["c_lon"] * (v @ e) * e)
            Q[:2] += F_i
            Q[2] += r[0] * F_i[1] - r[1] * F_i[0]  # (r_i x F_i)_z
    return Q


def accelerations(x, u, params):
    """(x'', y'', theta'') solving M(q) q'' = Q - h(q, q', s', nu)."""
    p = params
    _, _, theta, s, _, _, omega, ds = x
    nu = u[2]
    c, sn = np.cos(theta), np.sin(theta)
    mm = p["m_m"]
    # h: the terms of d/dt dL/dq' - dL/dq that contain no q'' (Coriolis, centripetal, nu).
    h = np.array(
        [
            mm * (nu * c - 2.0 * ds * omega * sn - s * omega**2 * c),
            mm * (nu * sn + 2.0 * ds * omega * c - s * omega**2 * sn),
            2.0 * mm * s * ds * omega,
        ]
    )
    return np.linalg.solve(mass_matrix(theta, s, p), generalized_force(x, u, p) - h)


def dynamics(x, u, params):
    """X' = [x', y', theta', Mc', x'', y'', theta'', nu] of X = [x, y, theta, Mc, x', y', ...]."""
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    return np.concatenate([x[4:8], accelerations(x, u, params), u[2:3]])
