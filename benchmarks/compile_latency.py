"""How long a user waits for the first result: compile latency, cold and warm.

Each program in a fresh Python process under the default XLA options, twice: *cold* with an
empty persistent compilation cache (``jb.use_compilation_cache`` on a new folder), then *warm*,
a second fresh process on the same folder (what a notebook re-run or a resumed sweep meets).
For each: tracing and lowering (``jax.jit(fn).lower``), XLA compile (``.compile()``: a load
from the cache when warm), the first result (both, plus the first call), and the size of the
program JAX hands XLA (StableHLO operations of the lowered module). Programs:

* a reference rollout: ``jb.evaluate`` of the paper's hybrid scenario, 4,800 steps;
* a fast sweep: ``vmap(evaluate)`` on the fast engine, B = 1,024 conditions x 200 steps;
* the reference and the fast robust-tuning gradient: ``value_and_grad`` of the
  ``RobustObjective`` over 19 log-gains, B = 8 push conditions x 500 steps;
* the boundary tracer's tangent: ``jax.jvp`` of the failure margin of one reference rollout
  (4,800 steps) along the vibration's amplitude, as ``jb.boundary`` runs it.

Optionally the same on an earlier commit (a ``git worktree``), side by side in the one run.

    python benchmarks/compile_latency.py [REV] [--only NAME ...] [--json F]

Writes ``compile_latency.json`` (every reading, the machine, the commits) and
``compile_latency.md`` beside this file.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import subprocess
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parents[1]

SETUP = r"""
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
        return simulate.evaluate(sc.replace(vibration__amplitude=a), engine="reference").margin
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

PROGRAMS = ("reference rollout", "fast sweep", "reference robust gradient",
            "fast robust gradient", "boundary tangent")


def measure(path: pathlib.Path, program: str, cache: str) -> dict:
    """One fresh process importing jaxbiman from ``path``: the program's readings."""
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS",
                                                            "JAX_COMPILATION_CACHE_DIR")}
    env["PYTHONPATH"] = str(path)
    env["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"
    res = subprocess.run([sys.executable, "-c", SETUP, cache, program], capture_output=True,
                         text=True, env=env, cwd=path)
    for line in res.stdout.splitlines():
        if line.startswith("JSON"):
            return json.loads(line[4:])
    raise RuntimeError((res.stderr.strip().splitlines() or ["failed"])[-1])


def cold_and_warm(path: pathlib.Path, program: str) -> dict:
    with tempfile.TemporaryDirectory(prefix="jaxbiman-latency-") as cache:
        return {"cold": measure(path, program, cache), "warm": measure(path, program, cache)}


def render(doc: dict) -> str:
    from jaxbiman.bench.timing import cpu_model

    env = doc["environment"]
    heads = [("this commit", doc["commit"])] + ([("earlier", doc["earlier"])]
                                                if doc.get("earlier") else [])
    lines = [
        "# Compile latency: the wait for a first result",
        "",
        f"One run of `python benchmarks/compile_latency.py"
        f"{' ' + doc['earlier'] if doc.get('earlier') else ''}` on "
        f"{cpu_model()}, {env['cpus_usable']} cores, {env['time'][:10]}: commit "
        f"{(doc['commit'] or 'unknown')[:7]}{' (with changes)' if doc.get('dirty') else ''}"
        + (f" against {doc['earlier']}" if doc.get("earlier") else "")
        + f"; jax {env['jax']}, float64, default XLA options. Cold: a fresh process with an "
        "empty persistent compilation cache; warm: a second fresh process on that cache. "
        "Seconds; *first result* = tracing and lowering + compile (a cache load when warm) + "
        "the first call. The programs are described in `benchmarks/compile_latency.py`.",
        "",
        "| program | commit | StableHLO ops | cold: trace + lower | cold: compile | cold: first "
        "result | warm: trace + lower | warm: load | warm: first result |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for program in doc["programs"]:
        for label, _ in heads:
            r = doc["readings"][label].get(program)
            if r is None:
                continue
            c, w = r["cold"], r["warm"]
            lines.append(f"| {program} | {label} | {c['stablehlo_ops']:,} | "
                         f"{c['trace_lower_s']:.1f} | {c['compile_s']:.1f} | "
                         f"{c['first_result_s']:.1f} | {w['trace_lower_s']:.1f} | "
                         f"{w['compile_s']:.1f} | {w['first_result_s']:.1f} |")
    return "\n".join(lines) + "\n"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("rev", nargs="?", help="an earlier commit to measure side by side")
    ap.add_argument("--only", action="append", choices=PROGRAMS, help="measure only these")
    ap.add_argument("--json", default=str(ROOT / "benchmarks" / "compile_latency.json"))
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    from jaxbiman.bench import environment

    programs = args.only or list(PROGRAMS)
    env = environment()
    doc = {"environment": env, "commit": env.get("commit"), "dirty": env.get("dirty"),
           "earlier": args.rev, "programs": programs,
           "readings": {"this commit": {}, "earlier": {}}}
    trees = [("this commit", ROOT)]
    worktree = None
    if args.rev:
        worktree = pathlib.Path(tempfile.mkdtemp(prefix="jaxbiman-earlier-"))
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(worktree),
                        args.rev], check=True, capture_output=True)
        trees.append(("earlier", worktree))
    try:
        for program in programs:
            for label, path in trees:
                print(f"{program}, {label} ...", flush=True)
                doc["readings"][label][program] = cold_and_warm(path, program)
                print("  ", json.dumps(doc["readings"][label][program]), flush=True)
    finally:
        if worktree is not None:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force",
                            str(worktree)], capture_output=True)
    out = pathlib.Path(args.json)
    out.write_text(json.dumps(doc, indent=2) + "\n")
    out.with_suffix(".md").write_text(render(doc))
    print(render(doc))


if __name__ == "__main__":
    main()
