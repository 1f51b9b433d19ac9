"""Compiled executables shared across calls: a sweep run again, a boundary traced for other
gains or another bracket reuse the program compiled the first time, instead of paying XLA's
compile (10-60 s on a CPU) once more. Entries are keyed on what the function closes over
(the caller's ``key``) and on the arguments' tree, shapes, dtypes and shardings; the cache
holds the :data:`SIZE` most recently used."""

from __future__ import annotations

import time
from collections import OrderedDict

import jax
import jax.numpy as jnp
import numpy as np

#: most recently used executables kept
SIZE = 32

_CACHE: OrderedDict = OrderedDict()


def _signature(a):
    return np.shape(a), jnp.result_type(a).name, getattr(a, "sharding", None)


def _spec(args: tuple, key):
    leaves, tree = jax.tree_util.tree_flatten(args)
    return key, tree, tuple(_signature(a) for a in leaves)


def ready(args: tuple, key) -> bool:
    """Whether :func:`compiled` holds an executable for ``args`` and ``key`` (no compile)."""
    return _spec(args, key) in _CACHE


def compiled(fn, args: tuple, key) -> tuple:
    """``jax.jit(fn)`` compiled for ``args``, reused whenever ``key`` (hashable: everything
    ``fn`` closes over that changes its program) and the arguments' structure, shapes, dtypes
    and shardings are the same. Returns ``(executable, compile seconds)``, 0.0 when reused."""
    spec = _spec(args, key)
    if spec in _CACHE:
        _CACHE.move_to_end(spec)
        return _CACHE[spec], 0.0
    t = time.perf_counter()
    exe = jax.jit(fn).lower(*args).compile()
    seconds = time.perf_counter() - t
    _CACHE[spec] = exe
    while len(_CACHE) > SIZE:
        _CACHE.popitem(last=False)
    return exe, seconds


def clear() -> None:
    """Forget every kept executable (the next call of each compiles again)."""
    _CACHE.clear()


def axes_key(in_axes) -> tuple:
    """A hashable key of a ``jax.vmap`` in_axes pytree (None leaves kept)."""
    leaves, tree = jax.tree_util.tree_flatten(in_axes, is_leaf=lambda x: x is None)
    return tree, tuple(leaves)
