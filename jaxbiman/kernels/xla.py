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

:func:`one_kernel_loops` is the other trick, process-wide. XLA:CPU's thunk runtime runs a loop
body kernel by kernel, dispatching each one (0.2-0.6 us a kernel measured here); a loop whose
estimated traffic per iteration is under ``xla_cpu_small_while_loop_byte_threshold`` (1,024
bytes by default, jaxlib 0.7-0.11) is compiled instead as one kernel, as the runtime before the
thunks did. At 400 kB the rollout of one scenario is one kernel on either engine and a batch of
4 is not: one paper rollout ran 28x faster on the fast engine (1,383 -> 38,527 two-arm steps/s)
and 1.6x on the reference (9,065 -> 14,737), with compiles 1.6x longer, in one session
(``benchmarks/gradient_routes.md``).
Batches stay kernel by kernel on purpose: as one kernel a batch of 16 took over 3 minutes to
compile and one of 1,024 over 5, against about a minute kernel by kernel. It is an XLA_FLAGS
entry, read once when JAX starts its CPU backend, so the command line sets it
(``cli.configure_jax``), never an import.
"""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp

__all__ = ["cut", "enabled", "token", "advance", "ONE_KERNEL_LOOPS", "one_kernel_loops",
           "with_one_kernel_loops"]

#: the XLA_FLAGS entry that compiles each loop under 400 kB of traffic per iteration (the
#: rollout of one scenario on either engine; not a batch of 4) as one kernel.
ONE_KERNEL_LOOPS = ("--xla_backend_extra_options="
                    "xla_cpu_small_while_loop_byte_threshold=400000")


def with_one_kernel_loops(flags: str) -> str:
    """``flags`` (an XLA_FLAGS value) with :data:`ONE_KERNEL_LOOPS` added, unless they set XLA's
    backend extra options already (a user's own setting is kept as it is)."""
    if "xla_backend_extra_options" in flags:
        return flags
    return f"{flags} {ONE_KERNEL_LOOPS}".strip()


def one_kernel_loops() -> bool:
    """Add :data:`ONE_KERNEL_LOOPS` to this process's ``XLA_FLAGS`` (and so to its
    subprocesses'). It takes effect only if JAX has not started its CPU backend yet (before
    the first computation or device query). Returns whether ``XLA_FLAGS`` changed."""
    flags = os.environ.get("XLA_FLAGS", "")
    new = with_one_kernel_loops(flags)
    os.environ["XLA_FLAGS"] = new
    return new != flags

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
