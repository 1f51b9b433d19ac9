"""What the test suite's compile options (tests/conftest.py's TEST_XLA_FLAGS) buy and cost.

Each option set in its own fresh process (XLA_FLAGS is read when JAX starts), one run:
compile time of three programs the tests build (the reference engine's robust gradient as
test_tuning.py sets it up, the fast engine's batched evaluate, a 4,800-step reference rollout)
and the run time of that rollout, with the largest relative difference of their values from the
default options'. Writes test_options.json and test_options.md beside this file:

    python benchmarks/test_options.py
"""

from __future__ import annotations

import json
import os
import platform
import re
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
# read, not imported: importing the tests' conftest would start JAX with its settings
TEST_XLA_FLAGS = re.search(r'^TEST_XLA_FLAGS = "(.*)"$',
                           (ROOT / "tests" / "conftest.py").read_text(), re.M).group(1)

OPTIONS = {"default": "", "tests' options": TEST_XLA_FLAGS}

MEASURE = r"""
import json, time
import jax, numpy as np
jax.config.update("jax_enable_x64", True)
import jaxbiman as jb
from jaxbiman import simulate, sweep, tuning

def compile_timed(fn, *args):
    t0 = time.perf_counter()
    compiled = jax.jit(fn).lower(*args).compile()
    return compiled, time.perf_counter() - t0

out, values = {}, {}
base = jb.paper_scenario("hybrid_external", n_steps=60)
train = jb.sample({"push.amplitude": (10.0, 100.0), "push.frequency": (0.2, 5.0)}, 3, seed=0)
obj = tuning.RobustObjective(base, ["controller.kappa", "controller.margin"], train, cvar=0.5,
                             engine="reference")
theta = obj.theta0()
c, out["reference robust gradient: compile (s)"] = compile_timed(jax.value_and_grad(obj), theta)
value, grad = c(theta)
values["gradient"] = [float(value)] + [float(x) for g in grad.values()
                                       for x in np.ravel(np.asarray(g))]
sc = jb.paper_scenario("hybrid_external", n_steps=100)
batched, axes = sweep.batched_scenario(sc, {"vibration.amplitude": np.array([0.0, 10.0, 40.0])})
fast = jax.vmap(lambda s: simulate.evaluate(s, engine="fast"), in_axes=(axes,))
c, out["fast batched evaluate (3 x 100 steps): compile (s)"] = compile_timed(fast, batched)
values["fast"] = np.ravel(np.asarray(c(batched).rms_tracking_error)).tolist()
full = jb.paper_scenario("hybrid_external")
c, out["reference rollout (4,800 steps): compile (s)"] = compile_timed(
    lambda s: simulate.evaluate(s, engine="reference"), full)
c(full).effort.block_until_ready()
t0 = time.perf_counter()
s = c(full)
s.effort.block_until_ready()
out["reference rollout (4,800 steps): run (s)"] = time.perf_counter() - t0
values["rollout"] = np.ravel(np.asarray(s.rms_tracking_error)).tolist()
print("JSON" + json.dumps({"times": out, "values": values}))
"""


def measure(flags: str) -> dict:
    env = dict(os.environ, XLA_FLAGS=flags)
    env.pop("JAX_COMPILATION_CACHE_DIR", None)  # every program compiled, none loaded
    res = subprocess.run([sys.executable, "-c", MEASURE], env=env, capture_output=True,
                         text=True, check=True)
    line = next(x for x in res.stdout.splitlines() if x.startswith("JSON"))
    return json.loads(line[4:])


def main() -> None:
    runs = {name: measure(flags) for name, flags in OPTIONS.items()}
    ref = runs["default"]["values"]
    for run in runs.values():
        run["max_relative_difference"] = max(
            abs(a - b) / max(abs(b), 1e-300) for key in ref
            for a, b in zip(run["values"][key], ref[key], strict=True))
    from jaxbiman.bench.timing import cpu_model, source

    doc = {"machine": {"cpu": cpu_model(), "cores": os.cpu_count(),
                       "python": platform.python_version()},
           **source(), "options": OPTIONS, "runs": runs}
    (HERE / "test_options.json").write_text(json.dumps(doc, indent=1) + "\n")
    rows = list(runs["default"]["times"])
    lines = [f"# The tests' compile options against the default ({doc['machine']['cpu']}, "
             f"{doc['machine']['cores']} cores, commit {doc['commit']}"
             f"{', dirty' if doc['dirty'] else ''})", "",
             "`python benchmarks/test_options.py`: each option set in a fresh process, no "
             "persistent cache.", "",
             "| | " + " | ".join(OPTIONS) + " |", "|---|" + "---|" * len(OPTIONS)]
    for row in rows:
        lines.append(f"| {row} | " + " | ".join(f"{runs[n]['times'][row]:.2f}"
                                               for n in OPTIONS) + " |")
    lines.append("| largest relative difference of the values from the default's | "
                 + " | ".join(f"{runs[n]['max_relative_difference']:.1e}" for n in OPTIONS)
                 + " |")
    lines += ["", "The tests' options: `" + TEST_XLA_FLAGS + "`."]
    (HERE / "test_options.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
