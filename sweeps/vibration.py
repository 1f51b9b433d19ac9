"""Internal vibration amplitude x frequency (Sec. IV): no adaptation vs task-space adaptation.

The text's range is 0 < A_int <= 10 N and 100 < f_int <= 1000 Hz (Fig. 4 uses 50 Hz); the grid
also goes past 10 N to find where task-space adaptation stops coping. f_int = 1000 Hz needs >= 10
physics steps per period, so the physics runs at 0.1 ms (substeps=10) under the 1 ms controller.
Writes success maps and heat maps (vibration.png) and a table (vibration.txt).
"""

import argparse
from pathlib import Path

import jax
import numpy as np

import jaxbiman as jb
from jaxbiman import plots, progress

jax.config.update("jax_enable_x64", True)  # the paper's numbers are float64
jb.use_compilation_cache()  # a re-run loads its compiled programs

CONTROLLERS = ("no_adaptation", "task_space")


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--out", default=None,
                   help="output folder (default: out/sweeps/vibration; with --quick, "
                        "out/sweeps/vibration-quick)")
    p.add_argument("--quick", action="store_true", help="3 x 3 grid over 0.5 s")
    a = p.parse_args(argv)
    a.out = a.out or f"out/sweeps/vibration{'-quick' if a.quick else ''}"  # apart from full runs
    show = progress.printer()
    amps = np.array([2.5, 10.0, 40.0]) if a.quick else np.array(
        [1.0, 2.5, 5.0, 7.5, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0, 50.0])
    freqs = np.array([50.0, 200.0, 1000.0]) if a.quick else np.array(
        [50.0, 100.0, 200.0, 300.0, 500.0, 700.0, 1000.0])
    axes = {"vibration.amplitude": amps, "vibration.frequency": freqs}
    extra = {"n_steps": 500} if a.quick else {}
    res = {}
    for name in CONTROLLERS:
        base = jb.paper_scenario(name, substeps=10, **extra)
        res[name] = jb.run_sweep(base, axes, out=f"{a.out}/{name}", chunk=64, progress=show)
        show.close()
    labelled = {"no adaptation": res["no_adaptation"], "task space": res["task_space"]}
    fig = plots.fig_sweep_maps(labelled, "vibration.amplitude", "vibration.frequency")
    fig.savefig(Path(a.out) / "vibration.png", dpi=90)
    n, t = res["no_adaptation"], res["task_space"]
    lines = ["A_int (N)  f_int (Hz)  none: ok  task space: ok  RMS eps  RMS pos (mm)"]
    for i in range(len(t["completed"])):
        amp, freq = t["axis:vibration.amplitude"][i], t["axis:vibration.frequency"][i]
        lines.append(f"{amp:9.1f} {freq:11.0f}"
                     f"  {bool(n['completed'][i])!s:8} {bool(t['completed'][i])!s:14}"
                     f" {t['rms_tracking_error'][i].mean():8.4f}"
                     f" {1e3 * t['rms_position_error_m'][i].mean():12.2f}")
    print("\n".join(lines))
    (Path(a.out) / "vibration.txt").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
