"""Benchmarks of the simulator on the machine it runs on (``jaxbiman bench [--quick] [--json F]``).

Sections (each timed after a warm-up, median of several repeats, ``jax.block_until_ready``):

1. one paper rollout (``hybrid_external``, 4800 control steps of two arms): compile and run
   time of the metrics-only evaluate and of the rollout with its log;
2. batched throughput: ``vmap`` of the evaluate over scenarios that differ in vibration
   amplitude, for several batch sizes, on a shorter horizon;
3. one gradient through the rollout, d(sum rms_tracking_error)/d(controller.task.q_stiffness):
   compile and run time relative to the forward pass, and XLA's memory analysis, plain and
   with ``jax.checkpoint`` around the scan body;
4. the dynamics alone (mass matrix, inverse and forward dynamics, the fused ``arm_terms``):
   one jitted call, per call inside a jitted scan, per element of a ``vmap`` over 4096 q;
6. (listed after 5) one robust tuning update, ``value_and_grad`` of the RobustObjective over
   a batch of 64 push conditions on the paper horizon: time against one batched forward,
   compile time, XLA memory with and without ``jax.checkpoint``;
7. (listed after 6) the batched fast engine on two of each shipped arm (PUMA 560, UR5 and
   the 7-joint Panda, :mod:`jaxbiman.arms`), one run, on every core;
8. (listed last) MuJoCo side by side, where it is installed (``pip install .[mujoco]``): an
   MJCF model of the same two PUMA 560s generated from their parameters and checked against
   jaxbiman's M, C qd + G and hand positions; ``mujoco.rollout`` at one batch on 1 and all
   threads, MuJoCo's C step loop and a Python loop of ``mj_step``, against jaxbiman's batched
   fast engine and one rollout, with the ratios (MuJoCo's rows are physics only);
5. Pinocchio side by side: one PUMA 560 under computed-torque control, semi-implicit Euler at
   1 ms for 4800 steps, as a Python loop over Pinocchio and as a jitted ``lax.scan`` over
   jaxbiman; the Pinocchio model is built from the same DH rows and checked first;
9. compile latency (:mod:`.latency`): the wait for a first result of a reference rollout, a
   fast sweep, the robust gradient on both engines and the boundary tracer's tangent, each in
   fresh processes cold (empty persistent cache) and warm, trace + lower and XLA compile apart,
   with the program's size.

``run_bench`` returns every number as a JSON-able dict; ``format_table`` renders it.

The package: ``config`` (sizes), ``timing`` (the timing kit), ``sections`` (sections
1-8), ``computed_torque`` (section 5's job on jaxbiman), ``pin_adapter`` (the Pinocchio
side), ``mujoco_adapter`` (the MuJoCo side), ``latency`` (section 9) and ``tables``
(Markdown).
"""

from __future__ import annotations

import dataclasses
import json
import time

import jax
import numpy as np

from .computed_torque import ct_job_jax, ct_reference
from .config import FULL, PIN_MISSING, QUICK, Config
from .latency import bench_compile
from .pin_adapter import build_pinocchio_model, check_pinocchio_model, ct_job_pinocchio
from .sections import (
    batch_rows,
    bench_arms,
    bench_batch,
    bench_dynamics,
    bench_grad,
    bench_mujoco,
    bench_pinocchio,
    bench_robust_update,
    bench_rollout,
)
from .tables import format_table
from .timing import environment

__all__ = [
    "SECTIONS",
    "run_bench",
    "format_table",
    "environment",
    "batch_rows",
    "build_pinocchio_model",
    "check_pinocchio_model",
    "ct_reference",
    "ct_job_jax",
    "ct_job_pinocchio",
    "Config",
    "QUICK",
    "FULL",
    "PIN_MISSING",
]


SECTIONS = (
    ("rollout", "1/9 one paper rollout (hybrid_external, two arms)"),
    ("batch", "2/9 batched throughput (vmap over vibration amplitude)"),
    ("gradient", "3/9 gradient through the rollout"),
    ("dynamics", "4/9 dynamics per call"),
    ("pinocchio", "5/9 one-arm computed-torque job: Pinocchio vs jaxbiman"),
    ("robust", "6/9 one robust tuning update (batched value_and_grad)"),
    ("arms", "7/9 batched throughput on each shipped arm (PUMA 560, UR5, Panda)"),
    ("mujoco", "8/9 MuJoCo side by side (mujoco.rollout, its step loop) vs jaxbiman"),
    ("compile", "9/9 compile latency: the wait for a first result, cold and warm"),
)


def run_bench(quick: bool = False, json_path: str | None = None, progress=print,
              sections=None) -> dict:
    """Run the sections (those of the mode, or those named in ``sections``: rollout, batch,
    gradient, dynamics, pinocchio, robust, arms, mujoco, compile) and return the results (also
    written to ``json_path``).

    ``quick`` (:data:`QUICK`) runs a few minutes: fewer repeats, smaller batches, shorter
    horizons, and not the long sections (the robust update, the shipped arms, MuJoCo, the fast
    engine's compile latency); the full bench (:data:`FULL`) runs them all. ``progress(msg)``
    is called before each section.
    """
    names = [k for k, _ in SECTIONS]
    unknown = sorted(set(sections or ()) - set(names))
    if unknown:
        raise ValueError(f"bench: unknown section(s) {unknown}; allowed {names}")
    cfg = QUICK if quick else FULL
    sections = sections or cfg.sections
    results = {"mode": "quick" if quick else "full", "environment": environment(),
               "config": dataclasses.asdict(cfg)}
    runners = {
        "rollout": lambda: bench_rollout(cfg),
        "batch": lambda: bench_batch(cfg, progress),
        "gradient": lambda: bench_grad(cfg, progress),
        "dynamics": lambda: bench_dynamics(cfg, progress),
        "pinocchio": lambda: bench_pinocchio(cfg, progress),
        "robust": lambda: bench_robust_update(cfg, progress),
        "arms": lambda: bench_arms(cfg, progress),
        "mujoco": lambda: bench_mujoco(cfg, progress),
        "compile": lambda: bench_compile(cfg, progress),
    }
    t0 = time.perf_counter()
    for key, title in SECTIONS:
        if sections and key not in sections:
            continue
        progress(title)
        results[key] = runners[key]()
    results["total_s"] = time.perf_counter() - t0
    if json_path:
        with open(json_path, "w") as f:
            json.dump(results, f, indent=2, default=json_default)
    return results


def json_default(x):
    """``json.dump`` fallback for numpy and JAX values."""
    if isinstance(x, (np.generic, jax.Array)):
        return np.asarray(x).tolist()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")
