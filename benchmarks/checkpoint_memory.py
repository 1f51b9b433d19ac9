"""The robust tuning update's memory, checkpointed per step against per segment of k steps.

``value_and_grad`` of the ``RobustObjective`` of ``sweeps/tune_robust.py``'s gains (19
log-gains) over B push conditions on the paper horizon (4,800 steps), compiled (not run) with
``checkpoint=True`` (one carry per step kept for the backward pass) and ``checkpoint=k`` (one per
segment of k steps, ``simulate.evaluate``), on each engine: XLA's planned temporary memory and
the compile time. Each program in a fresh process.

    python benchmarks/checkpoint_memory.py [--batch 256] [--every 70] [--engines reference fast]

Writes ``checkpoint_memory.json`` and ``checkpoint_memory.md`` beside this file.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
CODE = r"""
import json, sys, time
import jax
jax.config.update("jax_enable_x64", True)
import jaxbiman as jb
from jaxbiman import tuning
engine, batch, every = sys.argv[1], int(sys.argv[2]), sys.argv[3]
every = True if every == "step" else int(every)
sc = jb.paper_scenario("hybrid_external")
train = jb.sample({"push.amplitude": (10.0, 100.0), "push.frequency": (0.2, 10.0)}, batch,
                  seed=0)
paths = ("controller.kappa", "controller.margin", "controller.task.q_force",
         "controller.task.q_stiffness")
obj = tuning.RobustObjective(sc, paths, train, engine=engine, checkpoint=every)
theta = obj.theta0()
t0 = time.perf_counter()
compiled = jax.jit(jax.value_and_grad(obj)).lower(theta).compile()
m = compiled.memory_analysis()
print("JSON" + json.dumps({"compile_s": time.perf_counter() - t0,
                           "temp_bytes": m.temp_size_in_bytes,
                           "argument_bytes": m.argument_size_in_bytes}))
"""


def measure(engine: str, batch: int, every) -> dict:
    res = subprocess.run([sys.executable, "-c", CODE, engine, str(batch), str(every)],
                         capture_output=True, text=True, cwd=ROOT)
    for line in res.stdout.splitlines():
        if line.startswith("JSON"):
            return json.loads(line[4:])
    return {"error": (res.stderr.strip().splitlines() or ["failed"])[-1]}


def render(doc: dict) -> str:
    env = doc["environment"]
    lines = ["# The robust update's memory: checkpoints per step and per segment", "",
             f"One run of `python benchmarks/checkpoint_memory.py --batch {doc['batch']} "
             f"--every {doc['every']}` on {env['processor'] or 'this CPU'}, "
             f"{env['cpus_usable']} cores, {env['time'][:10]}, commit "
             f"{(env.get('commit') or 'unknown')[:7]}"
             f"{' with changes (the ones committed with this file)' if env.get('dirty') else ''};"
             f" jax {env['jax']}, float64: "
             f"`value_and_grad` of the robust objective (19 log-gains, {doc['batch']} push "
             "conditions x 4,800 steps), compiled, not run; XLA's planned temporary memory.",
             "", "| engine | checkpoint | temporary memory | compile |", "|---|---|---|---|"]
    for row in doc["rows"]:
        if "error" in row:
            lines.append(f"| {row['engine']} | {row['checkpoint']} | {row['error']} | |")
            continue
        lines.append(f"| {row['engine']} | {row['checkpoint']} | "
                     f"{row['temp_bytes'] / 2**20:,.0f} MiB | {row['compile_s']:.1f} s |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--every", type=int, default=70)
    ap.add_argument("--engines", nargs="+", default=["reference", "fast"])
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    from jaxbiman.bench import environment

    rows = []
    for engine in args.engines:
        for every in ("step", args.every):
            label = "per step" if every == "step" else f"per {every} steps"
            print(f"{engine}, {label} ...", flush=True)
            rows.append({"engine": engine, "checkpoint": label,
                         **measure(engine, args.batch, every)})
            print("  ", rows[-1], flush=True)
    doc = {"environment": environment(), "batch": args.batch, "every": args.every,
           "rows": rows}
    out = ROOT / "benchmarks" / "checkpoint_memory.json"
    out.write_text(json.dumps(doc, indent=2) + "\n")
    out.with_suffix(".md").write_text(render(doc))
    print(render(doc))


if __name__ == "__main__":
    main()
