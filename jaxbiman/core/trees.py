"""Small pytree helpers shared by the package (no physics)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

__all__ = ["cast_floating", "is_concrete", "is_vmapped"]


def cast_floating(tree, dtype):
    """Cast every floating leaf of ``tree`` to ``dtype`` (e.g. ``jnp.float32`` for accelerators).

    Integer and boolean leaves are left alone, so static structure and flags survive.
    """

    def cast(x):
        if isinstance(x, (jax.Array, np.ndarray, float)) and jnp.issubdtype(
            jnp.asarray(x).dtype, jnp.floating
        ):
            return jnp.asarray(x, dtype=dtype)
        return x

    return jax.tree_util.tree_map(cast, tree)


def is_concrete(tree) -> bool:
    """True when no leaf of ``tree`` is a tracer (so values can be validated in Python)."""
    return not any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(tree))


def is_vmapped(tree) -> bool:
    """True when a leaf of ``tree`` is batched by an enclosing ``jax.vmap`` (the function was
    called inside ``vmap``). JAX has no public predicate for this; the tracer's class name is
    checked, so a JAX release that renames it makes this False (callers then take their
    unbatched path: same numbers, slower)."""
    return any(isinstance(x, jax.core.Tracer) and type(x).__name__ == "BatchTracer"
               for x in jax.tree_util.tree_leaves(tree))
