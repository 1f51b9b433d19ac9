"""Small linear algebra on tuples of scalar ``jnp`` values (no physics).

A vector is a tuple of scalars, a matrix a tuple of rows (``A[i][j]``), a rotation a tuple of
its three *columns* (the DH chain builds columns). ``split``/``merge`` (from
:mod:`jaxbiman.core.algebra`) convert between arrays and nested :class:`~jaxbiman.core.algebra.Vec`
at the boundary of a kernel; every function here accepts a ``Vec`` where it takes a tuple.
"""

from __future__ import annotations

import jax.numpy as jnp

from ...core.algebra import merge, split

__all__ = ["identity", "split", "merge", "add", "sub", "scale", "dot", "cross", "rot", "cholesky",
           "cho_solve"]


def identity(v):
    """``v`` itself: the default ``cut`` of the kernels (no fusion barrier)."""
    return v


def add(a, b):
    return tuple(x + y for x, y in zip(a, b, strict=True))


def sub(a, b):
    return tuple(x - y for x, y in zip(a, b, strict=True))


def scale(s, a):
    return tuple(s * x for x in a)


def dot(a, b):
    out = a[0] * b[0]
    for x, y in zip(a[1:], b[1:], strict=True):
        out = out + x * y
    return out


def cross(a, b):
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def rot(R, v):
    """R v for a rotation given by its columns R = (x, y, z)."""
    x, y, z = R
    return tuple(x[i] * v[0] + y[i] * v[1] + z[i] * v[2] for i in range(3))


def cholesky(A):
    """Lower factor L[i][j] (j <= i) of a symmetric positive-definite A (rows; only the lower
    triangle is read). Same operations, in the same order, as ``jaxbiman.core.linalg.cholesky``."""
    n = len(A)
    L = [[None] * n for _ in range(n)]
    for j in range(n):
        L[j][j] = jnp.sqrt(A[j][j] - sum(L[j][k] ** 2 for k in range(j)))
        inv = 1.0 / L[j][j]
        for i in range(j + 1, n):
            L[i][j] = (A[i][j] - sum(L[i][k] * L[j][k] for k in range(j))) * inv
    return L


def cho_solve(L, b, cut=lambda v: v):
    """Solve L L^T x = b with the factor of :func:`cholesky`; b a tuple. ``cut`` is applied
    to the forward substitution and to the result (a fusion barrier, see ``engine.fast.xla``)."""
    n = len(L)
    y = []
    for i in range(n):
        y.append((b[i] - sum(L[i][k] * y[k] for k in range(i))) / L[i][i])
    y = cut(tuple(y))
    x = [None] * n
    for i in reversed(range(n)):
        x[i] = (y[i] - sum(L[k][i] * x[k] for k in range(i + 1, n))) / L[i][i]
    return cut(tuple(x))
