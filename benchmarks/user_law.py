"""A user's own adaptive law on the batched engine, beside the paper's law, in one run.

The law is the error-scheduled impedance of ``tests/test_extending.py`` (defined there, outside
the package; docs/EXTENDING.md). Prints a Markdown table: compile and run time of
``jax.vmap(evaluate)`` on the fast engine at B conditions (vibration amplitude over [0, 20] N,
200 control steps), and two-arm steps/s, for the paper's task_space study and for the same
study with the user's law in task space.

    python benchmarks/user_law.py [--batch 1024] [--repeats 5]
"""

from __future__ import annotations

import argparse
import importlib.util
import pathlib
import platform
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import jaxbiman as jb  # noqa: E402
from jaxbiman import sweep  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _user_law():
    spec = importlib.util.spec_from_file_location("test_extending",
                                                  ROOT / "tests" / "test_extending.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.ScheduledImpedance


def _time(sc, batch, steps, repeats):
    amps = np.linspace(0.0, 20.0, batch)
    batched, axes = sweep.batched_scenario(sc.replace(n_steps=steps),
                                           {"vibration.amplitude": amps})
    fn = jax.jit(jax.vmap(lambda s: jb.evaluate(s, engine="fast"), in_axes=(axes,)))
    t0 = time.perf_counter()
    compiled = fn.lower(batched).compile()
    compile_s = time.perf_counter() - t0
    jax.block_until_ready(compiled(batched))
    runs = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(compiled(batched))
        runs.append(time.perf_counter() - t0)
    run_s = float(np.median(runs))
    return compile_s, run_s, batch * steps / run_s, float(np.mean(out.completed))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=1024)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    law = _user_law()
    base = jb.paper_scenario("task_space")
    k = jnp.array([400.0, 400.0, 400.0, 20.0, 20.0, 20.0])
    d = jnp.array([20.0, 20.0, 20.0, 1.0, 1.0, 1.0])
    cases = {"paper law (AdaptiveLaw, eq. (20))": base,
             "user law (ScheduledImpedance, tests/test_extending.py)":
                 base.replace(controller__task=law(k, d))}
    print(f"{platform.platform()}, {jax.device_count()} device(s), jax {jax.__version__}, "
          f"float64, fast engine, B = {args.batch}, {args.steps} steps, median of "
          f"{args.repeats}\n")
    print("| task-space law | compile | run | two-arm steps/s | completed |")
    print("|---|---|---|---|---|")
    for name, sc in cases.items():
        c, r, rate, done = _time(sc, args.batch, args.steps, args.repeats)
        print(f"| {name} | {c:.1f} s | {r:.3f} s | {rate:,.0f} | {done:.0%} |", flush=True)


if __name__ == "__main__":
    main()
