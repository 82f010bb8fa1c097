"""Trajectories: states and controls on a time grid.

A trajectory xi = (x(t), u(t)) is stored on a grid t_0 < ... < t_{N-1}. Controls are held
constant over each interval (zero-order hold),

    u(t) = u_k  for t in [t_k, t_{k+1}),

which is the control a sampled-data controller applies, and what makes every stored trajectory
*exactly* the solution of the dynamics under its own controls: the integration of each interval
sees a smooth right-hand side, and the LQ subproblems of PRONTO discretize without error. The
last control `us[-1]` repeats `us[-2]`. States are interpolated linearly between grid points
(for plotting; the grid values are the integrator's).
"""

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jax.core import Tracer
from jaxtyping import Array, ArrayLike, Float

from ._misc import floating, is_concrete


def check_grid(ts, name="ts"):
    """Raise `ValueError` unless `ts` is a 1-D, strictly increasing, finite grid of >= 2 points."""
    if jnp.ndim(ts) != 1 or jnp.shape(ts)[0] < 2:
        raise ValueError(f"`{name}` must be a 1-D grid of at least 2 times, got shape {jnp.shape(ts)}.")
    if isinstance(ts, Tracer):  # only known at run time: not checked
        return
    concrete = np.asarray(ts)
    if not np.all(np.isfinite(concrete)):
        raise ValueError(f"`{name}` must hold finite times, got {concrete[~np.isfinite(concrete)][:3]} among them.")
    if not np.all(np.diff(concrete) > 0):
        raise ValueError(f"`{name}` must be strictly increasing; sort it, e.g. `jnp.sort({name})`.")


def off_grid(ts, other, xp=np):
    """Whether the grid `ts` differs from `other`, of its length, by more than the rounding of
    the coarser dtype: with `xp=jnp`, as a JAX boolean, which may be traced."""
    eps = max(np.finfo(floating(jnp.result_type(a))).eps for a in (ts, other))
    return xp.any(xp.abs(ts - other) > 64 * eps * xp.max(xp.abs(other)))


def same_grid(ts, other) -> bool:
    """Whether two concrete grids (trailing axis) are equal, to the rounding of the coarser
    dtype; True where either is traced (only known at run time: not checked)."""
    if not is_concrete(ts, other):
        return True
    a, b = np.asarray(ts), np.asarray(other)
    return a.shape[-1:] == b.shape[-1:] and not off_grid(a, b)


class Trajectory(eqx.Module):
    """States and controls on a time grid (controls held constant over each interval).

    **Arguments:**

    - `ts`: the grid, shape (N,), strictly increasing.
    - `xs`: the states at the grid points, shape (N, n).
    - `us`: the controls, shape (N, m); `us[k]` acts on [t_k, t_{k+1}).

    **Raises:** `ValueError` if the shapes do not agree or the grid is not increasing.
    """

    ts: Float[Array, " N"]
    xs: Float[Array, "N n"]
    us: Float[Array, "N m"]

    def __init__(self, ts: ArrayLike, xs: ArrayLike, us: ArrayLike):
        self.ts = jnp.asarray(ts)
        self.xs = jnp.asarray(xs)
        self.us = jnp.asarray(us)

    def __check_init__(self):
        check_grid(self.ts)
        (N,) = self.ts.shape[-1:]
        for name, arr in (("xs", self.xs), ("us", self.us)):
            if arr.ndim < 2 or arr.shape[-2] != N:
                raise ValueError(f"`{name}` must have shape (N, dim) with N = len(ts) = {N}, got {arr.shape}.")

    @property
    def n(self) -> int:
        return self.xs.shape[-1]

    @property
    def m(self) -> int:
        return self.us.shape[-1]

    def evaluate(self, t: ArrayLike) -> tuple[Array, Array]:
        """The state (linear interpolation) and the control (held) at time(s) `t`; outside
        the grid, those of its nearest end."""
        t = jnp.asarray(t)
        k = jnp.clip(jnp.searchsorted(self.ts, t, side="right") - 1, 0, self.ts.shape[0] - 2)
        w = (t - self.ts[k]) / (self.ts[k + 1] - self.ts[k])
        w = jnp.where(w > 1, 1, jnp.where(w < 0, 0, w))[..., None]  # (strict: w's derivative kept at the ends)
        x = (1 - w) * self.xs[k] + w * self.xs[k + 1]
        return x, self.us[k]
