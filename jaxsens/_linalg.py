"""Solves with small symmetric positive definite matrices, unrolled.

The Riccati recursions and the Euler-Lagrange solve factor tiny (m x m, a few coordinates)
matrices at every grid point and every integration stage. LAPACK calls on such matrices are
dominated by call overhead under `vmap` on a CPU, so the Cholesky factorization
M = L L' and the two triangular solves are written out element by element (the size is static),
which XLA fuses with the surrounding arithmetic.
"""

import jax
import jax.numpy as jnp


def cholesky_solve(M, B):
    """Solve M X = B for symmetric positive definite M (n, n), B (n,) or (n, k).

    **Returns:** `(X, ok)`, with `ok` False (and X not finite) when M is not positive definite.
    """
    n = M.shape[-1]
    L = [[None] * n for _ in range(n)]
    ok = jnp.array(True)
    for j in range(n):
        d = M[j, j] - sum(L[j][k] ** 2 for k in range(j))
        ok = ok & (d > 0)
        L[j][j] = jnp.sqrt(jnp.where(d > 0, d, jnp.nan))
        for i in range(j + 1, n):
            L[i][j] = (M[i, j] - sum(L[i][k] * L[j][k] for k in range(j))) / L[j][j]
    y = [None] * n
    for i in range(n):
        y[i] = (B[i] - sum(L[i][k] * y[k] for k in range(i))) / L[i][i]
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = (y[i] - sum(L[k][i] * x[k] for k in range(i + 1, n))) / L[i][i]
    return jnp.stack(x), ok


@jax.custom_jvp
def spd_solve(M, b):
    """x = M^{-1} b for symmetric positive definite M (not finite if it is not), with the
    derivative rule

        dx = M^{-1} (db - dM x),

    so that nested derivatives (the Euler-Lagrange accelerations differentiated up to three
    times for the sensitivity problem's Newton step) differentiate this rule, not the
    factorization: measured 14% fewer operations in that Hessian."""
    return cholesky_solve(M, b)[0]


@spd_solve.defjvp
def _spd_solve_jvp(primals, tangents):
    M, b = primals
    dM, db = tangents
    x = spd_solve(M, b)
    return x, spd_solve(M, db - dM @ x)


# Above this size a dot's own call costs less than the products' arithmetic (measured on a
# Riccati recursion of 1000 stages: 1.4x faster by products with 10 states and 4 controls,
# 1.3x with 12 and 3, even with 16 and 3).
SMALL = 12


def mul(a, b):
    """a @ b for a matrix a and a matrix or vector b. Where both are small (no dimension above
    `SMALL`), as the sum of the products of a's columns and b's rows, written out: elementwise
    arithmetic that XLA fuses with the code around it, also under `jax.vmap`, where a dot of
    tiny matrices is a call of its own on a CPU (in a Riccati stage, most of the stage's time).
    Measured on the unicycle's exact-Newton solve: 1.8-1.9x faster alone, 1.6x faster vmapped
    over 200 problems, than with dots."""
    if max(a.shape + b.shape) > SMALL:
        return a @ b
    product = (lambda j: a[:, j] * b[j]) if b.ndim == 1 else (lambda j: a[:, j, None] * b[None, j, :])
    out = product(0)
    for j in range(1, a.shape[1]):
        out = out + product(j)
    return out
