"""A float64 sine and cosine made of arithmetic that XLA vectorizes (`scalarize(trig="polynomial")`).

XLA's CPU backend computes a float64 sin or cos by calling a scalar routine once per element,
so in a vmapped sweep, whose every other operation runs on vectors over the batch, they are a
large part of its time (the vehicle's friction sweep runs 2.3x faster with these: 0.24 against
0.56 s, `benchmarks/README.md`, 'Friction sweep'). Here both come from one argument reduction
and two polynomials, all elementwise arithmetic (fdlibm's method and coefficients):

    k = round(x 2/pi),   r = ((x - k c_1) - k c_2) - k c_3   (|r| <= pi/4),

with pi/2 = c_1 + c_2 + c_3 split so that k c_1 and k c_2 are exact (Cody and Waite; for
|k| < 2^21), then, with z = r^2,

    sin r = r + r z S(z),   cos r = 1 - z/2 + z^2 C(z)   (S, C: fdlibm's degree-5 kernels),

and (sin x, cos x) = (sin r, cos r), (cos r, -sin r), (-sin r, -cos r), (-cos r, sin r) for
k mod 4 = 0, 1, 2, 3. Measured (`tests/test_scalarize.py`): within 2 ulp of numpy's on
random arguments; near a zero of sin or cos (x within about 1e-10 of a multiple of pi/2),
where the reduction's rounding is no longer small against r, within 2 ulp or within
1e-30 (1 + |x|) absolutely. Beyond |x| = 2^19 pi/2 (about 8.2e5; a conservative bound,
fdlibm's for this reduction) the result is nan. The derivative rule is d(sin x, cos x) =
(cos x, -sin x) dx from the same pair, so derivatives do not differentiate the polynomials
(nested inside another `scalarize`, which inlines `custom_jvp` rules, they do).
"""

import jax
import jax.numpy as jnp
import numpy as np

LIMIT = 2.0**19 * np.pi / 2  # beyond it, nan (see the module docstring)
_PIO2 = (1.57079632673412561417e00, 6.07710050630396597660e-11, 2.02226624871116645580e-21)
_S = (
    -1.66666666666666324348e-01,
    8.33333333332248946124e-03,
    -1.98412698298579493134e-04,
    2.75573137070700676789e-06,
    -2.50507602534068634195e-08,
    1.58969099521155010221e-10,
)
_C = (
    4.16666666666666019037e-02,
    -1.38888888888741095749e-03,
    2.48015872894767294178e-05,
    -2.75573143513906633035e-07,
    2.08757232129817482790e-09,
    -1.13596475577881948265e-11,
)


def _horner(z, coefficients):
    p = coefficients[-1]
    for c in coefficients[-2::-1]:
        p = c + z * p
    return p


@jax.custom_jvp
def sincos(x):
    """(sin x, cos x) for float64 x (see the module docstring); nan where |x| > `LIMIT`."""
    if jnp.result_type(x) != jnp.float64:
        raise TypeError(f"`sincos` computes float64 only (its constants are float64), got {jnp.result_type(x)}.")
    k = jnp.round(x * (2 / np.pi))
    r = ((x - k * _PIO2[0]) - k * _PIO2[1]) - k * _PIO2[2]
    z = r * r
    s = r + r * z * _horner(z, _S)
    half = 0.5 * z
    w = 1.0 - half
    c = w + (((1.0 - w) - half) + z * z * _horner(z, _C))  # 1 - z/2 with its rounding error added back
    quadrant = k - 4.0 * jnp.floor(0.25 * k)
    sin = jnp.where(quadrant == 0, s, jnp.where(quadrant == 1, c, jnp.where(quadrant == 2, -s, -c)))
    cos = jnp.where(quadrant == 0, c, jnp.where(quadrant == 1, -s, jnp.where(quadrant == 2, -c, s)))
    inside = jnp.abs(x) <= LIMIT
    sin = jnp.where(x == 0, x, sin)  # sin(-0) = -0 (the reduction makes it +0)
    return jnp.where(inside, sin, jnp.nan), jnp.where(inside, cos, jnp.nan)


@sincos.defjvp
def _sincos_jvp(primals, tangents):
    (x,), (dx,) = primals, tangents
    sin, cos = sincos(x)
    return (sin, cos), (cos * dx, -sin * dx)
