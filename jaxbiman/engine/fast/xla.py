"""The one place that knows XLA:CPU internals. The measurements behind each choice here are in
docs/PERFORMANCE.md (*Measurements behind the code's choices*).

:func:`cut` is a fusion barrier. XLA duplicates shared scalar work into every kernel that
consumes it, and ``lax.optimization_barrier`` is removed before fusion on CPU. Passing a stage's
values through a ``lax.cond`` makes them materialise once. Three details matter:

* the predicate must be something XLA cannot fold: a loop-carried :func:`token`, not the scan
  index (XLA knows the induction variable's range and removes the cond);
* the two branches must differ, or JAX inlines the cond: the unused one negates twice;
* the values pass as separate operands, not stacked into one array: under ``vmap`` a stack
  puts the batch axis major and every later read becomes strided (slower).

With these, the default XLA:CPU fusion emitters compile the batched step and no XLA flag is
needed. The cut changes no value; ``enabled = False`` switches it off, which
``tests/test_kernels.py`` uses to check that values are unchanged and that the cut survives
XLA's simplifier.

The other tricks are process-wide: :data:`CPU_OPTIONS`, one ``XLA_FLAGS`` entry of two XLA:CPU
backend options, read once when JAX starts its CPU backend, so the command line sets it
(``cli.configure_jax`` calls :func:`use_cpu_options`), never an import.

* ``xla_cpu_small_while_loop_byte_threshold=400000``. XLA:CPU's thunk runtime runs a loop body
  kernel by kernel, dispatching each one; a loop whose estimated traffic per iteration is under
  this threshold (1,024 bytes by default, jaxlib 0.7-0.11) is compiled instead as one kernel, as
  the runtime before the thunks did. At 400 kB the rollout of one scenario is one kernel on
  either engine (faster per step, compiles more slowly) and a batch of 4 is not. Batches
  stay kernel by kernel on purpose: as one kernel they compile for minutes.
* ``xla_cpu_use_multi_output_fusion``. XLA:CPU's fusion then never duplicates work (which is
  what the cuts are for) and merges the fusions that share inputs into kernels with several
  outputs, so the batched step reads each value once per kernel rather than once per output,
  and runs faster. With it the cuts only stop that merging, so :func:`cut` is the identity in a
  process that sets it (:func:`multi_output_fusion`). It is only for the fast engine's batches:
  one reference rollout compiles and runs more slowly under it, and the fast engine's
  reverse-mode update runs more slowly, so only ``jaxbiman sweep`` on the fast engine sets it
  (and the bench's batched fast rows, which measure what such a sweep runs).
"""

from __future__ import annotations

import os

import jax
import jax.numpy as jnp

__all__ = ["cut", "enabled", "token", "advance", "ONE_KERNEL_LOOPS", "MULTI_OUTPUT_FUSION",
           "EXTRA_OPTIONS", "CPU_OPTIONS", "use_cpu_options", "with_cpu_options",
           "with_multi_output_fusion", "multi_output_fusion"]

#: XLA:CPU backend option: each loop under 400 kB of traffic per iteration (the rollout of one
#: scenario on either engine; not a batch of 4) compiled as one kernel.
ONE_KERNEL_LOOPS = "xla_cpu_small_while_loop_byte_threshold=400000"
#: XLA:CPU backend option: multi-output fusion, which never duplicates work.
MULTI_OUTPUT_FUSION = "xla_cpu_use_multi_output_fusion"
#: the XLA_FLAGS key of XLA's backend extra options (a comma-separated list).
EXTRA_OPTIONS = "--xla_backend_extra_options="
#: the XLA_FLAGS entry of ``jaxbiman sweep`` (both options; the other commands set the first).
CPU_OPTIONS = f"{EXTRA_OPTIONS}{ONE_KERNEL_LOOPS},{MULTI_OUTPUT_FUSION}"


def with_cpu_options(flags: str, multi_output: bool = False) -> str:
    """``flags`` (an XLA_FLAGS value) with :data:`CPU_OPTIONS` added (without
    :data:`MULTI_OUTPUT_FUSION` if not ``multi_output``), unless they set XLA's backend extra
    options already (a user's own setting is kept as it is)."""
    if "xla_backend_extra_options" in flags:
        return flags
    entry = CPU_OPTIONS if multi_output else f"{EXTRA_OPTIONS}{ONE_KERNEL_LOOPS}"
    return f"{flags} {entry}".strip()


def use_cpu_options(multi_output: bool = False) -> bool:
    """Add :data:`CPU_OPTIONS` (:func:`with_cpu_options`) to this process's ``XLA_FLAGS`` (and
    so to its subprocesses'). It takes effect only if JAX has not started its CPU backend yet
    (before the first computation or device query). Returns whether ``XLA_FLAGS`` changed."""
    flags = os.environ.get("XLA_FLAGS", "")
    new = with_cpu_options(flags, multi_output)
    os.environ["XLA_FLAGS"] = new
    return new != flags


def with_multi_output_fusion(flags: str) -> str:
    """``flags`` (an XLA_FLAGS value) with :data:`MULTI_OUTPUT_FUSION` among XLA's backend extra
    options (added to the entry that sets them, or as a new entry)."""
    if MULTI_OUTPUT_FUSION in flags:
        return flags
    if EXTRA_OPTIONS in flags:
        return flags.replace(EXTRA_OPTIONS, f"{EXTRA_OPTIONS}{MULTI_OUTPUT_FUSION},", 1)
    return f"{flags} {EXTRA_OPTIONS}{MULTI_OUTPUT_FUSION}".strip()


def multi_output_fusion() -> bool:
    """Whether this process's ``XLA_FLAGS`` turn on XLA:CPU's multi-output fusion (as
    :data:`CPU_OPTIONS` does); read when a step is traced."""
    return MULTI_OUTPUT_FUSION in os.environ.get("XLA_FLAGS", "")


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
    is the scan's :func:`token`. The identity where XLA:CPU fuses without duplicating work
    (:func:`multi_output_fusion`)."""
    if not enabled or multi_output_fusion():
        return values
    return jax.lax.cond(tok < 2, lambda v: v, lambda v: jax.tree_util.tree_map(_twice, v),
                        values)


def _twice(x):
    """x, computed as the negation of the negation (never taken at run time)."""
    neg = jnp.logical_not if x.dtype == jnp.bool_ else jnp.negative
    return neg(neg(x))
