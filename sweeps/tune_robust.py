"""Robust tuning of the hybrid controller's gains over the paper's disturbance ranges (Sec. V):
gradient descent (Adam through the batched rollouts) against CMA-ES at an equal budget, judged
on held-out conditions, and the error-effort Pareto curve.

Tuned: kappa, the margin L (6), and the task law's Q_F and Q_Kx (6 each): 19 log-gains,
boxed to [1/10, 10] x the paper's. Training: 16 conditions, a Latin hypercube of push
amplitude 10-100 N x push frequency 0.2-10 Hz x vibration amplitude 0-10 N (at 50 Hz), on the
paper's 4.8 s horizon. Held out: 16 other conditions of the same box (seed 1), and 16 harder
ones (push 100-150 N, vibration 10-15 N). Writes tuned.json, tuned_cma.json, heldout.md/json,
cost.png, pareto.png/json and summary.md under --out (about 20 minutes on 2 cores).
"""

import argparse
import json
from pathlib import Path

import jax
import numpy as np

import jaxbiman as jb
from jaxbiman import progress, tuning_study
from jaxbiman.scenarios import get_path

jax.config.update("jax_enable_x64", True)  # the paper's numbers are float64

PATHS = ["controller.kappa", "controller.margin", "controller.task.q_force",
         "controller.task.q_stiffness"]
PAPER_BOX = {"push.amplitude": (10.0, 100.0), "push.frequency": (0.2, 10.0),
             "vibration.amplitude": (0.0, 10.0)}
HARDER_BOX = {"push.amplitude": (100.0, 150.0), "push.frequency": (0.2, 10.0),
              "vibration.amplitude": (10.0, 15.0)}
PARETO_WEIGHTS = (1e-6, 1e-5, 1e-4, 1e-3)  # effort rate ~7e3 /s: 0.007 to 7 in cost


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--out", default=None,
                   help="output folder (default: out/sweeps/tune_robust; with --quick, "
                        "out/sweeps/tune_robust-quick)")
    p.add_argument("--quick", action="store_true", help="0.3 s horizon, 4 conditions, 3 steps")
    p.add_argument("--steps", type=int, default=None, help="gradient updates (default 30)")
    p.add_argument("--lr", type=float, default=0.1,
                   help="peak Adam step on the log-gains (cosine decay to a tenth)")
    p.add_argument("--cma-budget", type=float, default=4.0,
                   help="CMA-ES runs this multiple of the gradient's budget (its cost at the "
                        "equal budget is read off the same run)")
    p.add_argument("--engine", default="reference", choices=["reference", "fast"],
                   help="engine of the gradient's rollouts (fast: 1.4x faster updates at 16 "
                        "conditions, 4x at 64, ~1.5 min to compile; CMA-ES always uses the "
                        "fast one)")
    p.add_argument("--no-pareto", action="store_true", help="skip the Pareto curve")
    a = p.parse_args(argv)
    a.out = a.out or f"out/sweeps/tune_robust{'-quick' if a.quick else ''}"
    n, steps = (4, 3) if a.quick else (16, 30)
    steps = a.steps or steps
    base = jb.paper_scenario("hybrid_external", **({"n_steps": 300} if a.quick else {}))
    bounds = {q: (np.asarray(get_path(base, q)) / 10, np.asarray(get_path(base, q)) * 10)
              for q in PATHS}
    train = jb.sample(PAPER_BOX, n, seed=0)
    heldout = {"paper range (seed 1)": jb.sample(PAPER_BOX, n, seed=1),
               "harder (push 100-150 N, vibration 10-15 N)": jb.sample(HARDER_BOX, n, seed=2)}
    objective = jb.RobustObjective(base, PATHS, train, bounds=bounds, engine=a.engine)
    show = progress.printer()
    study = tuning_study.compare(objective, heldout, steps=steps, learning_rate=a.lr,
                                 cma_budget_factor=a.cma_budget,
                                 population=16, sigma=0.3, cma_engine="fast", progress=show)
    rows = None
    if not a.no_pareto:
        show(f"Pareto: tuning at effort weights {PARETO_WEIGHTS} on {n // 2} training "
             f"conditions")
        half = jb.RobustObjective(base, PATHS, {k: v[: n // 2] for k, v in train.items()},
                                  bounds=bounds)
        rows = tuning_study.pareto(half, PARETO_WEIGHTS, steps=max(steps // 2, 1),
                                   learning_rate=a.lr, progress=show,
                                   conditions=heldout["paper range (seed 1)"])
    show.close()
    written = tuning_study.write_study(a.out, study, pareto_rows=rows)
    summary = tuning_study.format_summary(study, rows)
    (Path(a.out) / "summary.md").write_text(summary)
    print(summary)
    print(json.dumps({"wrote": [str(w) for w in written] + [f"{a.out}/summary.md"]}))


if __name__ == "__main__":
    main()
