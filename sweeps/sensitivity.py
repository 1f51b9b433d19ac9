"""Sensitivity of tracking error and effort to every gain at the paper's values (Sec. V).

d(RMS pose error)/d log(gain) and d(effort)/d log(gain) for every entry of every gain of the
hybrid controller, by autodiff through the 4.8 s rollout, each checked against central finite
differences; writes sensitivity.md (a table) and sensitivity.json.
"""

import argparse
import json
from pathlib import Path

import jax

import jaxbiman as jb
from jaxbiman.studies.tuning import sensitivity

jax.config.update("jax_enable_x64", True)  # the paper's numbers are float64
jb.use_compilation_cache()  # a re-run loads its compiled programs


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--out", default=None,
                   help="output folder (default: out/sweeps/sensitivity; with --quick, "
                        "out/sweeps/sensitivity-quick)")
    p.add_argument("--scenario", default="hybrid_external", choices=jb.PAPER_SCENARIOS)
    p.add_argument("--quick", action="store_true", help="0.2 s horizon")
    a = p.parse_args(argv)
    a.out = a.out or f"out/sweeps/sensitivity{'-quick' if a.quick else ''}"
    sc = jb.paper_scenario(a.scenario, **({"n_steps": 200} if a.quick else {}))
    paths = [g for g in jb.tuning.GAINS if float(jax.numpy.min(jb.scenarios.get_path(sc, g))) > 0]
    rows = sensitivity(sc, paths)
    worst = max(abs(r["d_error"] - r["fd_error"]) / max(abs(r["fd_error"]), 1e-12) for r in rows
                if abs(r["fd_error"]) > 1e-12)
    lines = [f"# Sensitivity at the paper's gains: {a.scenario}, {sc.n_steps} control steps", "",
             "Per entry of each gain: d(RMS pose error, m, mean of the hands: position and "
             "0.1 m/rad x orientation, a measure no gain redefines) / d log(gain) and "
             "d(effort, both arms, N^2 m^2 s) / d log(gain); autodiff (AD) through the rollout "
             f"and central finite differences (FD). Largest relative AD-FD difference in the "
             f"error column: {worst:.1e}.", "",
             "| gain | entry | value | d error (AD) | d error (FD) | d effort (AD) | "
             "d effort (FD) |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['path']} | {r['index'] or '-'} | {r['value']:g} | {r['d_error']:.3e} | "
                     f"{r['fd_error']:.3e} | {r['d_effort']:.3e} | {r['fd_effort']:.3e} |")
    out = Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "sensitivity.md").write_text("\n".join(lines) + "\n")
    (out / "sensitivity.json").write_text(json.dumps(rows, indent=1))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
