"""The batched fast engine of an earlier commit and of this checkout, side by side.

The machine's speed moves between runs by more than a code change does, so one run of each says
little. This alternates them: each round runs ``bench.batch_rows`` (B = 1,024 over 2 XLA:CPU
devices, 200 steps, float64, each checkout's own command-line set-up, ``cli.configure_jax``,
as its ``jaxbiman sweep`` runs a batch) in a fresh process on the earlier
commit (a ``git worktree``) and then on this checkout, and MuJoCo's rows
(``mujoco_rows``, 1,024 x 1,000 steps, 1 and 2 threads) in a third, and prints one line each.

    python benchmarks/side_by_side.py REV [--rounds 2]

The rounds in docs/PERFORMANCE.md ("The batched step's traffic") were measured by this loop
against 41c22b3.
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


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("rev", help="the earlier commit")
    p.add_argument("--rounds", type=int, default=2)
    a = p.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        old = pathlib.Path(tmp) / "old"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "-q", "--detach", str(old),
                        a.rev], check=True)
        try:
            for k in range(a.rounds):
                for label, path in ((a.rev, old), ("this checkout", ROOT)):
                    row = run(BATCH, path)[0]
                    print(f"round {k}, {label}: {row['steps_per_s']:,.0f} two-arm steps/s "
                          f"(compile {row['compile_s']:.1f} s)", flush=True)
                rates = run(MUJOCO, ROOT)
                print(f"round {k}, MuJoCo: " + ", ".join(f"{name} {v:,.0f}"
                                                          for name, v in rates.items()),
                      flush=True)
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(old)],
                           check=False)


if __name__ == "__main__":
    main()
