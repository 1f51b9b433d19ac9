"""What the hardware models cost on the batched engine, beside the paper's ideal loop, in one run.

Prints a Markdown table: compile and run time of ``jax.vmap(evaluate)`` on the fast engine at
B conditions (vibration amplitude over [5, 10] N) x N control steps of the task_space_external
study, and two-arm steps/s, for the paper's loop and with each part of ``jaxbiman.models.hardware``:

    python benchmarks/hardware_cost.py [--batch 128] [--steps 1000] [--repeats 3]

Sensors cost one extra arm pass per period (the physics recomputes the kinematics at the true q,
and one forward kinematics pass gives the true hands' errors); the actuators a torque history of
``buffer`` periods in the state.
"""

from __future__ import annotations

import argparse
import platform
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import jaxbiman as jb  # noqa: E402
from jaxbiman import simulate  # noqa: E402
from jaxbiman.studies.sweep import batched_scenario  # noqa: E402


def variants(base):
    return {
        "paper (ideal loop)": base,
        "actuators: delay 2 ms": base.replace(actuators__delay=0.002),
        "sensors: q noise": base.replace(sensors__noise_q=1e-4),
        "sensors: 4096 counts, filtered differences": base.replace(
            sensors__noise_q=1e-4, sensors__counts_per_rev=4096.0,
            sensors__velocity="difference", sensors__velocity_cutoff=100.0),
        "sensors and actuators": base.replace(sensors__noise_q=1e-4, sensors__noise_qd=1e-3,
                                              actuators__delay=0.002),
    }


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--batch", type=int, default=128)
    p.add_argument("--steps", type=int, default=1000)
    p.add_argument("--repeats", type=int, default=3)
    a = p.parse_args(argv)
    base = jb.paper_scenario("task_space_external", n_steps=a.steps)
    print(f"{platform.processor() or platform.machine()}, {jax.devices()[0].platform}, "
          f"jax {jax.__version__}, B = {a.batch}, {a.steps} steps, float64, best of "
          f"{a.repeats}\n")
    print("| loop | compile (s) | run (s) | two-arm steps/s | vs paper |")
    print("|---|---|---|---|---|")
    first = None
    for name, sc in variants(base).items():
        batched, axes = batched_scenario(sc, {"vibration.amplitude":
                                              np.linspace(5.0, 10.0, a.batch)})
        fn = jax.jit(jax.vmap(lambda s: simulate.evaluate(s, engine="fast"), in_axes=(axes,)))
        t = time.perf_counter()
        compiled = fn.lower(batched).compile()
        compile_s = time.perf_counter() - t
        jax.block_until_ready(compiled(batched))
        runs = []
        for _ in range(a.repeats):
            t = time.perf_counter()
            jax.block_until_ready(compiled(batched))
            runs.append(time.perf_counter() - t)
        rate = a.batch * a.steps / min(runs)
        first = first or rate
        print(f"| {name} | {compile_s:.1f} | {min(runs):.2f} | {rate:,.0f} | "
              f"{rate / first:.2f}x |", flush=True)


if __name__ == "__main__":
    main()
