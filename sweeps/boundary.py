"""Success boundaries traced by root-finding on the failure margin, beside the dense grids.

Vibration: the critical A_int per f_int for no adaptation and task space (the controllers and
grid of vibration.py, whose grid this reruns or reloads from out/sweeps/vibration), traced and
gridded side by side. Push: the critical A_ext per f_ext for task space and hybrid (the push
grid of push.py, 10-100 N, never fails, so the boundary is traced over 10 N - 16 kN).
Sensitivity: d(critical)/d log(gain) of every gain, by the implicit function theorem.
Writes boundary.png (traced beside gridded), boundary_maps.png (the traced boundaries on
vibration.py's success maps), boundary_push.png, boundary.txt and boundary_sensitivity.md.
"""

import argparse
from pathlib import Path

import jax
import numpy as np

import jaxbiman as jb
from jaxbiman import boundaries, plots, progress

jax.config.update("jax_enable_x64", True)  # the paper's numbers are float64
jb.use_compilation_cache()  # a re-run loads its compiled programs

VIBRATION = {"no adaptation": "no_adaptation", "task space": "task_space"}
PUSH = {"task space": "task_space_external", "hybrid": "hybrid_external"}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--out", default=None,
                   help="output folder (default: out/sweeps/boundary; with --quick, "
                        "out/sweeps/boundary-quick)")
    p.add_argument("--quick", action="store_true", help="two frequencies each, 0.5 s")
    a = p.parse_args(argv)
    out = Path(a.out or f"out/sweeps/boundary{'-quick' if a.quick else ''}")
    out.mkdir(parents=True, exist_ok=True)
    show = progress.printer()
    extra = {"n_steps": 500} if a.quick else {}
    f_int = np.array([50.0, 1000.0]) if a.quick else np.array(
        [50.0, 100.0, 200.0, 300.0, 500.0, 700.0, 1000.0])
    f_ext = np.array([1.0, 10.0]) if a.quick else np.array(
        [0.2, 0.5, 1.0, 2.0, 3.0, 5.0, 7.0, 10.0])
    amps = np.array([1.0, 2.5, 5.0, 7.5, 10.0, 15.0, 20.0, 25.0, 30.0, 35.0, 40.0, 50.0])
    grid_out = "out/sweeps/vibration" + ("-quick" if a.quick else "")
    vib_traced, vib_grid, push_traced, lines, bases, grids = {}, {}, {}, [], {}, {}
    for label, name in VIBRATION.items():
        base = jb.paper_scenario(name, substeps=10, **extra)  # as vibration.py
        bases[label] = base
        grid = jb.run_sweep(base, {"vibration.amplitude": amps, "vibration.frequency": f_int},
                            out=f"{grid_out}/{name}", chunk=64, progress=show)
        show.close()
        grids[label] = grid
        vib_grid[label] = boundaries.grid_boundary(grid, "vibration.amplitude",
                                                   "vibration.frequency")
        vib_traced[label] = jb.boundary(base, "vibration.amplitude",
                                        {"vibration.frequency": f_int}, bracket=(0.01, 60.0),
                                        tol=0.05, progress=show)
        lines += [f"vibration, {label}:", vib_traced[label].table(),
                  "dense grid (" + ", ".join(f"{v:g}" for v in amps) + " N): last holding "
                  + ", ".join(f"{v:g}" for v in vib_grid[label]["last_holding"])
                  + "; first failing "
                  + ", ".join(f"{v:g}" for v in vib_grid[label]["first_failing"]),
                  f"  ({amps.size * f_int.size} rollouts)", ""]
    for label, name in PUSH.items():
        base = jb.paper_scenario(name, **extra)
        bases["push " + label] = base
        push_traced[label] = jb.boundary(base, "push.amplitude", {"push.frequency": f_ext},
                                         bracket=(10.0, 16000.0), tol=10.0, progress=show)
        lines += [f"push, {label}:", push_traced[label].table(), ""]
    fig = plots.fig_boundary(vib_traced, vib_grid)
    fig.savefig(out / "boundary.png", dpi=90)
    plots.fig_boundary(push_traced).savefig(out / "boundary_push.png", dpi=90)
    plots.fig_sweep_maps(grids, "vibration.amplitude", "vibration.frequency",
                         boundaries=vib_traced).savefig(out / "boundary_maps.png", dpi=90)
    text = "\n".join(lines)
    print(text)
    (out / "boundary.txt").write_text(text + "\n")
    md = []
    for title, res, base in (
            ("vibration boundary, task space", vib_traced["task space"], bases["task space"]),
            ("push boundary, task space", push_traced["task space"], bases["push task space"])):
        if not (res.status == "found").any():
            continue
        show(f"sensitivity of the {title} ...")
        md += [f"### {title}", "", boundaries.sensitivity_table(
            res, boundaries.sensitivity(res, base), top=8), ""]
    (out / "boundary_sensitivity.md").write_text("\n".join(md))
    print("\n".join(md))


if __name__ == "__main__":
    main()
