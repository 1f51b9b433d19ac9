"""Robust tuning of the hybrid controller's gains over the paper's disturbance ranges (Sec. V):
gradient descent (Adam through the batched rollouts) against CMA-ES, judged on a tracking error
that no gain can redefine, with spreads over training draws and seeds.

Tuned: kappa, the margin L (6), and the task law's Q_F and Q_Kx (6 each): 19 log-gains, boxed
to [1/10, 10] x the paper's (and, in the last stage, [1/100, 100]). Cost: robust_cost, the RMS
pose error in mm (position, and orientation at 0.1 m/rad; kappa-free) + 1e-4 x effort rate +
barriers on the limits + a failure penalty. Training: 3 draws of 16 conditions (Latin
hypercubes of push amplitude 10-100 N x push frequency 0.2-10 Hz x vibration amplitude 0-10 N at
50 Hz, seeds 0-2) on the paper's 4.8 s horizon. Held out: a fresh draw of the paper range (32
conditions, seed 100) and a box beyond it in push amplitude and frequency, vibration amplitude
and frequency and the ball's mass and stiffness (32 conditions, seed 101).

Stages (each saved to --out as NAME.json when it finishes; a re-run loads the finished ones):
  steps               step sizes on training draw 0 alone, at the gradient's budget: Adam's
                      peak learning rate (0.03, 0.1, 0.3, 1.0) and CMA-ES's sigma (0.1, 0.3,
                      1.0 x 3 seeds), each method's best training cost deciding
  steps_reject        the same for Adam with step rejection (an iterate 5 % above the run's
                      best is undone and the step halved)
  gradient_check      autodiff slope against central differences along the descent direction
                      over the 4.8 s horizon, and the cost profile along it (paper gains)
  main                3 draws x 3 seeds per method, Adam and CMA-ES at an equal budget, each
                      tuned gain set judged on both held-out sets
  gradient_check_tuned  the gradient check at Adam's tuned gains (draw 0, seed 0)
  cliff               what each training condition of draw 0 does along that direction (t = 0,
                      0.4, 0.45, 0.5, 0.6, 0.8): failure, effort rate, pose error, margin
  main_reject         Adam with step rejection on the same draws, seeds and budget
  wide                Adam with step rejection and CMA-ES with the gains boxed to [1/100, 100]
                      (3 draws x --wide-seeds)
  steps_capped        the step sizes again on the capped cost below (training draw 0): Adam
                      with step rejection at 0.1, 0.3, 1.0, CMA-ES's sigma 0.1, 0.3, 1.0
  capped              effort as a constraint: each training condition's effort rate capped at
                      2 x the paper gains' (a barrier, no effort weight), training draws of 8
                      paper-range and 8 beyond-the-box conditions; Adam with step rejection,
                      CMA-ES and Adam then CMA-ES (a third of the budget, then sigma 0.3 from
                      the gradient's best), 3 draws x 3 seeds, judged at 1/3, 2/3 and all of
                      the budget
  capped_linesearch   the same draws, seeds, starts and budget for two line searches (optax):
                      Adam's direction with backtracking (steps up to the chosen peak step),
                      L-BFGS with the zoom search (steps up to 1), every trial counted
  gradient_check_capped, gradient_check_capped_tuned
                      the gradient check of the capped cost (41-point profile) at the paper
                      gains and at Adam's capped-study gains (draw 0, seed 0)
  gradient_check_capped_fine
                      the paper gains' profile again on its steepest stretch, t = 0.15-0.45,
                      at 0.0025 spacing
  pareto_capped       the error-effort front: CMA-ES and the hybrid (draw 0, seed 0) at effort
                      caps of 1.25, 1.5, 2, 3 and 5 x the paper gains'
Writes those JSON files, main.md, wide.md, capped.md, pareto_capped.md, runs_main.png,
runs_wide.png, runs_capped.png, capped_budget.png, pareto_capped_0/1.png, profiles.png and
summary.md (about 70 minutes on 2 cores for the stages up to wide, about 90 minutes for the
capped ones but capped_linesearch, which alone takes an hour or more: L-BFGS's zoom search
spends up to 8 gradients an update; --quick: a 0.3 s horizon, 4 conditions, 3 updates).
"""

import argparse
import dataclasses
import json
from pathlib import Path

import jax
import numpy as np

import jaxbiman as jb
from jaxbiman import cmaes, plots, progress, tuning_study
from jaxbiman.engine.scenarios import get_path

jax.config.update("jax_enable_x64", True)  # the paper's numbers are float64
# the stages compile the same batched programs again (one per draw set and box): the
# persistent cache turns the repeats into loads
jb.use_compilation_cache()

PATHS = ["controller.kappa", "controller.margin", "controller.task.q_force",
         "controller.task.q_stiffness"]
PAPER_BOX = {"push.amplitude": (10.0, 100.0), "push.frequency": (0.2, 10.0),
             "vibration.amplitude": (0.0, 10.0)}
#: beyond the training box in every kind of parameter: push amplitude and frequency, vibration
#: amplitude and frequency, and the ball's mass and stiffness (paper defaults 1 kg, 1000 N/m)
BEYOND_BOX = {"push.amplitude": (100.0, 150.0), "push.frequency": (10.0, 15.0),
              "vibration.amplitude": (10.0, 15.0), "vibration.frequency": (20.0, 100.0),
              "ball.mass": (0.5, 2.0), "ball.stiffness": (500.0, 2000.0)}
LEARNING_RATES = (0.03, 0.1, 0.3, 1.0)
SIGMAS = (0.1, 0.3, 1.0)
SEEDS = (0, 1, 2)
#: an iterate this much costlier than the run's best is rejected (Adam + step rejection)
REJECT = 0.05
#: the capped study: effort at most this multiple of the paper gains' on every training
#: condition (a barrier, no effort weight), training draws covering both held-out boxes
EFFORT_LIMIT = 2.0
#: fractions of the full budget each capped run is judged at
FRACTIONS = (1 / 3, 2 / 3, 1.0)
#: gradient then CMA-ES: the gradient's share of the budget, CMA-ES's initial step after it
HYBRID = {"gradient_fraction": 1 / 3, "sigma": 0.3}
PARETO_LIMITS = (1.25, 1.5, 2.0, 3.0, 5.0)
CAPPED_LABELS = {"gradient": "Adam + step rejection", "cma-es": "CMA-ES",
                 "hybrid": "Adam, then CMA-ES", "backtracking": "Adam + backtracking",
                 "lbfgs": "L-BFGS"}

#: L-BFGS's step cap in the capped study (log-units); Adam + backtracking's is the chosen peak
#: step of Adam with step rejection
LBFGS_MAX_STEP = 1.0
STAGES = ("steps", "steps_reject", "gradient_check", "main", "gradient_check_tuned", "cliff",
          "main_reject", "wide", "steps_capped", "capped", "capped_linesearch",
          "gradient_check_capped", "gradient_check_capped_fine", "gradient_check_capped_tuned",
          "pareto_capped")


def _json_default(x):
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, (np.ndarray, jax.Array)):
        return np.asarray(x).tolist()
    raise TypeError(type(x))


def _stage(out: Path, name: str, run, show):
    """Load ``out/name.json`` if a previous run finished this stage, else compute and save it."""
    path = out / f"{name}.json"
    if path.exists():
        show(f"stage {name}: loaded from {path}")
        return json.loads(path.read_text())
    result = run()
    path.write_text(json.dumps(result, indent=1, default=_json_default))
    return result


def _study(objective, draws, heldout, a, lr, sigma, show, **options):
    study = tuning_study.replicate(objective, draws, heldout, seeds=SEEDS[: a.seeds],
                                   steps=a.steps, learning_rate=lr, sigma=sigma,
                                   progress=show, **options)
    return {k: v for k, v in study.items() if k != "results"}


def _load(out: Path, name: str):
    """A finished stage's JSON, or None."""
    path = out / f"{name}.json"
    return json.loads(path.read_text()) if path.exists() else None


def _on_bounds(study: dict, base, factor: float) -> dict:
    """Each run with ``on_bounds``: how many of its tuned log-gains sit on the box (within
    1e-6 in log space) of [1/factor, factor] x the paper's."""
    for r in study["runs"]:
        logs = [np.abs(np.log(np.asarray(v, float) / np.asarray(get_path(base, q))))
                for q, v in r["gains"].items()]
        r["on_bounds"] = int(sum(np.sum(x > np.log(factor) - 1e-6) for x in logs))
    return study


def _write(out: Path, name: str, study: dict, title: str) -> list:
    (out / f"{name}.md").write_text(tuning_study.format_replicated(study, title))
    full = [r for r in study["runs"] if r.get("fraction", 1.0) == 1.0]
    fig = plots.fig_tuning_runs(full, study["settings"]["budget"], title)
    fig.savefig(out / f"runs_{name}.png", dpi=110)
    plots.plt.close(fig)
    return [out / f"{name}.md", out / f"runs_{name}.png"]


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default=None,
                   help="output folder (default: out/sweeps/tune_robust; with --quick, "
                        "out/sweeps/tune_robust-quick)")
    p.add_argument("--quick", action="store_true", help="0.3 s horizon, 4 conditions, 3 updates")
    p.add_argument("--steps", type=int, default=None, help="gradient updates (default 30)")
    p.add_argument("--seeds", type=int, default=3, choices=[1, 2, 3],
                   help="seeds per training draw and method")
    p.add_argument("--wide-seeds", type=int, default=1, choices=[1, 2, 3],
                   help="seeds per training draw and method in the wide-box stage")
    p.add_argument("--stages", default=",".join(STAGES),
                   help=f"comma-separated stages to run, of {', '.join(STAGES)}")
    a = p.parse_args(argv)
    a.out = a.out or f"out/sweeps/tune_robust{'-quick' if a.quick else ''}"
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    n, n_held, steps = (4, 4, 3) if a.quick else (16, 32, 30)
    a.steps = a.steps or steps
    stages = set(a.stages.split(","))
    base = jb.paper_scenario("hybrid_external", **({"n_steps": 300} if a.quick else {}))

    def box(factor):
        return {q: (np.asarray(get_path(base, q)) / factor,
                    np.asarray(get_path(base, q)) * factor) for q in PATHS}

    draws = [jb.sample(PAPER_BOX, n, seed=s) for s in range(3)]
    heldout = {"paper range (fresh draw)": jb.sample(PAPER_BOX, n_held, seed=100),
               "beyond the box": jb.sample(BEYOND_BOX, n_held, seed=101)}
    objective = jb.RobustObjective(base, PATHS, draws[0], bounds=box(10), engine="fast")
    reference = dataclasses.replace(objective, engine="reference")
    show = progress.printer()
    written = []
    seeds = SEEDS[: a.seeds]

    def stage(name, run):
        if name not in stages and not (out / f"{name}.json").exists():
            return None
        written.append(out / f"{name}.json")
        return _stage(out, name, run, show)

    steps_doc = stage("steps", lambda: tuning_study.step_sizes(
        objective, draws[0], learning_rates=LEARNING_RATES, sigmas=SIGMAS, seeds=seeds,
        steps=a.steps, progress=show))
    lr, sigma = ((steps_doc["best_learning_rate"], steps_doc["best_sigma"]) if steps_doc
                 else (0.1, 0.3))
    reject_doc = stage("steps_reject", lambda: tuning_study.step_sizes(
        objective, draws[0], learning_rates=LEARNING_RATES, steps=a.steps, reject=REJECT,
        progress=show))
    lr_reject = reject_doc["best_learning_rate"] if reject_doc else lr
    show(f"step sizes: Adam {lr:g}, Adam with step rejection {lr_reject:g}, CMA-ES sigma "
         f"{sigma:g}")
    stage("gradient_check", lambda: tuning_study.gradient_check(reference))
    main_doc = stage("main", lambda: _study(objective, draws, heldout, a, lr, sigma, show))
    if main_doc:
        run = next(r for r in main_doc["runs"] if r["method"] == "gradient")
        tuned = {q: np.log(np.asarray(v, float)) for q, v in run["gains"].items()}
        stage("gradient_check_tuned", lambda: tuning_study.gradient_check(reference, tuned))
        stage("cliff", lambda: tuning_study.descent_conditions(reference, tuned))
        rejecting = stage("main_reject", lambda: _study(
            objective, draws, heldout, a, lr_reject, sigma, show, reject=REJECT, cma=False,
            backward_cost=main_doc["settings"]["backward_cost"]))
        parts = [(main_doc, {"gradient": "Adam", "cma-es": "CMA-ES"})]
        if rejecting:
            parts.append((rejecting, {"gradient": "Adam + step rejection"}))
        written += _write(out, "main", _on_bounds(tuning_study.merge_studies(parts), base, 10),
                          "gains boxed to [1/10, 10] x the paper's")
    # the capped study: train on both boxes, effort a constraint
    half = n // 2
    paper_full = {**{q: (float(np.ravel(get_path(base, q))[0]),) * 2 for q in BEYOND_BOX},
                  **PAPER_BOX}
    capped_draws = [{q: np.concatenate([jb.sample(paper_full, half, seed=s)[q],
                                        jb.sample(BEYOND_BOX, n - half, seed=10 + s)[q]])
                     for q in BEYOND_BOX} for s in range(3)]
    capped = dataclasses.replace(objective, train=capped_draws[0], effort_weight=0.0,
                                 effort_limit=EFFORT_LIMIT)
    capped_steps = stage("steps_capped", lambda: tuning_study.step_sizes(
        capped, capped_draws[0], learning_rates=LEARNING_RATES[1:], sigmas=SIGMAS,
        seeds=seeds, steps=a.steps, reject=REJECT, progress=show))
    lr_capped, sigma_capped = ((capped_steps["best_learning_rate"], capped_steps["best_sigma"])
                               if capped_steps else (lr_reject, sigma))
    show(f"capped step sizes: Adam with step rejection {lr_capped:g}, CMA-ES sigma "
         f"{sigma_capped:g}")
    capped_doc = stage("capped", lambda: _study(
        capped, capped_draws, heldout, a, lr_capped, sigma_capped, show, reject=REJECT,
        hybrid=HYBRID, fractions=FRACTIONS))
    profile = np.linspace(-1.0, 1.0, 41)
    capped_reference = dataclasses.replace(capped, engine="reference")
    stage("gradient_check_capped", lambda: tuning_study.gradient_check(
        capped_reference, profile=profile))
    # the steepest stretch of that profile, 20x finer: a jump would stay a jump, a wall's
    # steps shrink with the spacing
    stage("gradient_check_capped_fine", lambda: tuning_study.gradient_check(
        capped_reference, steps=(1e-4,), profile=np.linspace(0.15, 0.45, 121)))
    if capped_doc:
        run = next(r for r in capped_doc["runs"] if r["method"] == "gradient")
        tuned = {q: np.log(np.asarray(v, float)) for q, v in run["gains"].items()}
        stage("gradient_check_capped_tuned", lambda: tuning_study.gradient_check(
            capped_reference, tuned, profile=profile))
        searches = stage("capped_linesearch", lambda: _study(
            capped, capped_draws, heldout, a, lr_capped, sigma_capped, show, cma=False,
            gradient=False, linesearches={"backtracking": lr_capped, "lbfgs": LBFGS_MAX_STEP},
            fractions=FRACTIONS, backward_cost=capped_doc["settings"]["backward_cost"]))
        names = tuning_study.fraction_labels(CAPPED_LABELS, FRACTIONS)
        parts = [(capped_doc, names)] + ([(searches, names)] if searches else [])
        merged = _on_bounds(tuning_study.merge_studies(parts), base, 10)
        written += _write(out, "capped", merged, f"effort capped at {EFFORT_LIMIT:g} x the "
                                                 f"paper gains', trained on both boxes")
        fig = plots.fig_heldout_budget(
            merged["runs"], merged["settings"]["budget"], merged["paper"],
            {label: [names[m if f == 1.0 else f"{m}@{f:g}"] for f in FRACTIONS]
             for m, label in names.items() if "@" not in m})
        fig.savefig(out / "capped_budget.png", dpi=110)
        plots.plt.close(fig)
        written.append(out / "capped_budget.png")
        generations = capped_doc["settings"]["generations"]
        budget = capped_doc["settings"]["budget"]
        backward = capped_doc["settings"]["backward_cost"]

        def cma(obj):
            return cmaes.tune_cma(obj, generations=generations, sigma=sigma_capped,
                                  progress=show)

        def hybrid(obj):
            return tuning_study.hybrid_runs(obj, budget=budget, backward_cost=backward,
                                            learning_rates=[lr_capped], reject=REJECT,
                                            progress=show, **HYBRID)[0]

        stage("pareto_capped", lambda: {
            label: tuning_study.pareto_limits(capped, PARETO_LIMITS, heldout, tune,
                                              progress=show)
            for label, tune in (("CMA-ES", cma), ("Adam, then CMA-ES", hybrid))})
    fronts = _load(out, "pareto_capped")
    if fronts:
        (out / "pareto_capped.md").write_text(tuning_study.format_effort_front(fronts))
        written.append(out / "pareto_capped.md")
        for k, group in enumerate(heldout):
            fig = plots.fig_effort_front(fronts, group)
            fig.savefig(out / f"pareto_capped_{k}.png", dpi=110)
            plots.plt.close(fig)
            written.append(out / f"pareto_capped_{k}.png")
    checks = {label: _load(out, name) for label, name in (
        ("weighted effort, paper gains", "gradient_check"),
        ("weighted effort, its Adam gains", "gradient_check_tuned"),
        ("effort capped, paper gains", "gradient_check_capped"),
        ("effort capped, its Adam gains", "gradient_check_capped_tuned"))}
    checks = {k: v for k, v in checks.items() if v}
    if checks:
        fig = plots.fig_cost_profiles(checks)
        fig.savefig(out / "profiles.png", dpi=110)
        plots.plt.close(fig)
        written.append(out / "profiles.png")
    wide_seeds = argparse.Namespace(**{**vars(a), "seeds": a.wide_seeds})
    wide = stage("wide", lambda: _study(dataclasses.replace(objective, bounds=box(100)), draws,
                                        heldout, wide_seeds, lr_reject, sigma, show,
                                        reject=REJECT))
    if wide:
        written += _write(out, "wide", _on_bounds(tuning_study.merge_studies(
            [(wide, {"gradient": "Adam + step rejection", "cma-es": "CMA-ES"})]), base, 100),
            "gains boxed to [1/100, 100] x the paper's")
    show.close()
    summary = "\n".join(["# Robust tuning: Adam, Adam with step rejection and CMA-ES",
                         "", "Written by `python sweeps/tune_robust.py`; the JSON files beside "
                         "this one hold every run (gains, cost histories, held-out rows).", ""]
                        + [(out / f"{k}.md").read_text() for k in ("main", "wide")
                           if (out / f"{k}.md").exists()])
    (out / "summary.md").write_text(summary)
    print(summary)
    print(json.dumps({"wrote": [str(w) for w in written] + [str(out / "summary.md")]}))


if __name__ == "__main__":
    main()
