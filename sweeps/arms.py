"""Do the paper's claims hold on other arms? The four studies on two PUMA 560s, two UR5s and two
Pandas (jaxbiman.arms: the paper's per-joint numbers by joint role, disturbances scaled by
payload), each over a grid of conditions so a verdict is a share with spreads, not one run.

* claim (i): no adaptation vs task space, vibration amplitude x {0.5, 1, 2} (of the arm's
  scaled 10 N) x frequency {50, 100} Hz;
* claims (ii)-(iv): task space vs hybrid under the push, amplitude x {0.4, 1, 2} (of the
  scaled 50 N) x frequency {0.5, 1, 3, 7, 10} Hz.

Every study of one arm is one batched call of the fast engine (one compile per arm). Writes
arms.md (the verdict table) and arms.json to the output folder.
"""

import argparse
import json
import time
from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import jaxbiman as jb

jax.config.update("jax_enable_x64", True)  # the paper's numbers are float64
jb.use_compilation_cache()  # a re-run loads its compiled programs

ARMS = ("puma560", "ur5", "panda")
VIB = [(a, f) for a in (0.5, 1.0, 2.0) for f in (50.0, 100.0)]
PUSH = [(a, f) for a in (0.4, 1.0, 2.0) for f in (0.5, 1.0, 3.0, 7.0, 10.0)]


def conditions(arm: str, n_steps: int | None):
    """The (study, relative amplitude, frequency) list and its scenarios for one arm."""
    kw = {} if arm == "puma560" else {"arm": arm}
    if n_steps:
        kw["n_steps"] = n_steps
    rows, scs = [], []
    for studies, part, grid in ((("no_adaptation", "task_space"), "vibration", VIB),
                                (("task_space_external", "hybrid_external"), "push", PUSH)):
        for study in studies:
            base = jb.paper_scenario(study, **kw)
            amplitude = getattr(base, part).amplitude
            for a, f in grid:
                rows.append((study, a, f))
                scs.append(base.replace(**{f"{part}__amplitude": a * amplitude,
                                           f"{part}__frequency": f}))
    return rows, scs


def run_arm(arm: str, n_steps: int | None) -> dict:
    rows, scs = conditions(arm, n_steps)
    batched = jax.tree_util.tree_map(lambda *x: jnp.stack([jnp.asarray(v) for v in x]), *scs)
    t0 = time.perf_counter()
    out = jax.jit(jax.vmap(partial(jb.evaluate, engine="fast")))(batched)
    out = jax.tree_util.tree_map(np.asarray, out)
    wall = time.perf_counter() - t0
    get = lambda study, key: np.array([out[key][i] for i, r in enumerate(rows)
                                       if r[0] == study])
    xyz = lambda v: v[:, :, :3].mean(axis=(1, 2))  # x, y, z over both arms
    na_ok, ts_ok = get("no_adaptation", "completed"), get("task_space", "completed")
    te_ok, hy_ok = get("task_space_external", "completed"), get("hybrid_external", "completed")
    both = te_ok & hy_ok
    pos = lambda s: get(s, "rms_position_error_m").mean(axis=1) * 1e3
    ratio = lambda key: xyz(get("task_space_external", key)) / xyz(get("hybrid_external", key))
    effort = (get("task_space_external", "effort").sum(axis=1)
              / get("hybrid_external", "effort").sum(axis=1))
    k_ratio, d_ratio = ratio("peak_stiffness_diag"), ratio("peak_damping_diag")
    spread = lambda x: [float(np.min(x)), float(np.median(x)), float(np.max(x))] if len(x) \
        else [None] * 3
    return {
        "arm": arm, "joints": int(scs[0].arm.n), "wall_s": wall,
        "vibration": {"conditions": len(VIB), "no_adaptation_fails": int((~na_ok).sum()),
                      "task_space_completes": int(ts_ok.sum()),
                      "claim_i_holds": int(((~na_ok) & ts_ok).sum()),
                      "task_space_position_mm": spread(pos("task_space")[ts_ok])},
        "push": {"conditions": len(PUSH), "both_complete": int(both.sum()),
                 "task_space_completes": int(te_ok.sum()), "hybrid_completes": int(hy_ok.sum()),
                 "claim_ii_holds": int((both & (pos("hybrid_external")
                                                < pos("task_space_external"))).sum()
                                       + (hy_ok & ~te_ok).sum()),
                 "position_mm_task": spread(pos("task_space_external")[both]),
                 "position_mm_hybrid": spread(pos("hybrid_external")[both]),
                 "claim_iii_holds": int((both & (k_ratio > 1) & (d_ratio > 1)).sum()),
                 "claim_iii_ten_times": int((both & (k_ratio > 10) & (d_ratio > 10)).sum()),
                 "peak_K_ratio": spread(k_ratio[both]), "peak_D_ratio": spread(d_ratio[both]),
                 "claim_iv_holds": int((both & (effort > 1)).sum()),
                 "effort_ratio": spread(effort[both])},
        "rows": [dict(study=r[0], relative_amplitude=r[1], frequency=r[2],
                      completed=bool(out["completed"][i]),
                      rms_position_error_mm=float(out["rms_position_error_m"][i].mean() * 1e3))
                 for i, r in enumerate(rows)],
    }


def table(results) -> str:
    f = lambda s: "-" if s[0] is None else f"{s[0]:.2f} / {s[1]:.2f} / {s[2]:.2f}"
    lines = ["| arm | joints | (i) no adaptation fails, task space completes | (ii) hybrid tracks "
             "better | position error mm, task / hybrid (median) | (iii) K and D lower "
             "(> 10x) | peak K ratio min / median / max | peak D ratio | (iv) less effort | "
             "effort ratio min / median / max |", "|" + "---|" * 10]
    for r in results:
        v, p = r["vibration"], r["push"]
        lines.append(
            f"| {r['arm']} | {r['joints']} | {v['claim_i_holds']} of {v['conditions']} | "
            f"{p['claim_ii_holds']} of {p['conditions']} | "
            f"{p['position_mm_task'][1]:.1f} / {p['position_mm_hybrid'][1]:.1f} | "
            f"{p['claim_iii_holds']} ({p['claim_iii_ten_times']}) of {p['both_complete']} | "
            f"{f(p['peak_K_ratio'])} | {f(p['peak_D_ratio'])} | {p['claim_iv_holds']} of "
            f"{p['both_complete']} | {f(p['effort_ratio'])} |")
    return "\n".join(lines)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--out", default=None, help="output folder (default: out/sweeps/arms)")
    p.add_argument("--quick", action="store_true", help="a 0.5 s horizon (a smoke test)")
    a = p.parse_args(argv)
    out = Path(a.out or f"out/sweeps/arms{'-quick' if a.quick else ''}")
    out.mkdir(parents=True, exist_ok=True)
    results = []
    for arm in ARMS:
        print(f"{arm}: {2 * len(VIB) + 2 * len(PUSH)} runs in one batch", flush=True)
        results.append(run_arm(arm, 500 if a.quick else None))
        print(f"  done in {results[-1]['wall_s']:.0f} s (compile included)", flush=True)
    (out / "arms.json").write_text(json.dumps(results, indent=1))
    md = table(results)
    (out / "arms.md").write_text(
        "# The paper's claims on other arms\n\n`python sweeps/arms.py`; conditions: claim (i) "
        "vibration x {0.5, 1, 2} of the arm's scaled 10 N at {50, 100} Hz; claims (ii)-(iv) "
        "push x {0.4, 1, 2} of the scaled 50 N at {0.5, 1, 3, 7, 10} Hz. Ratios are task "
        "space / hybrid (x-y-z mean of both arms' peak |diag K_x|, |diag D_x|; effort "
        "integral ||tau_u||^2 dt), over the conditions where both complete.\n\n" + md + "\n")
    print(md)


if __name__ == "__main__":
    main()
