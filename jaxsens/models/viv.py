"""The variable-inertia vehicle (VIV) of the paper, as `docs/vehicle.md` describes it.

A four-wheeled vehicle with parallel steering and a mass that slides along its body axis.
Configuration q = (x, y, theta, Mc), state X = [q, q'] (8), controls U = [F, Psi, nu] (thrust,
steering angle, the mass's acceleration Mc'' = nu), parameter mu (friction). The Lagrangian
(flat ground, no potential)

    L = 1/2 m_b (x'^2 + y'^2) + 1/2 J_b theta'^2
      + 1/2 m_m [(x' + Mc' cos th - Mc th' sin th)^2 + (y' + Mc' sin th + Mc th' cos th)^2]

with thrust F along the wheels, e = (cos(th + Psi), sin(th + Psi)), and viscous tyre friction
F_i = -mu N_i (c_lat (v_i.n) n + c_lon (v_i.e) e) at the four contacts r_i = (+-a, +-b), whose
quasi-static normal loads N_f,r = (m g / 4)(1 +- x_cm / a), x_cm = m_m Mc / (m_b + m_m), shift
with the mass: moving the mass is how the VIV yaws. `lagrangian_dynamics` derives the equations.
"""

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from .._cost import QuadraticCost
from .._lagrangian import lagrangian_dynamics
from .._problem import Problem
from .._scalarize import scalarize
from .._sensitivity import with_sensitivity


class Params(eqx.Module):
    """The VIV's physical parameters (the names and defaults of `docs/vehicle.md`); every field is a leaf,
    an array of JAX's default float dtype whatever number it is given (a Python float, a numpy
    or a JAX scalar), so that compiled functions of the parameters serve them all."""

    mu: jnp.ndarray
    m_b: jnp.ndarray
    J_b: jnp.ndarray
    m_m: jnp.ndarray
    a: jnp.ndarray
    b: jnp.ndarray
    g: jnp.ndarray
    c_lat: jnp.ndarray
    c_lon: jnp.ndarray

    def __init__(
        self,
        mu=0.7,
        m_b=2 * np.sqrt(10),
        J_b=0.04 * np.sqrt(10),
        m_m=np.sqrt(10),
        a=0.15,
        b=0.10,
        g=9.81,
        c_lat=1.0,
        c_lon=0.1,
    ):
        real = lambda v: jnp.asarray(v, jnp.result_type(float))
        self.mu, self.m_b, self.J_b, self.m_m = map(real, (mu, m_b, J_b, m_m))
        self.a, self.b, self.g = map(real, (a, b, g))
        self.c_lat, self.c_lon = map(real, (c_lat, c_lon))


def lagrangian(q, qdot, p: Params):
    _, _, th, Mc = q
    xd, yd, thd, Mcd = qdot
    vx = xd + Mcd * jnp.cos(th) - Mc * thd * jnp.sin(th)
    vy = yd + Mcd * jnp.sin(th) + Mc * thd * jnp.cos(th)
    return 0.5 * (p.m_b * (xd**2 + yd**2) + p.J_b * thd**2 + p.m_m * (vx**2 + vy**2))


def generalized_force(t, q, qdot, u, p: Params):
    """Thrust and tyre friction as generalized forces on (x, y, theta)."""
    _, _, th, Mc = q
    xd, yd, thd, _ = qdot
    F, psi, _ = u
    e = jnp.array([jnp.cos(th + psi), jnp.sin(th + psi)])
    n = jnp.array([-e[1], e[0]])
    m = p.m_b + p.m_m
    x_cm = p.m_m * Mc / m
    N_front = m * p.g / 4 * (1 + x_cm / p.a)
    N_rear = m * p.g / 4 * (1 - x_cm / p.a)
    c, s = jnp.cos(th), jnp.sin(th)
    Q = jnp.concatenate([F * e, jnp.zeros(1, e.dtype)])
    for ra, N in ((p.a, N_front), (-p.a, N_rear)):
        for rb in (p.b, -p.b):
            r = jnp.array([c * ra - s * rb, s * ra + c * rb])  # contact point, world frame
            v = jnp.array([xd - thd * r[1], yd + thd * r[0]])
            f = -p.mu * N * (p.c_lat * (v @ n) * n + p.c_lon * (v @ e) * e)
            Q = Q + jnp.array([f[0], f[1], r[0] * f[1] - r[1] * f[0]])
    return Q


dynamics = lagrangian_dynamics(lagrangian, generalized_force, n_kinematic=1, scalar_coordinates=True)
dynamics.__doc__ = "The VIV's dynamics X' = f(t, X, U, params), X = [x, y, th, Mc, x', y', th', Mc']."

SPEED = 0.7
T_FINAL = 10.0
CORNERS = (20 / 7, 25 / 7, 45 / 7, 50 / 7)
_SEGMENT_START = np.array([0.0, *CORNERS])
_SEGMENT_HEADING = np.array([0.0, np.pi / 2, np.pi, np.pi / 2, 0.0])
_SEGMENT_ORIGIN = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 0.5], [0.0, 0.5], [0.0, 1.0]])

Q = np.diag([15, 15, 100, 45, 1 / 2, 1 / 2, 1 / 10, 1])
R = np.diag([1 / 4000, 900 / np.pi, 1])
P = np.diag([5 / 2, 5 / 2, 50, 25, 5 / 2, 5 / 2, 1 / 4, 2])
x0 = np.array([0.0, 0, 0, 0, SPEED, 0, 0, 0])


def desired_state(t):
    """The hairpin serpentine at 0.7 m/s (`docs/vehicle.md`): X_d(t), jit-traceable, theta_d unwrapped."""
    t = jnp.asarray(t)
    i = jnp.clip(jnp.searchsorted(jnp.asarray(_SEGMENT_START), t, side="right") - 1, 0, 4)
    heading = jnp.asarray(_SEGMENT_HEADING)[i]
    direction = jnp.stack([jnp.cos(heading), jnp.sin(heading)], axis=-1)
    tau = (t - jnp.asarray(_SEGMENT_START)[i])[..., None]
    position = jnp.asarray(_SEGMENT_ORIGIN)[i] + SPEED * tau * direction
    zero = jnp.zeros_like(t)[..., None]
    return jnp.concatenate([position, heading[..., None], zero, SPEED * direction, zero, zero], axis=-1)


HAIRPIN_TIMES = ((CORNERS[0] + CORNERS[1]) / 2, (CORNERS[2] + CORNERS[3]) / 2)  # mid-connector
MASS_SHIFT_WIDTH = 0.5  # s


class Reference(eqx.Module):
    """The desired state X_d(t) (`desired_state`), with the movable mass's reference shifted
    by a bump at each hairpin:

        Mc_ref(t) = sum_i mass_shift_i exp(-((t - t_i) / w)^2),  Mc'_ref its derivative,

    t_i = `HAIRPIN_TIMES`, w = `MASS_SHIFT_WIDTH`. With `mass_shift = (0, 0)` (the default)
    this is the vehicle model's desired path exactly. A non-zero shift is a guide: a problem that asks
    for a given manoeuvre (the mass to the front, > 0, or to the back, < 0, at each hairpin),
    whose optimum starts the solve of the real problem in that manoeuvre's basin.
    """

    mass_shift: jnp.ndarray

    def __init__(self, mass_shift=(0.0, 0.0)):
        self.mass_shift = jnp.asarray(mass_shift, float)
        if self.mass_shift.shape != (2,):
            raise ValueError(f"`mass_shift` is one shift (m) per hairpin, shape (2,), got {self.mass_shift.shape}.")

    def __call__(self, t):
        d = (t - jnp.asarray(HAIRPIN_TIMES)) / MASS_SHIFT_WIDTH
        bump = self.mass_shift * jnp.exp(-(d**2))
        shift = jnp.sum(bump), jnp.sum(-2 * d / MASS_SHIFT_WIDTH * bump)
        return desired_state(t).at[3].add(shift[0]).at[7].add(shift[1])


def grid(n_intervals: int = 700):
    """The uniform time grid on [0, 10] s. With a multiple of 14 intervals the corners are grid
    points, to the float: the grid is laid out segment by segment, so that `desired_state` at a
    corner's grid point is the next segment's, and the interval that ends there keeps its own
    segment's heading (`jnp.linspace(0, 10, 701)` puts three corners an ulp or two early)."""
    if n_intervals % 14:
        return jnp.linspace(0.0, T_FINAL, n_intervals + 1)
    breaks = np.array([0.0, *CORNERS, T_FINAL])
    counts = np.rint(np.diff(breaks) * n_intervals / T_FINAL).astype(int)
    pieces = [np.linspace(a, b, k, endpoint=False) for a, b, k in zip(breaks[:-1], breaks[1:], counts)]
    return jnp.asarray(np.concatenate([*pieces, [T_FINAL]]))


def problem(
    *,
    sensitivity: bool = False,
    params: Params | None = None,
    n_intervals: int = 700,
    substeps: int = 1,
    sensitivity_weight=1.0,
    mass_shift=(0.0, 0.0),
) -> Problem:
    """The paper's tracking problem on the VIV (its equations (14)-(16)).

    **Arguments:**

    - `sensitivity`: False for the standard problem; True for the state [X, dX/dmu] with
      Q_bar = blkdiag(Q, W_S I8), P_bar = blkdiag(P, 0). For the sensitivity to another
      parameter, augment the standard problem yourself:
      `jaxsens.with_sensitivity(viv.problem(), W_S, wrt=lambda p: p.m_m)` (a field of `Params`,
      selected by attribute).
    - `params`: the nominal `Params` (default the vehicle model's, mu0 = 0.7).
    - `n_intervals`: grid intervals on [0, 10] s (default 700: dt = 1/70 s).
    - `substeps`: RK4 steps per interval.
    - `sensitivity_weight`: W_S, the weight on dX/dmu (default 1: the paper's identity).
    - `mass_shift`: the guide shifts of the movable mass's reference at the two hairpins
      (`Reference`; default (0, 0), the paper's problem). Every such problem has the same
      structure, so one compiled solve serves them all.

    The problem's dynamics (`dynamics`, or the sensitivity-augmented ones) are scalarized
    (`scalarize`): the same values, with the products by the known zeros and ones of their
    derivatives left out.
    """
    params = Params() if params is None else params
    cost = QuadraticCost(Q, R, P, x_ref=Reference(mass_shift))
    problem = Problem(dynamics, cost, x0, grid(n_intervals), params, substeps=substeps)
    if sensitivity:
        problem = with_sensitivity(problem, sensitivity_weight, wrt=_friction)
    return eqx.tree_at(lambda p: p.dynamics, problem, scalarize(problem.dynamics))


def _friction(params: Params):
    return params.mu
