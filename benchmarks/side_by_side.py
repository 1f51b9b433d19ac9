"""This commit against an earlier one, and against MuJoCo, side by side in one run.

The machine's speed moves between runs by more than a code change does, so one run of each
says little. This alternates them, each figure in a fresh process: per round the batched fast
engine (``bench.batch_rows``: B = 1,024 over 2 XLA:CPU devices, 200 steps, float64, each
checkout's own command-line set-up, ``cli.configure_jax``, as its ``jaxbiman sweep`` runs a
batch) and one reference rollout of the paper's hybrid scenario (``evaluate``, 4,800 steps, one
device) and the forward-mode derivative of its position error along the vibration's amplitude
(``jb.boundary`` runs the margin's so; the earlier commit has no margin) on the earlier commit
(a ``git worktree``) and on this checkout, then MuJoCo's rows
(``mujoco_rows``, 1,024 x 1,000 steps, 1 and 2 threads) on this checkout.

    python benchmarks/side_by_side.py REV [--rounds 2] [--json benchmarks/side_by_side.json]
    python benchmarks/side_by_side.py --render    # the Markdown again, from the stored JSON

Writes the JSON (every reading, the machine, the versions and both commits), its Markdown
table (``jaxbiman.bench.tables.format_side_by_side``) beside it, and that table into
docs/PERFORMANCE.md between its ``side-by-side`` markers (that last only for the default
``--json``, the run the page cites).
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
BATCH = ("import json\nfrom jaxbiman.cli import configure_jax\n"
         "try:\n    configure_jax(2, None, multi_output=True)\n"  # as `jaxbiman sweep` runs
         "except TypeError:\n    configure_jax(2, None)\n"  # a checkout before that option
         "from jaxbiman import bench\n"
         "rows = bench.batch_rows([1024], 200, 'fast', 'float64', 5, 20.0)\n"
         "print('JSON' + json.dumps(rows))\n")
MUJOCO = ("import json, jax\njax.config.update('jax_enable_x64', True)\n"
          "from jaxbiman.bench.sections import paper\n"
          "from jaxbiman.bench.mujoco_adapter import mujoco_rows\n"
          "m = mujoco_rows(paper(), 1024, 1000, threads=(1, 2), repeats=3)\n"
          "print('JSON' + json.dumps({r['path'] + ', ' + str(r['threads']) + ' thread(s)': "
          "r['steps_per_s'] for r in m['rows']}))\n")


def run(code: str, path: pathlib.Path):
    """``code`` in a fresh Python importing jaxbiman from ``path``; its JSON line, decoded."""
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env["PYTHONPATH"] = str(path)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         cwd=path)
    for line in res.stdout.splitlines():
        if line.startswith("JSON"):
            return json.loads(line[4:])
    raise RuntimeError((res.stderr.strip().splitlines() or ["failed"])[-1])


#: the tail of ROLLOUT and TANGENT: compile ``fn`` on ``sc``, time it, print the JSON line.
TIMED = ("compiled, c = compile_timed(fn, sc)\n"
         "t = timeit(compiled, sc, repeats=5, budget_s=10.0)\n"
         "print('JSON' + json.dumps({'compile_s': c, 'median_s': t['median_s'], "
         "'steps_per_s': sc.n_steps * sc.substeps / t['median_s']}))\n")
ROLLOUT = ("import json, jax\njax.config.update('jax_enable_x64', True)\n"
           "import jaxbiman as jb\n"
           "from jaxbiman.bench.timing import compile_timed, timeit\n"
           "sc = jb.paper_scenario('hybrid_external')\n"
           "fn = jax.jit(lambda s: jb.evaluate(s, engine='reference'))\n"
           + TIMED)
TANGENT = ("import json, jax, jax.numpy as jnp\njax.config.update('jax_enable_x64', True)\n"
           "import jaxbiman as jb\n"
           "from jaxbiman.bench.timing import compile_timed, timeit\n"
           "sc = jb.paper_scenario('hybrid_external')\n"
           "error = lambda s, a: jb.evaluate(s.replace(vibration__amplitude=a), "
           "engine='reference').rms_position_error_m.sum()\n"
           "fn = jax.jit(lambda s: jax.jvp(lambda a: error(s, a), (s.vibration.amplitude,), "
           "(jnp.ones(()),)))\n"
           + TIMED)
OPTIONS = {"batch": 1024, "batch_steps": 200, "devices": 2, "rollout_steps": 4800,
           "mujoco_batch": 1024, "mujoco_steps": 1000, "dtype": "float64"}
PERFORMANCE = ROOT / "docs" / "PERFORMANCE.md"
MARKERS = ("<!-- side-by-side: begin (written by benchmarks/side_by_side.py) -->",
           "<!-- side-by-side: end -->")


def render(doc: dict, json_path: pathlib.Path) -> str:
    """Write the Markdown beside the JSON and into docs/PERFORMANCE.md; return it."""
    sys.path.insert(0, str(ROOT))
    from jaxbiman.bench.tables import format_side_by_side

    try:
        source = json_path.resolve().relative_to(ROOT).as_posix()
    except ValueError:
        source = str(json_path)
    text = format_side_by_side(doc, source)
    json_path.with_suffix(".md").write_text("# This commit, an earlier one and MuJoCo, side by "
                                            "side\n\n" + text)
    page = PERFORMANCE.read_text()
    if MARKERS[0] in page and source == "benchmarks/side_by_side.json":  # the page's own run
        before, rest = page.split(MARKERS[0], 1)
        after = rest.split(MARKERS[1], 1)[1]
        PERFORMANCE.write_text(f"{before}{MARKERS[0]}\n{text}{MARKERS[1]}{after}")
    return text


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("rev", nargs="?", help="the earlier commit")
    p.add_argument("--rounds", type=int, default=2)
    p.add_argument("--json", default=str(ROOT / "benchmarks" / "side_by_side.json"))
    p.add_argument("--render", action="store_true",
                   help="only render the Markdown from the stored JSON")
    a = p.parse_args(argv)
    json_path = pathlib.Path(a.json)
    if a.render:
        print(render(json.loads(json_path.read_text()), json_path))
        return
    if not a.rev:
        p.error("REV is required unless --render")
    env = run("import json\nfrom jaxbiman.bench.timing import environment\n"
              "print('JSON' + json.dumps(environment()))\n", ROOT)
    full = subprocess.run(["git", "-C", str(ROOT), "rev-parse", a.rev], check=True,
                          capture_output=True, text=True).stdout.strip()
    doc = {"environment": env, "rev": {"name": a.rev, "commit": full}, "options": OPTIONS,
           "rounds": []}
    with tempfile.TemporaryDirectory() as tmp:
        old = pathlib.Path(tmp) / "old"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "-q", "--detach", str(old),
                        a.rev], check=True)
        try:
            for k in range(a.rounds):
                row = {}
                for side, path in (("rev", old), ("this", ROOT)):
                    batched, one = run(BATCH, path)[0], run(ROLLOUT, path)
                    tangent = run(TANGENT, path)
                    row[side] = {"batched": {key: batched[key] for key in
                                             ("compile_s", "median_s", "steps_per_s")},
                                 "rollout": one, "tangent": tangent}
                    print(f"round {k}, {side}: batched {batched['steps_per_s']:,.0f} two-arm "
                          f"steps/s (compile {batched['compile_s']:.1f} s), one rollout "
                          f"{one['steps_per_s']:,.0f} (compile {one['compile_s']:.1f} s), its "
                          f"tangent {tangent['steps_per_s']:,.0f} (compile "
                          f"{tangent['compile_s']:.1f} s)", flush=True)
                row["mujoco"] = run(MUJOCO, ROOT)
                print(f"round {k}, MuJoCo: " + ", ".join(
                    f"{name} {v:,.0f}" for name, v in row["mujoco"].items()), flush=True)
                doc["rounds"].append(row)
                json_path.write_text(json.dumps(doc, indent=1))  # a round is never lost
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(old)],
                           check=False)
    print(render(doc, json_path))


if __name__ == "__main__":
    main()
