"""Sensitivity of the paper's claims to the object's unstated parameters (PAPER_NOTES 5).

Sweeps ball stiffness k, the springs' natural length l and the hand distance p* for all four
paper scenarios and prints, for each condition, the squeeze k (l - p*/2) with which the hands
hold the ball and whether claims (i)-(iv) hold (see jaxbiman.studies.reproduce.claims). The spring
is 3-D and isotropic: besides the squeeze along the grasp axis it couples the hands sideways.
"""

import argparse
from pathlib import Path

import jax
import numpy as np

import jaxbiman as jb
from jaxbiman import progress
from jaxbiman.models.metrics import to_json
from jaxbiman.studies.reproduce import claims

jax.config.update("jax_enable_x64", True)  # the paper's numbers are float64
jb.use_compilation_cache()  # a re-run loads its compiled programs


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--out", default=None,
                   help="output folder (default: out/sweeps/object; with --quick, "
                        "out/sweeps/object-quick)")
    p.add_argument("--quick", action="store_true", help="2 x 2 x 2 grid")
    a = p.parse_args(argv)
    a.out = a.out or f"out/sweeps/object{'-quick' if a.quick else ''}"  # apart from full runs
    show = progress.printer()
    ks = np.array([500.0, 2000.0]) if a.quick else np.array([250, 500, 1000, 2000, 4000.0])
    ls = np.array([0.24, 0.25]) if a.quick else np.array([0.24, 0.245, 0.25, 0.26])
    ps = np.array([0.47, 0.49]) if a.quick else np.array([0.46, 0.47, 0.48, 0.49])
    axes = {"ball.stiffness": ks, "ball.natural_length": ls, "hand_distance": ps}
    res = {}
    for name in jb.PAPER_SCENARIOS:
        res[name] = jb.run_sweep(jb.paper_scenario(name), axes, out=f"{a.out}/{name}", chunk=64,
                                 progress=show)
        show.close()
    n = len(res["task_space"]["completed"])
    keys = jb.Summary.names()
    lines = ["     k      l     p*  squeeze (N)  (i)  (ii) (iii) (iv)  K ratio  D ratio"]
    for i in range(n):
        s = {name: to_json(jb.Summary(**{k: r[k][i] for k in keys})) for name, r in res.items()}
        c = claims(s)
        k, l, p_star = (res["task_space"][f"axis:{x}"][i] for x in axes)
        lines.append(f"{k:6.0f} {l:6.3f} {p_star:6.2f} {k * (l - p_star / 2):11.1f}  "
                     + "  ".join(f"{'yes' if x['holds'] else 'no ':>4}" for x in c)
                     + f"  {c[2]['figures']['peak_K']:6.1f}x {c[2]['figures']['peak_D']:7.1f}x")
    print("\n".join(lines))
    (Path(a.out) / "object.txt").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
