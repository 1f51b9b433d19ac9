"""Internal vibration amplitude x frequency for the task-space controller (Sec. IV).

The text's range 100 < f_int <= 1000 Hz needs >= 10 physics steps per period, so the physics runs
at 0.1 ms (substeps=10) under the 1 ms controller.
"""

import argparse

import jax
import numpy as np

import jaxbiman as jb
from jaxbiman import plots, progress

jax.config.update("jax_enable_x64", True)  # the paper's numbers are float64


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--out", default=None,
                   help="output folder (default: out/sweeps/vibration; with --quick, "
                        "out/sweeps/vibration-quick)")
    p.add_argument("--quick", action="store_true", help="3 x 3 grid over 0.5 s")
    a = p.parse_args(argv)
    a.out = a.out or f"out/sweeps/vibration{'-quick' if a.quick else ''}"  # apart from full runs
    show = progress.printer()
    amps = np.linspace(0, 40, 3 if a.quick else 9)
    freqs = np.array([50.0, 200.0, 1000.0]) if a.quick else np.array([50, 100, 200, 500, 1000.0])
    base = jb.paper_scenario("task_space", substeps=10, **({"n_steps": 500} if a.quick else {}))
    res = jb.run_sweep(base, {"vibration.amplitude": amps, "vibration.frequency": freqs},
                       out=a.out, chunk=64,
                       progress=show)
    show.close()
    fig = plots.fig_sweep(res, "vibration.amplitude", "vibration.frequency")
    fig.savefig(f"{a.out}/vibration.png", dpi=110)
    for amp, f, ok, e in zip(res["axis:vibration.amplitude"], res["axis:vibration.frequency"],
                             res["completed"], res["rms_tracking_error"].mean(1), strict=True):
        print(f"A_int {amp:5.1f} N  f_int {f:6.0f} Hz  completed {bool(ok)!s:5}  RMS eps {e:.4f}")


if __name__ == "__main__":
    main()
