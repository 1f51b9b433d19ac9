"""Before hardware: at what loop delay, torque limit, sensor noise or encoder resolution does each
controller lose the ball, and can tuning hold it? Task space (eq. (26)) vs hybrid (eq. (34)).

Stages (each a resumable sweep or a JSON in --out; a re-run loads what finished):
  delay_push      success probability over loop delay 0-20 ms x push amplitude (1 Hz, the
                  paper's 10 N / 50 Hz vibration), 8 sensor-noise seeds each (q noise 1e-4
                  rad, qd noise 1e-3 rad/s)
  delay_boundary  the critical delay traced by jb.boundary across the push amplitude
  torque_vibration  hard torque limits (a fraction of each joint's peak torque in the paper's
                  task-space run) x vibration amplitude (50 Hz), no push
  noise_encoder   q noise x encoder resolution, velocity from filtered differences of the
                  measured q (100 Hz cut-off), 8 seeds, the paper's push and vibration
  tune            tune_robust of the hybrid gains with delay and noise among the training
                  conditions; held-out success and error against the paper's gains
Writes PNG maps, tables (STAGE.md, and hardware.md once every stage has run) and JSON; about
35 minutes on 2 cores (--quick: 0.3 s
horizon and small grids, to check the script).
"""

import argparse
import json
from pathlib import Path

import jax
import numpy as np

import jaxbiman as jb
from jaxbiman import plots, progress
from jaxbiman.studies.sweep import sample

jax.config.update("jax_enable_x64", True)  # the paper's numbers are float64
jb.use_compilation_cache()  # a re-run loads its compiled programs

CONTROLLERS = {"task space": "task_space_external", "hybrid": "hybrid_external"}
NOISE = dict(sensors__noise_q=1e-4, sensors__noise_qd=1e-3)
TUNED = ["controller.kappa", "controller.margin", "controller.task.q_force",
         "controller.task.q_stiffness"]
TRAIN_BOX = {"push.amplitude": (10.0, 100.0), "push.frequency": (0.2, 10.0),
             "actuators.delay": (0.0, 0.010)}


def _scenarios(quick: bool, **overrides):
    extra = {"n_steps": 300} if quick else {}
    return {label: jb.paper_scenario(name, **extra, **overrides)
            for label, name in CONTROLLERS.items()}


def _sweeps(bases: dict, axes: dict, out: Path, show) -> dict:
    res = {}
    for label, base in bases.items():
        res[label] = jb.run_sweep(base, axes, out=out / label.replace(" ", "_"), chunk=128,
                                  progress=show)
        show.close()
    return res


def _table(res: dict, x: str, y: str, over: str | None) -> str:
    """Markdown: per (x, y) cell and controller, success (probability over ``over``) and the
    mean RMS position error of the completed runs in mm."""
    labels = list(res)
    head = f"| {x} | {y} | " + " | ".join(f"{lab}: P(ok) | {lab}: RMS pos. (mm)"
                                          for lab in labels) + " |"
    lines = [head, "|" + "---|" * (2 + 2 * len(labels))]
    first = res[labels[0]]
    xs, ys = np.asarray(first.axes[x]), np.asarray(first.axes[y])
    cols = {}
    for lab in labels:
        r = res[lab]
        if over is None:
            p = np.asarray(r.grid("completed"), float)
            e = np.where(p > 0.5, np.asarray(r.grid("rms_position_error_m")).mean(-1), np.nan)
        else:
            p = r.success_probability(over)
            e = r.mean("rms_position_error_m", over).mean(-1)
        order = [list(r.axes if over is None else r.reduced_axes(over)).index(d) for d in (x, y)]
        cols[lab] = (np.transpose(p, order), np.transpose(e, order))
    for i, xv in enumerate(xs):
        for j, yv in enumerate(ys):
            cells = [f"{cols[lab][0][i, j]:.2f} | {1e3 * cols[lab][1][i, j]:.2f}"
                     for lab in labels]
            lines.append(f"| {xv:g} | {yv:g} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def delay_push(a, out: Path, show) -> str:
    seeds = np.arange(2 if a.quick else 8)
    delays = np.array([0.0, 0.01] if a.quick else
                      [0.0, 0.002, 0.004, 0.006, 0.008, 0.010, 0.012, 0.015, 0.020])
    amps = np.array([50.0, 2000.0] if a.quick else [50.0, 500.0, 2000.0, 5000.0])
    axes = {"actuators.delay": delays, "push.amplitude": amps, "sensors.seed": seeds}
    res = _sweeps(_scenarios(a.quick, **NOISE), axes, out / "delay_push", show)
    fig = plots.fig_probability_maps(res, "actuators.delay", "push.amplitude", "sensors.seed")
    fig.savefig(out / "delay_push.png", dpi=100)
    plots.plt.close(fig)
    return ("## Delay x push amplitude (success probability over sensor-noise seeds)\n\n"
            + _table(res, "actuators.delay", "push.amplitude", "sensors.seed"))


def delay_boundary(a, out: Path, show) -> str:
    """The critical delay itself, traced (jb.boundary: the margin is continuous in a
    fractional delay), across the push amplitude, at one noise seed."""
    amps = [50.0] if a.quick else [50.0, 200.0, 500.0, 2000.0]
    traced = {}
    for label, base in _scenarios(a.quick, **NOISE).items():
        traced[label] = jb.boundary(base, "actuators.delay", {"push.amplitude": amps},
                                    bracket=(0.0, 0.02), tol=1e-4, progress=show)
        traced[label].save(out / f"delay_boundary_{label.replace(' ', '_')}")
    fig = plots.fig_boundary(traced)
    fig.savefig(out / "delay_boundary.png", dpi=100)
    plots.plt.close(fig)
    rows = ["| push amplitude (N) | " + " | ".join(f"{k}: critical delay (ms)" for k in traced)
            + " |", "|---|" + "---|" * len(traced)]
    for i, amp in enumerate(amps):
        cells = []
        for b in traced.values():
            c, status = float(np.ravel(b.critical)[i]), np.ravel(b.status)[i]
            cells.append(f"{1e3 * c:.2f}" if status == "found" else
                         f"{status} ({1e3 * float(np.ravel(b.holds)[i]):.2f})")
        rows.append(f"| {amp:g} | " + " | ".join(cells) + " |")
    total = sum(int(np.sum(b.rollouts)) for b in traced.values())
    return ("## The critical delay, traced (jb.boundary along actuators.delay, tol 0.1 ms)\n\n"
            + "\n".join(rows) + f"\n\n{total} rollouts in all; noise seed 0.\n")


def _peak_torque(quick: bool) -> np.ndarray:
    base = _scenarios(quick)["task space"]
    log = jb.rollout(base)
    return np.max(np.abs(np.asarray(log.tau)), axis=(0, 1))  # (n,) over time and arms


def torque_vibration(a, out: Path, show) -> str:
    peak = _peak_torque(a.quick)
    fractions = np.array([0.5, 1.5] if a.quick else [0.6, 0.8, 1.0, 1.2, 1.5, 2.0, 4.0])
    amps = np.array([10.0, 40.0] if a.quick else [10.0, 20.0, 30.0, 40.0, 60.0, 100.0])
    bases = {k: b.replace(actuators__torque_limit=peak, push__amplitude=0.0)
             for k, b in _scenarios(a.quick).items()}
    axes = {"actuators.torque_limit": fractions, "vibration.amplitude": amps}
    res = _sweeps(bases, axes, out / "torque_vibration", show)
    fig = plots.fig_sweep_maps(res, "actuators.torque_limit", "vibration.amplitude")
    for ax in fig.axes:  # the swept value multiplies each joint's peak torque: no unit
        if ax.get_xlabel() == plots.axis_label("actuators.torque_limit"):
            ax.set_xlabel("torque limit (fraction of each joint's peak |tau|)", fontsize=8)
    fig.savefig(out / "torque_vibration.png", dpi=90)
    plots.plt.close(fig)
    peaks = ", ".join(f"{v:.1f}" for v in peak)
    return ("## Torque limit x vibration amplitude (no push)\n\n"
            f"The torque limit axis is a fraction of each joint's peak |tau| in the paper's "
            f"task-space run (A_int = 10 N, 50 Hz, push 50 N at 1 Hz): [{peaks}] N m; hard "
            f"clipping.\n\n"
            + _table(res, "actuators.torque_limit", "vibration.amplitude", None))


def noise_encoder(a, out: Path, show) -> str:
    seeds = np.arange(2 if a.quick else 8)
    noise = np.array([0.0, 1e-3] if a.quick else [0.0, 1e-4, 3e-4, 1e-3, 3e-3])
    counts = np.array([0.0, 4096.0] if a.quick else [0.0, 65536.0, 16384.0, 4096.0, 1024.0])
    bases = _scenarios(a.quick, sensors__velocity="difference", sensors__velocity_cutoff=100.0)
    axes = {"sensors.noise_q": noise, "sensors.counts_per_rev": counts, "sensors.seed": seeds}
    res = _sweeps(bases, axes, out / "noise_encoder", show)
    fig = plots.fig_probability_maps(res, "sensors.noise_q", "sensors.counts_per_rev",
                                     "sensors.seed")
    fig.savefig(out / "noise_encoder.png", dpi=100)
    plots.plt.close(fig)
    return ("## Sensor noise x encoder resolution (velocity by filtered differences, 100 Hz; "
            "counts 0: not quantised)\n\n"
            + _table(res, "sensors.noise_q", "sensors.counts_per_rev", "sensors.seed"))


def _judge(base, gains: dict, conditions: dict) -> dict:
    sc = base.with_gains(gains) if gains else base
    r = jb.run_sweep(sc, conditions, product=False, chunk=64, engine="reference")
    done = np.asarray(r["completed"], bool)
    err = np.asarray(r["rms_position_error_m"]).mean(-1)
    return {"success": float(done.mean()), "rms_position_mm_completed": float(
        1e3 * np.mean(err[done])) if done.any() else float("nan"),
            "completed": done.tolist(), "rms_position_mm": (1e3 * err).tolist()}


def tune(a, out: Path, show) -> str:
    path = out / "tune.json"
    base = _scenarios(a.quick, **NOISE)["hybrid"]
    n_train, n_test = (4, 4) if a.quick else (16, 32)
    train = sample(TRAIN_BOX, n_train, seed=0)
    train["sensors.seed"] = np.arange(n_train)
    test_box = dict(TRAIN_BOX, **{"actuators.delay": (0.0, 0.020)})
    test = sample(test_box, n_test, seed=100)
    test["sensors.seed"] = 1000 + np.arange(n_test)
    if path.exists():
        result = json.loads(path.read_text())
        show(f"stage tune: loaded from {path}")
        if "completed" not in result["paper"]:  # a run before per-condition results: judge
            for name, gains in (("paper", {}), ("tuned", result["gains"])):
                result[name] = _judge(base, gains, test)
            result["test_delay"] = np.asarray(test["actuators.delay"]).tolist()
            path.write_text(json.dumps(result, indent=1))
    else:
        tuned = jb.tune_robust(base, TUNED, train, steps=3 if a.quick else a.tune_steps,
                               learning_rate=0.1, progress=show)
        result = {"gains": tuned.gains(), "cost": np.asarray(tuned.cost).tolist(),
                  "seconds": tuned.seconds, "compile_seconds": tuned.compile_seconds,
                  "paper": _judge(base, {}, test), "tuned": _judge(base, tuned.gains(), test),
                  "paper_train": _judge(base, {}, train),
                  "tuned_train": _judge(base, tuned.gains(), train),
                  "test_delay": np.asarray(test["actuators.delay"]).tolist()}
        path.write_text(json.dumps(result, indent=1))
    rows = ["| gains | held-out success | held-out RMS pos. (mm, completed) | train success |",
            "|---|---|---|---|"]
    for name in ("paper", "tuned"):
        h, t = result[name], result[f"{name}_train"]
        rows.append(f"| {name} | {h['success']:.2f} | {h['rms_position_mm_completed']:.2f} | "
                    f"{t['success']:.2f} |")
    p_ok, t_ok = (np.asarray(result[k]["completed"], bool) for k in ("paper", "tuned"))
    both = p_ok & t_ok
    errs = {k: np.asarray(result[k]["rms_position_mm"]) for k in ("paper", "tuned")}
    delay = 1e3 * np.asarray(result["test_delay"])
    bins = [(0, 5), (5, 10), (10, 15), (15, 20)]
    inside = [(delay >= lo) & (delay < hi) for lo, hi in bins]
    by_delay = " ".join(f"{lo}-{hi} ms: {int(p_ok[m].sum())} -> {int(t_ok[m].sum())} of "
                        f"{int(m.sum())};" for (lo, hi), m in zip(bins, inside, strict=True))
    rows.append("")
    rows.append(f"On the {int(both.sum())} held-out conditions both complete, RMS position error "
                f"{errs['paper'][both].mean():.2f} mm (paper) and {errs['tuned'][both].mean():.2f}"
                f" mm (tuned). Held-out completions by delay, paper -> tuned: {by_delay}"
                f" {int((t_ok & ~p_ok).sum())} conditions only the tuned gains hold, "
                f"{int((p_ok & ~t_ok).sum())} only the paper's. One training draw and one "
                f"descent: no spread over draws or seeds was measured.")
    return ("## Robust tuning with delay and noise in the training conditions (hybrid)\n\n"
            f"tune_robust of {len(TUNED)} gain fields (19 log-gains), {n_train} training "
            f"conditions (push 10-100 N at 0.2-10 Hz, delay 0-10 ms, noise seeds), "
            f"{len(result['cost']) - 1} Adam updates ({result['seconds']:.0f} s + "
            f"{result['compile_seconds']:.0f} s compile); held out: {n_test} fresh conditions "
            f"with delay 0-20 ms. Training cost {result['cost'][0]:.3f} -> "
            f"{min(result['cost']):.3f}.\n\n" + "\n".join(rows) + "\n")


STAGES = {"delay_push": delay_push, "delay_boundary": delay_boundary,
          "torque_vibration": torque_vibration,
          "noise_encoder": noise_encoder, "tune": tune}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", default=None,
                   help="output folder (default: out/sweeps/hardware; with --quick, "
                        "out/sweeps/hardware-quick)")
    p.add_argument("--quick", action="store_true", help="0.3 s horizon, small grids")
    p.add_argument("--stage", action="append", choices=list(STAGES),
                   help="run only these stages (repeatable; default all)")
    p.add_argument("--tune-steps", type=int, default=12, help="Adam updates (default 12)")
    a = p.parse_args(argv)
    out = Path(a.out or f"out/sweeps/hardware{'-quick' if a.quick else ''}")
    out.mkdir(parents=True, exist_ok=True)
    show = progress.printer()
    parts = []
    for name in a.stage or STAGES:
        text = STAGES[name](a, out, show)
        (out / f"{name}.md").write_text(text)
        parts.append(text)
    done = [out / f"{name}.md" for name in STAGES]
    if all(p.exists() for p in done):  # every stage has run (now or before): the whole report
        (out / "hardware.md").write_text(
            "# Before hardware\n\n" + "\n".join(p.read_text() for p in done))
    print("\n".join(parts))


if __name__ == "__main__":
    main()
