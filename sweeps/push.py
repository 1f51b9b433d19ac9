"""External push amplitude x frequency (Sec. V): task-space alone vs the hybrid controller."""

import argparse

import jax
import numpy as np

import jaxbiman as jb
from jaxbiman import plots, progress

jax.config.update("jax_enable_x64", True)  # the paper's numbers are float64


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--out", default=None,
                   help="output folder (default: out/sweeps/push; with --quick, "
                        "out/sweeps/push-quick)")
    p.add_argument("--quick", action="store_true", help="3 x 2 grid over 1 s")
    a = p.parse_args(argv)
    a.out = a.out or f"out/sweeps/push{'-quick' if a.quick else ''}"  # apart from full runs
    show = progress.printer()
    amps = np.linspace(10, 100, 3 if a.quick else 10)
    freqs = np.array([0.5, 2.0]) if a.quick else np.array([0.2, 0.5, 1.0, 2.0, 5.0, 10.0])
    extra = {"n_steps": 1000} if a.quick else {}
    out = {}
    for name in ("task_space_external", "hybrid_external"):
        res = jb.run_sweep(jb.paper_scenario(name, **extra),
                           {"push.amplitude": amps, "push.frequency": freqs},
                           out=f"{a.out}/{name}", chunk=64,
                           progress=show)
        show.close()
        plots.fig_sweep(res, "push.amplitude", "push.frequency").savefig(
            f"{a.out}/{name}/push.png", dpi=110)
        out[name] = res
    t, h = out["task_space_external"], out["hybrid_external"]
    print(" A_ext  f_ext   task: ok  RMS eps   hybrid: ok  RMS eps")
    for i in range(len(t["completed"])):
        print(f"{t['axis:push.amplitude'][i]:6.1f} {t['axis:push.frequency'][i]:6.1f}   "
              f"{bool(t['completed'][i])!s:5} {t['rms_tracking_error'][i].mean():8.4f}   "
              f"{bool(h['completed'][i])!s:5} {h['rms_tracking_error'][i].mean():8.4f}")


if __name__ == "__main__":
    main()
