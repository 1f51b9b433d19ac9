"""How long a user waits for a first result: compile latency, cold and warm.

Each program runs in a fresh Python process under the default XLA options, twice: *cold* with
an empty persistent compilation cache (``jb.use_compilation_cache`` on a new folder), then
*warm*, a second fresh process on the same folder (what a notebook re-run or a resumed sweep
meets). For each: tracing and lowering (``jax.jit(fn).lower``), XLA's compile (``.compile()``:
a load from the cache when warm), the first result (both, plus the first call), and the size of
the program JAX hands XLA (StableHLO operations of the lowered module). The programs
(:data:`PROGRAMS`):

* ``reference rollout``: ``jb.evaluate`` of the paper's hybrid scenario, 4,800 steps;
* ``fast sweep``: ``vmap(evaluate)`` on the fast engine, B = 1,024 conditions x 200 steps;
* ``reference robust gradient`` and ``fast robust gradient``: ``value_and_grad`` of the
  ``RobustObjective`` over 19 log-gains, B = 8 push conditions x 500 steps;
* ``boundary tangent``: ``jax.jvp`` of the failure margin of one reference rollout (4,800
  steps) along the vibration's amplitude, as ``jb.boundary`` runs it.

The code of a program is a string run with ``python -c`` (:data:`PROGRAM_CODE`), so that
``benchmarks/compile_latency.py`` can run the same programs on an earlier checkout.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile

__all__ = ["PROGRAMS", "QUICK_PROGRAMS", "PROGRAM_CODE", "measure", "cold_and_warm",
           "bench_compile"]

#: the programs measured, in order.
PROGRAMS = ("reference rollout", "fast sweep", "reference robust gradient",
            "fast robust gradient", "boundary tangent")
#: those of ``jaxbiman bench --quick`` (the fast engine's take minutes cold).
QUICK_PROGRAMS = ("reference rollout", "boundary tangent")

#: run as ``python -c PROGRAM_CODE CACHE_DIR PROGRAM``; prints one ``JSON{...}`` line.
PROGRAM_CODE = r"""
import json, re, sys, time
import jax
import numpy as np
jax.config.update("jax_enable_x64", True)
import jaxbiman as jb
from jaxbiman import simulate, sweep, tuning
jb.use_compilation_cache(sys.argv[1])
ROBUST = ["controller.kappa", "controller.margin", "controller.task.q_force",
          "controller.task.q_stiffness"]

def reference_rollout():
    sc = jb.paper_scenario("hybrid_external")
    return (lambda s: simulate.evaluate(s, engine="reference")), (sc,)

def fast_sweep():
    sc = jb.paper_scenario("hybrid_external", n_steps=200)
    amps = np.linspace(0.0, 40.0, 1024)
    batched, axes = sweep.batched_scenario(sc, {"vibration.amplitude": amps})
    return jax.vmap(lambda s: simulate.evaluate(s, engine="fast"), in_axes=(axes,)), (batched,)

def robust_gradient(engine):
    sc = jb.paper_scenario("hybrid_external", n_steps=500)
    train = jb.sample({"push.amplitude": (10.0, 100.0), "push.frequency": (0.2, 5.0)}, 8,
                      seed=0)
    obj = tuning.RobustObjective(sc, ROBUST, train, engine=engine)
    return jax.value_and_grad(obj), (obj.theta0(),)

def boundary_tangent():
    sc = jb.paper_scenario("hybrid_external")
    def margin(a):
        run = simulate.evaluate(sc.replace(vibration__amplitude=a), engine="reference")
        return run.failure_margin
    a = jax.numpy.asarray(10.0)
    return (lambda a: jax.jvp(margin, (a,), (jax.numpy.ones_like(a),))), (a,)

PROGRAMS = {"reference rollout": reference_rollout, "fast sweep": fast_sweep,
            "reference robust gradient": lambda: robust_gradient("reference"),
            "fast robust gradient": lambda: robust_gradient("fast"),
            "boundary tangent": boundary_tangent}
fn, args = PROGRAMS[sys.argv[2]]()
t0 = time.perf_counter()
lowered = jax.jit(fn).lower(*args)
t1 = time.perf_counter()
compiled = lowered.compile()
t2 = time.perf_counter()
jax.block_until_ready(compiled(*args))
t3 = time.perf_counter()
ops = len(re.findall(r"\bstablehlo\.\w+", lowered.as_text()))
print("JSON" + json.dumps({"trace_lower_s": t1 - t0, "compile_s": t2 - t1,
                           "first_result_s": t3 - t0, "stablehlo_ops": ops}))
"""


def measure(program: str, cache: str, path=None) -> dict:
    """One fresh process (importing jaxbiman from ``path`` if given, else as installed): the
    readings of ``program`` (one of :data:`PROGRAMS`) with the persistent cache ``cache``."""
    if program not in PROGRAMS:
        raise ValueError(f"compile latency: unknown program {program!r}; allowed {PROGRAMS}")
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS",
                                                            "JAX_COMPILATION_CACHE_DIR")}
    if path is not None:
        env["PYTHONPATH"] = str(path)
    env["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"
    res = subprocess.run([sys.executable, "-c", PROGRAM_CODE, cache, program],
                         capture_output=True, text=True, env=env, cwd=path)
    for line in res.stdout.splitlines():
        if line.startswith("JSON"):
            return json.loads(line[4:])
    raise RuntimeError((res.stderr.strip().splitlines() or ["failed"])[-1])


def cold_and_warm(program: str, path=None) -> dict:
    """``{"cold": ..., "warm": ...}`` readings of ``program`` on a new cache folder."""
    with tempfile.TemporaryDirectory(prefix="jaxbiman-latency-") as cache:
        return {"cold": measure(program, cache, path), "warm": measure(program, cache, path)}


def bench_compile(cfg, progress) -> dict:
    """The bench's compile-latency section: ``cfg.latency_programs``, cold and warm."""
    readings = {}
    for program in cfg.latency_programs:
        progress(f"  {program}: cold, then warm (fresh processes)")
        try:
            readings[program] = cold_and_warm(program)
        except RuntimeError as err:
            readings[program] = {"error": str(err)}
    return {"programs": list(cfg.latency_programs), "readings": readings}
