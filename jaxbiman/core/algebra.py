"""The small algebra every model is written in, in either of two layouts (no physics).

A model function (an adaptive law, the torque composition, the ball's forces, a disturbance,
the metrics) is written once with Python's arithmetic operators and the functions below, and
runs unchanged on

* ``jnp`` arrays: the reference engine (:mod:`jaxbiman.engine.arrays`); a vector is an (n,)
  array, a matrix (n, m);
* :class:`Vec`: the fast engine (:mod:`jaxbiman.engine.fast`); a vector is a tuple of scalar
  ``jnp`` values, a matrix a :class:`Vec` of row :class:`Vec` s. Under ``jax.vmap`` every
  operation is then elementwise on a (B,) array, which XLA fuses into long vectorised loops.

Arithmetic is elementwise between equal shapes and broadcasts a scalar. One rule differs from
NumPy and is why :func:`column` exists: a matrix times a vector scales the matrix's *rows*
(``column(v) * M``, which is ``v[:, None] * M`` on arrays). Indexing with ``[..., a:b]``
slices the last axis in both layouts.
"""

from __future__ import annotations

import operator

import jax
import jax.numpy as jnp

from . import linalg

__all__ = ["Vec", "vec", "split", "merge", "dot", "outer", "column", "mv", "mtv", "matmul",
           "from_rows", "gram", "rotation_error", "diag", "diagonal", "concat", "sum_last",
           "max_all", "apply", "maximum", "minimum", "where", "zeros_like", "norm", "safe_sqrt"]


class Vec:
    """A small fixed-length vector (or, nested, matrix) of scalar ``jnp`` values; a pytree."""

    __slots__ = ("items",)
    __array_ufunc__ = None  # NumPy defers to the reflected operators below

    def __init__(self, items):
        self.items = tuple(items)

    def __len__(self):
        return len(self.items)

    def __iter__(self):
        return iter(self.items)

    def __getitem__(self, key):
        if isinstance(key, tuple) and len(key) == 2 and key[0] is Ellipsis:
            if self.items and isinstance(self.items[0], Vec):
                return Vec(x[key] for x in self.items)
            key = key[1]
        if isinstance(key, slice):
            return Vec(self.items[key])
        return self.items[key]

    def __repr__(self):
        return f"Vec({list(self.items)})"

    def _map(self, op, other, swap=False):
        if isinstance(other, Vec):
            if len(other) != len(self):
                raise ValueError(f"Vec lengths differ: {len(self)} and {len(other)}")
            pairs = (zip(other.items, self.items, strict=True) if swap
                     else zip(self.items, other.items, strict=True))
            return Vec(op(a, b) for a, b in pairs)
        return Vec(op(other, a) if swap else op(a, other) for a in self.items)

    def __add__(self, o):
        return self._map(operator.add, o)

    def __radd__(self, o):
        return self._map(operator.add, o, True)

    def __sub__(self, o):
        return self._map(operator.sub, o)

    def __rsub__(self, o):
        return self._map(operator.sub, o, True)

    def __mul__(self, o):
        return self._map(operator.mul, o)

    def __rmul__(self, o):
        return self._map(operator.mul, o, True)

    def __truediv__(self, o):
        return self._map(operator.truediv, o)

    def __rtruediv__(self, o):
        return self._map(operator.truediv, o, True)

    def __pow__(self, p):
        return Vec(a**p for a in self.items)

    def __neg__(self):
        return Vec(-a for a in self.items)

    def __abs__(self):
        return Vec(abs(a) for a in self.items)


jax.tree_util.register_pytree_node(Vec, lambda v: (v.items, None), lambda _, xs: Vec(xs))


def vec(t):
    """Nested tuples (the kernels' arm terms) -> nested :class:`Vec` (a scalar stays itself)."""
    if isinstance(t, (tuple, list, Vec)):
        return Vec(vec(x) for x in t)
    return t


def split(x):
    """Array of any shape -> nested :class:`Vec` of its scalars (a scalar stays itself)."""
    x = jnp.asarray(x)
    if x.ndim == 0:
        return x
    return Vec(split(x[i]) for i in range(x.shape[0]))


def merge(v):
    """Nested :class:`Vec` (or tuples) of scalars -> one array (inverse of :func:`split`)."""
    if isinstance(v, (Vec, tuple, list)):
        return jnp.stack([merge(x) for x in v])
    return jnp.asarray(v)


def _leaf_sum(items):
    out = items[0]
    for x in items[1:]:
        out = out + x
    return out


def dot(a, b):
    """Inner product over the last axis."""
    if isinstance(a, Vec):
        return _leaf_sum((a * b).items)
    return linalg.dot(a, b)


def outer(a, b):
    """a b^T: (n,) x (m,) -> (n, m)."""
    if isinstance(a, Vec):
        return Vec(x * b for x in a)
    return a[..., :, None] * b[..., None, :]


def column(v):
    """v as a column, to scale the rows of a matrix: ``column(v) * M`` = diag(v) M."""
    return v if isinstance(v, Vec) else v[..., :, None]


def mv(A, x):
    """A x: (n, m) x (m,) -> (n,)."""
    if isinstance(A, Vec):
        return Vec(dot(row, x) for row in A)
    return linalg.mv(A, x)


def mtv(A, x):
    """A^T x: (n, m) x (n,) -> (m,)."""
    if isinstance(A, Vec):
        return _leaf_sum([row * xi for row, xi in zip(A, x, strict=True)])
    return linalg.mtv(A, x)


def matmul(A, B):
    """A B: (n, k) x (k, m) -> (n, m) (a rotation composed with another, say)."""
    if isinstance(A, Vec):
        return Vec(Vec(_leaf_sum([A[i][k] * B[k][j] for k in range(len(B))])
                       for j in range(len(B[0]))) for i in range(len(A)))
    return A @ B


def from_rows(rows, like):
    """The matrix whose rows are ``rows`` (nested lists of scalars) in the layout of ``like``
    (a matrix)."""
    if isinstance(like, Vec):
        return Vec(Vec(r) for r in rows)
    return jnp.stack([jnp.stack(r) for r in rows])


def gram(M):
    """M^T M (n, n) of a (k, n) matrix, in its layout: by columns' dot products on a
    :class:`Vec`, one array expression on arrays."""
    if isinstance(M, Vec):
        cols = [Vec(row[j] for row in M) for j in range(len(M[0]))]
        return Vec(Vec(dot(u, w) for w in cols) for u in cols)
    return jnp.sum(M[:, :, None] * M[:, None, :], axis=0)


def rotation_error(R, R_ref):
    """Rotation error (3,) rad of R relative to R_ref (rotations (3, 3), same frame): vee of
    the skew part of R R_ref^T, the rotation vector for small errors, consistent with the
    angular rows of the geometric Jacobian."""
    if isinstance(R, Vec):
        A = [[dot(R[r], R_ref[s]) for s in range(3)] for r in range(3)]  # R R_ref^T
        return Vec((0.5 * (A[2][1] - A[1][2]), 0.5 * (A[0][2] - A[2][0]),
                    0.5 * (A[1][0] - A[0][1])))
    A = jnp.sum(R[:, None, :] * R_ref[None, :, :], axis=-1)  # R R_ref^T
    return 0.5 * jnp.stack([A[2, 1] - A[1, 2], A[0, 2] - A[2, 0], A[1, 0] - A[0, 1]])


def diag(v):
    """Diagonal matrix (n, n) from v (n,)."""
    if isinstance(v, Vec):
        n = len(v)
        return Vec(Vec(v[i] if i == j else jnp.zeros_like(v[i]) for j in range(n))
                   for i in range(n))
    return v[..., :, None] * jnp.eye(v.shape[-1], dtype=v.dtype)


def diagonal(M):
    """The diagonal (n,) of M (n, n)."""
    if isinstance(M, Vec):
        return Vec(M[i][i] for i in range(len(M)))
    return jnp.diagonal(M, axis1=-2, axis2=-1)


def concat(a, b):
    """[a; b] along the last axis."""
    if isinstance(a, Vec):
        return Vec(a.items + b.items)
    return jnp.concatenate([a, b], axis=-1)


def sum_last(x):
    """Sum over the last axis: (n,) -> (), (k, n) -> (k,)."""
    if isinstance(x, Vec):
        if isinstance(x[0], Vec):
            return Vec(sum_last(r) for r in x)
        return _leaf_sum(x.items)
    return jnp.sum(x, axis=-1)


def _flat(x):
    return [y for e in x for y in _flat(e)] if isinstance(x, Vec) else [x]


def max_all(x):
    """Largest entry of a vector or matrix, ()."""
    if isinstance(x, Vec):
        values = _flat(x)
        out = values[0]
        for y in values[1:]:
            out = jnp.maximum(out, y)
        return out
    return jnp.max(x)


def apply(fn, *xs):
    """``fn`` (an elementwise ``jnp`` function) on every entry of matching x's (arrays,
    :class:`Vec` s or any pytrees of them)."""
    return jax.tree_util.tree_map(fn, *xs)



def maximum(a, b):
    """Elementwise maximum."""
    return apply(jnp.maximum, a, b)


def minimum(a, b):
    """Elementwise minimum."""
    return apply(jnp.minimum, a, b)


def where(c, a, b):
    """Elementwise ``jnp.where(c, a, b)`` with a scalar condition c (a, b: matching
    pytrees)."""
    return apply(lambda x, y: jnp.where(c, x, y), a, b)


def zeros_like(x):
    """Zeros of x's shape and layout."""
    return apply(jnp.zeros_like, x)


def norm(v):
    """Euclidean norm of a vector, ()."""
    return jnp.sqrt(dot(v, v))


def safe_sqrt(x):
    """sqrt(x) for x >= 0 (an array) whose gradient is 0, not NaN, at x = 0 (the "double
    where": the inner ``where`` keeps sqrt's infinite slope at 0 out of the backward pass)."""
    positive = x > 0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, x, 1.0)), 0.0)
