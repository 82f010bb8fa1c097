"""The VIV's equations of motion in closed form, hand-derived from `docs/vehicle.md`, for any array library.

`rhs` does arithmetic only, with the library's `sin` and `cos` passed in, so that the CasADi
reference (`casadi_reference.viv_dynamics`, symbols) and the numpy peers of the sweep
(`numpy_viv.dynamics`, batched arrays) share one derivation. It imports nothing, so the
benchmark workers that use it measure only their own library's memory.

With s = Mc, M = m_b + m_m, c = cos(theta), sn = sin(theta), the vehicle model's Lagrangian gives
M(q) q'' = Q - h, q = (x, y, theta):

    M x'' - m_m s sn theta''  = Q_x - m_m (nu c  - 2 s' theta' sn - s theta'^2 c)
    M y'' + m_m s c  theta''  = Q_y - m_m (nu sn + 2 s' theta' c  - s theta'^2 sn)
    -m_m s sn x'' + m_m s c y'' + (J_b + m_m s^2) theta'' = Q_theta - 2 m_m s s' theta'

Eliminating x'', y'' from the first two rows (r = Q - h):
theta'' = (r_theta + m_m s (sn r_x - c r_y) / M) / (J_b + m_m m_b s^2 / M),
x'' = (r_x + m_m s sn theta'') / M, y'' = (r_y - m_m s c theta'') / M.
"""


def rhs(x, u, p, sin, cos):
    """X' = [x', y', theta', Mc', x'', y'', theta'', nu] as a list of 8 components.

    `x` (8 components), `u` (3 components) and `p` (a dict with mu, m_b, J_b, m_m, a, b, g,
    c_lat, c_lon) may be numbers, arrays of one shape, or CasADi symbols.
    """
    theta, s, vx, vy, omega, ds = x[2:8]
    F, psi, nu = u
    c, sn = cos(theta), sin(theta)
    e = (cos(theta + psi), sin(theta + psi))
    n = (-sin(theta + psi), cos(theta + psi))
    M = p["m_b"] + p["m_m"]
    x_cm = p["m_m"] * s / M
    # Thrust along e, no torque; then viscous friction at the four contact points.
    Qx, Qy, Qth = F * e[0], F * e[1], 0
    for side in (1.0, -1.0):
        N_i = M * p["g"] / 4 * (1 + side * x_cm / p["a"])
        for b_i in (p["b"], -p["b"]):
            a_i = side * p["a"]
            rx, ry = a_i * c - b_i * sn, a_i * sn + b_i * c
            vix, viy = vx - omega * ry, vy + omega * rx
            v_n = vix * n[0] + viy * n[1]
            v_e = vix * e[0] + viy * e[1]
            Fx = -p["mu"] * N_i * (p["c_lat"] * v_n * n[0] + p["c_lon"] * v_e * e[0])
            Fy = -p["mu"] * N_i * (p["c_lat"] * v_n * n[1] + p["c_lon"] * v_e * e[1])
            Qx, Qy, Qth = Qx + Fx, Qy + Fy, Qth + rx * Fy - ry * Fx
    mm = p["m_m"]
    r_x = Qx - mm * (nu * c - 2 * ds * omega * sn - s * omega**2 * c)
    r_y = Qy - mm * (nu * sn + 2 * ds * omega * c - s * omega**2 * sn)
    r_th = Qth - 2 * mm * s * ds * omega
    ddth = (r_th + mm * s * (sn * r_x - c * r_y) / M) / (p["J_b"] + mm * p["m_b"] * s**2 / M)
    ddx = (r_x + mm * s * sn * ddth) / M
    ddy = (r_y - mm * s * c * ddth) / M
    return [vx, vy, omega, ds, ddx, ddy, ddth, nu]
