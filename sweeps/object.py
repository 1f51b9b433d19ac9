"""Sensitivity of the paper's claims to the object's unstated parameters (PAPER_NOTES 5).

Sweeps ball stiffness k and hand distance p* for all four paper scenarios and prints, for each
condition, whether claims (i)-(iv) hold (see jaxbiman.reproduce.claims).
"""

import argparse

import jax
import numpy as np

import jaxbiman as jb
from jaxbiman import progress
from jaxbiman.metrics import to_json
from jaxbiman.reproduce import claims

jax.config.update("jax_enable_x64", True)  # the paper's numbers are float64


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--out", default=None,
                   help="output folder (default: out/sweeps/object; with --quick, "
                        "out/sweeps/object-quick)")
    p.add_argument("--quick", action="store_true", help="2 x 2 grid")
    a = p.parse_args(argv)
    a.out = a.out or f"out/sweeps/object{'-quick' if a.quick else ''}"  # apart from full runs
    show = progress.printer()
    ks = np.array([500.0, 2000.0]) if a.quick else np.array([250, 500, 1000, 2000, 4000.0])
    ps = np.array([0.47, 0.49]) if a.quick else np.array([0.46, 0.47, 0.48, 0.49])
    axes = {"ball.stiffness": ks, "hand_distance": ps}
    res = {}
    for name in jb.PAPER_SCENARIOS:
        res[name] = jb.run_sweep(jb.paper_scenario(name), axes, out=f"{a.out}/{name}", chunk=32,
                                 progress=show)
        show.close()
    n = len(res["task_space"]["completed"])
    keys = [f.name for f in jb.Summary.__dataclass_fields__.values()]
    print("     k      p*   (i)  (ii) (iii) (iv)  K ratio  D ratio")
    for i in range(n):
        s = {name: to_json(jb.Summary(**{k: r[k][i] for k in keys})) for name, r in res.items()}
        c = claims(s)
        ratios = c[2]["measured"].split("peak K ")[1].split(",")[:2]
        print(f"{res['task_space']['axis:ball.stiffness'][i]:6.0f} "
              f"{res['task_space']['axis:hand_distance'][i]:6.2f}  "
              + "  ".join(f"{'yes' if x['holds'] else 'no ':>4}" for x in c)
              + f"  {ratios[0]:>7} {ratios[1].replace('peak D ', ''):>8}")


if __name__ == "__main__":
    main()
