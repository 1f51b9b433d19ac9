"""The one place that knows XLA:CPU internals.

:func:`cut` is a fusion barrier. XLA duplicates shared scalar work into every kernel that
consumes it (measured on jax 0.10.2: ~75k scalar operations per two-arm step where ~10k are
needed; the sin/cos of a chain ran over a thousand times), and ``lax.optimization_barrier`` is
removed before fusion on CPU. Passing a stage's values through a ``lax.cond`` makes them
materialise once. Three details matter, each measured:

* the predicate must be something XLA cannot fold: a loop-carried :func:`token`, not the scan
  index (XLA knows the induction variable's range and removes the cond);
* the two branches must differ, or JAX inlines the cond: the unused one negates twice;
* the values pass as separate operands, not stacked into one array: under ``vmap`` a stack
  puts the batch axis major and every later read becomes strided (2.9x slower).

With these, the default XLA:CPU fusion emitters compile the batched step in ~20 s and no XLA
flag is needed (``xla_cpu_use_fusion_emitters=False`` made no difference once the cuts were in;
before them the default emitters took 5 minutes to compile one rollout). Measured at a batch of
1,024 on one core, float64: 408k two-arm steps/s with the cuts, 142k with stacked cuts, 51k
without. The cut changes no value; ``enabled = False`` switches it off, which
``tests/test_kernels.py`` uses to check that values are unchanged and that the cut survives
XLA's simplifier.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["cut", "enabled", "token", "advance"]

#: switch the fusion cuts off (to measure what they buy, or if a JAX release breaks them).
enabled = True


def token():
    """Initial value of the loop-carried predicate source (an unbatched int32)."""
    return jnp.zeros((), jnp.int32)


def advance(tok):
    """Next token: toggles 0 <-> 1, opaque to XLA's induction-variable analysis."""
    return 1 - tok


def cut(values, tok):
    """Return the pytree ``values`` unchanged, materialised once (a fusion barrier); ``tok``
    is the scan's :func:`token`."""
    if not enabled:
        return values
    return jax.lax.cond(tok < 2, lambda v: v, lambda v: jax.tree_util.tree_map(_twice, v),
                        values)


def _twice(x):
    """x, computed as the negation of the negation (never taken at run time)."""
    neg = jnp.logical_not if x.dtype == jnp.bool_ else jnp.negative
    return neg(neg(x))
