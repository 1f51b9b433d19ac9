"""Small-matrix algebra for the hot path (no physics).

Written as broadcast-multiply-and-sum instead of matmul/einsum: XLA on CPU fuses elementwise work
into a few loops, while each tiny (batched) dot becomes a separate, slow call.
"""

import jax.numpy as jnp

__all__ = ["mv", "mtv", "dot", "cholesky", "cho_solve", "spd_solve"]


def mv(A, x):
    """A @ x over the last two axes of A: (..., i, j) x (..., j) -> (..., i)."""
    return jnp.sum(A * x[..., None, :], axis=-1)


def mtv(A, x):
    """A^T @ x over the last two axes of A: (..., i, j) x (..., i) -> (..., j)."""
    return jnp.sum(A * x[..., :, None], axis=-2)


def dot(a, b):
    """Inner product over the last axis."""
    return jnp.sum(a * b, axis=-1)


def cholesky(M):
    """Lower Cholesky factor of an SPD M (..., n, n), unrolled at trace time into elementwise
    operations; returned as nested lists L[i][j] (j <= i) of (...) arrays for :func:`cho_solve`.

    For the 6 x 6 mass matrix this is several times faster than LAPACK calls on CPU, single or
    batched, and it vectorises under ``vmap``.
    """
    n = M.shape[-1]
    L = [[None] * n for _ in range(n)]
    for j in range(n):
        L[j][j] = jnp.sqrt(M[..., j, j] - sum(L[j][k] ** 2 for k in range(j)))
        inv = 1.0 / L[j][j]
        for i in range(j + 1, n):
            L[i][j] = (M[..., i, j] - sum(L[i][k] * L[j][k] for k in range(j))) * inv
    return L


def cho_solve(L, b):
    """Solve L L^T x = b with the factor of :func:`cholesky`; b (..., n)."""
    n = len(L)
    y = []
    for i in range(n):
        y.append((b[..., i] - sum(L[i][k] * y[k] for k in range(i))) / L[i][i])
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = (y[i] - sum(L[k][i] * x[k] for k in range(i + 1, n))) / L[i][i]
    return jnp.stack(x, axis=-1)


def spd_solve(M, b):
    """Solve M x = b for a symmetric positive-definite M (..., n, n), b (..., n)."""
    return cho_solve(cholesky(M), b)
