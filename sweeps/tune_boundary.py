"""Tuning for the boundary: push the hybrid controller's vibration boundary out, then judge the
gains on held-out measures that no gain redefines.

Trained: the 19 log-gains of tune_robust.py (kappa, L, the task law's Q_F and Q_Kx), boxed to
[1/10, 10] x the paper's, by Adam ascent of J = softmin over f_int in {50, 100} Hz of the
critical vibration amplitude (relative to the paper gains') - 0.1 x the relative effort of the
nominal run (hybrid_external, 4.8 s), with the implicit derivative of the traced boundary.

Held out, for the paper gains, the boundary-tuned gains and the 18 gain sets of tune_robust.py
(docs/tuning/main.json: 9 gradient-descent and 9 CMA-ES runs):
  * the critical vibration amplitude at the training frequencies (every gain set) and at
    f_int = 200 and 1000 Hz (10 physics substeps; paper, boundary-tuned, each method's best);
  * the same boundary under a harder push (100 N at 5 Hz instead of 50 N at 1 Hz);
  * tune_robust.py's two held-out sets (32 conditions from its training box, 32 beyond it):
    success rate and RMS pose error (paper, boundary-tuned).
Writes tune_boundary.json and tune_boundary.md; each stage is saved as it finishes and reloaded.
"""

import argparse
import json
from pathlib import Path

import jax
import numpy as np

import jaxbiman as jb
from jaxbiman import boundary_tuning, progress, tuning

jax.config.update("jax_enable_x64", True)  # the paper's numbers are float64
jb.use_compilation_cache()  # a re-run loads its compiled programs

PATHS = ["controller.kappa", "controller.margin", "controller.task.q_force",
         "controller.task.q_stiffness"]
TRAIN_F = [50.0, 100.0]
HELDOUT_F = [200.0, 1000.0]
PAPER_BOX = {"push.amplitude": (10.0, 100.0), "push.frequency": (0.2, 10.0),
             "vibration.amplitude": (0.0, 10.0)}
BEYOND_BOX = {"push.amplitude": (100.0, 150.0), "push.frequency": (10.0, 15.0),
              "vibration.amplitude": (10.0, 15.0), "vibration.frequency": (20.0, 100.0),
              "ball.mass": (0.5, 2.0), "ball.stiffness": (500.0, 2000.0)}
BRACKET = (1.0, 20000.0)


def _stage(out: Path, name: str, compute):
    path = out / f"{name}.json"
    if path.exists():
        return json.loads(path.read_text())
    path.write_text(json.dumps(compute(), indent=1, default=lambda x: np.asarray(x).tolist()))
    return json.loads(path.read_text())  # plain lists, as a later run reloads it


def _critical(sc, freqs, tol, **overrides):
    sc = sc.replace(**overrides) if overrides else sc
    b = jb.boundary(sc, "vibration.amplitude", {"vibration.frequency": freqs},
                    bracket=BRACKET, tol=tol)
    return {"critical": b.critical.tolist(), "status": b.status.tolist(),
            "rollouts": int(b.rollouts.sum())}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--out", default=None, help="output folder (default: out/sweeps/"
                   "tune_boundary; with --quick, out/sweeps/tune_boundary-quick)")
    p.add_argument("--quick", action="store_true",
                   help="1 update, two gain sets, no held-out stages beyond the training "
                        "frequencies (the hybrid's boundary fails late: the horizon stays)")
    p.add_argument("--steps", type=int, default=16, help="Adam updates")
    a = p.parse_args(argv)
    out = Path(a.out or f"out/sweeps/tune_boundary{'-quick' if a.quick else ''}")
    out.mkdir(parents=True, exist_ok=True)
    show = progress.printer()
    base = jb.paper_scenario("hybrid_external")
    steps = 1 if a.quick else a.steps

    def train():
        r = boundary_tuning.tune_boundary(base, "vibration.amplitude",
                                      {"vibration.frequency": TRAIN_F}, PATHS,
                                      bracket=BRACKET, tol=1.0, steps=steps,
                                      learning_rate=0.1, effort_weight=0.1, progress=show)
        return {"best": r.best, "initial": r.initial, "best_at": r.best_at,
                "objective": r.objective, "critical": r.critical, "effort": r.effort,
                "rollouts": r.rollouts, "seconds": r.seconds, "steps": steps}

    trained = _stage(out, "train", train)
    main = json.loads(Path("docs/tuning/main.json").read_text())
    sets = {"paper": {}, "boundary-tuned": trained["best"]}
    for run in main["runs"]:
        sets[f"{run['method']} draw {run['draw']} seed {run['seed']}"] = run["gains"]
    best_of = {m: min((r for r in main["runs"] if r["method"] == m),
                      key=lambda r: r["train_cost"]) for m in {r["method"] for r in main["runs"]}}
    best_labels = {m: f"{m} draw {r['draw']} seed {r['seed']}" for m, r in best_of.items()}
    scenario = {k: base.with_gains(g) if g else base for k, g in sets.items()}
    if a.quick:
        scenario = {k: v for k, v in scenario.items() if k in ("paper", "boundary-tuned")}
    few = ["paper", "boundary-tuned"] + ([] if a.quick else sorted(best_labels.values()))
    show("held out: the boundary at the training frequencies, every gain set ...")
    at_train = _stage(out, "at_train", lambda: {k: _critical(sc, TRAIN_F, 1.0)
                                                 for k, sc in scenario.items()})
    stages = {"at_train": at_train}
    if not a.quick:
        show("held out: the boundary at 200-1000 Hz (10 substeps) ...")
        stages["at_heldout_f"] = _stage(out, "at_heldout_f", lambda: {
            k: _critical(scenario[k], HELDOUT_F, 10.0, substeps=10) for k in few})
        show("held out: the boundary under a harder push (100 N, 5 Hz) ...")
        harder = lambda sc: sc.replace(push=jb.Push(amplitude=100.0, frequency=5.0))
        stages["harder_push"] = _stage(out, "harder_push", lambda: {
            k: _critical(harder(scenario[k]), TRAIN_F, 1.0) for k in few})
        show("held out: tune_robust's held-out sets ...")
        held = {"paper range (fresh draw)": jb.sample(PAPER_BOX, 32, seed=100),
                "beyond the box": jb.sample(BEYOND_BOX, 32, seed=101)}
        stages["heldout_sets"] = _stage(out, "heldout_sets", lambda: {
            name: tuning.heldout_table({k: scenario[k] for k in ["paper", "boundary-tuned"]},
                                       conds) for name, conds in held.items()})
        stages["nominal"] = _stage(out, "nominal", lambda: {
            k: {"pose_error_mm": float(1e3 * np.mean(s.rms_pose_error_m)),
                "effort": float(np.sum(s.effort))}
            for k, s in ((k, jb.evaluate(scenario[k], engine="reference")) for k in few)})
    recorded = {name: {m: [r["heldout"][name] for r in main["runs"] if r["method"] == m]
                       for m in best_of} for name in main["runs"][0]["heldout"]}
    doc = {"train": trained, "sets": sets, "best_of": best_labels, **stages,
           "tune_robust_heldout": recorded}
    (out / "tune_boundary.json").write_text(json.dumps(doc, indent=1, default=float))
    md = _report(doc, a.quick)
    (out / "tune_boundary.md").write_text(md)
    print(md)


def _row(values):
    return " | ".join("-" if v is None or not np.isfinite(v) else f"{v:.1f}" for v in values)


def _report(doc: dict, quick: bool) -> str:
    t = doc["train"]
    lines = ["# Tuning for the boundary", "",
             f"Training: {t['steps']} Adam updates, {t['rollouts']} rollouts, "
             f"{t['seconds']:.0f} s; best iterate {t['best_at']}; critical A_int at "
             f"{TRAIN_F} Hz: {_row(t['critical'][0])} N (paper gains) -> "
             f"{_row(t['critical'][t['best_at']])} N; nominal effort "
             f"{t['effort'][0]:.4g} -> {t['effort'][t['best_at']]:.4g} N^2 m^2 s.", "",
             "## Critical vibration amplitude at the training frequencies (N)", "",
             "| gain set | " + " | ".join(f"{f:g} Hz" for f in TRAIN_F) + " |",
             "|---|" + "---:|" * len(TRAIN_F)]
    at = doc["at_train"]
    for k in ("paper", "boundary-tuned"):
        lines.append(f"| {k} | {_row(at[k]['critical'])} |")
    for method in sorted(doc["best_of"]):
        runs = np.array([v["critical"] for k, v in at.items() if k.startswith(method + " ")],
                        float)
        if runs.size:
            cells = " | ".join(f"{np.nanmean(c):.1f} ± {np.nanstd(c, ddof=1):.1f} "
                               f"[{np.nanmin(c):.1f}, {np.nanmax(c):.1f}]" for c in runs.T)
            lines.append(f"| tune_robust {method}, {len(runs)} runs (mean ± sd [min, max]) | "
                         f"{cells} |")
    if not quick:
        for key, title, freqs in (("at_heldout_f", "at held-out frequencies (10 substeps)",
                                   HELDOUT_F),
                                  ("harder_push", "under a harder push (100 N, 5 Hz)",
                                   TRAIN_F)):
            lines += ["", f"## Critical vibration amplitude {title} (N)", "",
                      "| gain set | " + " | ".join(f"{f:g} Hz" for f in freqs) + " |",
                      "|---|" + "---:|" * len(freqs)]
            for k, v in doc[key].items():
                lines.append(f"| {k} | {_row(v['critical'])} |")
        lines += ["", "## Nominal run (hybrid_external, 4.8 s)", "",
                  "| gain set | RMS pose error (mm) | effort (N^2 m^2 s) |", "|---|---:|---:|"]
        for k, v in doc["nominal"].items():
            lines.append(f"| {k} | {v['pose_error_mm']:.2f} | {v['effort']:.4g} |")
        lines += ["", "## tune_robust.py's held-out sets", ""]
        for name, table in doc["heldout_sets"].items():
            lines += [f"{name}:", "", "| gain set | success | mean pose error (mm) | worst "
                      "(mm) | mean effort |", "|---|---:|---:|---:|---:|"]
            for k, row in table.items():
                lines.append(f"| {k} | {row['success_rate']:.2f} | "
                             f"{row['mean_error_mm'] or float('nan'):.2f} | "
                             f"{row['worst_error_mm'] or float('nan'):.2f} | "
                             f"{row['mean_effort'] or float('nan'):.4g} |")
            for method, rows in sorted(doc["tune_robust_heldout"].get(name, {}).items()):
                cells = [np.array([r[c] for r in rows], float) for c in
                         ("success_rate", "mean_error_mm", "worst_error_mm", "mean_effort")]
                lines.append(f"| tune_robust {method}, {len(rows)} runs (docs/tuning/main.json)"
                             " | " + " | ".join(f"{c.mean():.3g} ± {c.std(ddof=1):.2g}"
                                                for c in cells) + " |")
            lines.append("")
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
