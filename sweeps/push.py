"""External push amplitude x frequency (Sec. V): task space alone vs the hybrid controller.

The text's range: 10 < A_ext <= 100 N, 0.1 < f_ext <= 10 Hz, on the paper's 4.8 s horizon.
Writes success maps and heat maps with their difference (push.png) and a table (push.txt).
"""

import argparse
from pathlib import Path

import jax
import numpy as np

import jaxbiman as jb
from jaxbiman import plots, progress

jax.config.update("jax_enable_x64", True)  # the paper's numbers are float64
jb.use_compilation_cache()  # a re-run loads its compiled programs

CONTROLLERS = ("task_space_external", "hybrid_external")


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
    freqs = np.array([0.5, 2.0]) if a.quick else np.array(
        [0.2, 0.5, 1.0, 2.0, 3.0, 5.0, 7.0, 10.0])
    extra = {"n_steps": 1000} if a.quick else {}
    axes = {"push.amplitude": amps, "push.frequency": freqs}
    res = {}
    for name in CONTROLLERS:
        res[name] = jb.run_sweep(jb.paper_scenario(name, **extra), axes,
                                 out=f"{a.out}/{name}", chunk=64, progress=show)
        show.close()
    labelled = {"task space": res["task_space_external"], "hybrid": res["hybrid_external"]}
    fig = plots.fig_sweep_maps(labelled, "push.amplitude", "push.frequency")
    fig.savefig(Path(a.out) / "push.png", dpi=90)
    t, h = res["task_space_external"], res["hybrid_external"]
    lines = [" A_ext  f_ext   task: ok  RMS eps   hybrid: ok  RMS eps"]
    for i in range(len(t["completed"])):
        lines.append(f"{t['axis:push.amplitude'][i]:6.1f} {t['axis:push.frequency'][i]:6.1f}   "
                     f"{bool(t['completed'][i])!s:5} {t['rms_tracking_error'][i].mean():8.4f}   "
                     f"{bool(h['completed'][i])!s:5} {h['rms_tracking_error'][i].mean():8.4f}")
    print("\n".join(lines))
    (Path(a.out) / "push.txt").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
