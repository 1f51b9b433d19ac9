"""The paper's two studies (Secs. IV and V) on the built-in defaults: figures, tables, JSON."""

from __future__ import annotations

import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ..arms import robot
from ..engine.scenarios import PAPER_SCENARIOS, Scenario, arm_pair, paper_scenario
from ..engine.simulate import rollout
from ..models import metrics
from ..views import plots

__all__ = ["scenario_config", "claims", "effort_shares", "paper_figures", "run_reproduction",
           "format_table"]


def scenario_config(sc) -> dict:
    """Every parameter of a scenario as nested plain Python (static fields included); the same
    as :meth:`Scenario.to_dict`."""
    return sc.to_dict()


def _ratio(a, b):
    return float(a) / float(b) if float(b) != 0 else float("inf")


def claims(s: dict) -> list[dict]:
    """The paper's claims (i)-(iv) against the measured summaries (``to_json`` dicts).

    Each claim is a dict: ``claim`` (the paper's words), ``measured`` (one line), ``holds``
    (bool) and ``figures`` (the numbers behind the verdict: ratios are task space / hybrid);
    claim (iii) adds ``ten_times`` and claim (iv) ``adaptive_holds`` (the adaptive terms alone).
    """
    na, ts, te, hy = (s[k] for k in PAPER_SCENARIOS)
    rms = lambda d: float(np.mean(d["rms_tracking_error"]))
    per_axis = lambda d, key: np.mean(np.asarray(d[key])[:, :3], axis=0)  # x, y, z over arms
    xyz = lambda d, key: float(np.mean(per_axis(d, key)))
    ratios = {}
    for name, key in (("peak_K", "peak_stiffness_diag"), ("peak_D", "peak_damping_diag"),
                      ("mean_K", "mean_abs_stiffness_diag"), ("mean_D", "mean_abs_damping_diag")):
        ratios[name] = _ratio(xyz(te, key), xyz(hy, key))
        ratios[name + "_xyz"] = [_ratio(a, b) for a, b in zip(per_axis(te, key),
                                                             per_axis(hy, key), strict=True)]
    k_peak, d_peak, k_mean, d_mean = (ratios[k] for k in ("peak_K", "peak_D", "mean_K",
                                                          "mean_D"))
    eff = _ratio(np.sum(te["effort"]), np.sum(hy["effort"]))
    adapt = _ratio(np.sum(te["adaptive_effort"]), np.sum(hy["adaptive_effort"]))
    fail = na["failure"] or "none"
    when = f" at {na['failure_time_s']:.3f} s" if na["failure_time_s"] is not None else ""
    both = te["completed"] and hy["completed"]
    return [
        dict(claim="(i) without adaptation the task fails; task-space adaptation completes it "
                   "with small tracking error (Fig. 4)",
             measured=f"no adaptation: failure {fail}{when}; task space: "
                      f"{'completed' if ts['completed'] else 'failed'}, "
                      f"RMS ‖ε_x‖ {rms(ts):.3f}, RMS position error "
                      f"{1e3 * float(np.mean(ts['rms_position_error_m'])):.1f} mm",
             holds=(not na["completed"]) and ts["completed"],
             figures=dict(no_adaptation_failure=na["failure"],
                          no_adaptation_failure_time_s=na["failure_time_s"],
                          task_space_completed=ts["completed"], task_space_rms_eps=rms(ts),
                          task_space_rms_position_mm=1e3 * float(
                              np.mean(ts["rms_position_error_m"])))),
        dict(claim="(ii) under the external push, hybrid control tracks better than task space "
                   "alone (Fig. 7)",
             measured=f"RMS ‖ε_x‖ task space {rms(te):.3f} vs hybrid {rms(hy):.3f} "
                      f"(ratio {_ratio(rms(te), rms(hy)):.2f})",
             holds=both and rms(hy) < rms(te),
             figures=dict(task_failure=te["failure"], task_failure_time_s=te["failure_time_s"],
                          hybrid_failure=hy["failure"],
                          hybrid_failure_time_s=hy["failure_time_s"],
                          rms_task=rms(te), rms_hybrid=rms(hy),
                          rms_ratio=_ratio(rms(te), rms(hy)))),
        dict(claim="(iii) hybrid adapted stiffness and damping are lower, 'by more than ten "
                   "times' (Fig. 8)",
             measured=f"task/hybrid ratio, x-y-z mean: peak K {k_peak:.2f}x, peak D "
                      f"{d_peak:.2f}x, time-mean K {k_mean:.2f}x, time-mean D {d_mean:.2f}x",
             holds=both and k_peak > 1 and d_peak > 1,
             ten_times=both and min(k_peak, d_peak) > 10,
             figures=ratios),
        dict(claim="(iv) hybrid control needs less effort than task space alone (Figs. 8-9)",
             measured=f"integral ||tau_u||^2 dt task/hybrid {eff:.2f}x; adaptive terms only "
                      f"{adapt:.2f}x",
             holds=both and eff > 1, adaptive_holds=both and adapt > 1,
             figures=dict(effort_ratio=eff, adaptive_effort_ratio=adapt)),
    ]


def effort_shares(sc: Scenario, log) -> dict:
    """Where the effort integral_0^T ||tau_u||^2 dt goes, as shares of it (summed over both arms):
    gravity G(q), the adapted feedforward terms (task space J^T(-F_x), joint space -tau_sh),
    gravity and feedforward together, the basic controller (eq. (14)) and the adaptive terms
    (tau_x + tau_j). Parts overlap and partly cancel, so shares need not add up to 1."""
    arms = arm_pair(sc)  # each base frame has the world's orientation (yaw folded in)
    per_arm = lambda f: jax.vmap(lambda q: jax.vmap(f)(arms, q))(log.q)  # over time and arms
    gravity = per_arm(robot.gravity_torque)
    J = per_arm(robot.jacobian)  # (N, 2, 6, n), world orientation
    task_ff = -jnp.einsum("tajn,taj->tan", J, log.force)
    joint_ff = -log.joint_force
    live = np.asarray(log.alive, float)[:, None, None]
    total = float(np.sum(live * np.asarray(log.tau) ** 2))
    share = lambda x: float(np.sum(live * np.asarray(x) ** 2)) / total
    return dict(gravity=share(gravity), task_feedforward=share(task_ff),
                joint_feedforward=share(joint_ff),
                gravity_and_feedforward=share(gravity + task_ff + joint_ff),
                basic=share(log.tau_basic), adaptive=share(log.tau_task + log.tau_joint))


def format_table(summaries: dict) -> str:
    """Markdown table of outcomes, one row per scenario."""
    head = ("| scenario | completed | failure | RMS ‖ε_x‖ left / right | RMS position error "
            "(mm) left / right | peak stiffness K_x, y axis, left arm (N/m) | peak damping D_x, "
            "y axis, left arm (N s/m) | effort ∫‖τ_u‖² dt left / right (N² m² s) | adaptive "
            "effort ∫‖τ_x + τ_j‖² dt left / right (N² m² s) |")
    lines = [head, "|" + "---|" * 9]
    for name, d in summaries.items():
        fail = d["failure"] or "-"
        if d["failure_time_s"] is not None:
            fail += f" at {d['failure_time_s']:.3f} s"
        r, p = d["rms_tracking_error"], np.asarray(d["rms_position_error_m"]) * 1e3
        lines.append(
            f"| {name} | {'yes' if d['completed'] else 'no'} | {fail} | {r[0]:.3f} / {r[1]:.3f} "
            f"| {p[0]:.2f} / {p[1]:.2f} | {d['peak_stiffness_diag'][0][1]:.1f} | "
            f"{d['peak_damping_diag'][0][1]:.2f} | {d['effort'][0]:.0f} / {d['effort'][1]:.0f} "
            f"| {d['adaptive_effort'][0]:.0f} / {d['adaptive_effort'][1]:.0f} |"
        )
    return "\n".join(lines)


def paper_figures(logs: dict) -> dict:
    """The paper's Figs. 4, 5, 7, 8 and 9 from the logs of the four studies ``{name: Log}``:
    ``{file name: matplotlib Figure}``."""
    return {
        "fig4_tracking.png": plots.fig_tracking(logs["no_adaptation"], logs["task_space"]),
        "fig5_task_adaptation.png": plots.fig_task_adaptation(logs["task_space"]),
        "fig7_tracking_error.png": plots.fig_tracking_norm(logs["task_space_external"],
                                                           logs["hybrid_external"]),
        "fig8_adaptation_compare.png": plots.fig_adaptation_compare(
            logs["task_space_external"], logs["hybrid_external"]),
        "fig9_joint_adaptation.png": plots.fig_joint_adaptation(logs["hybrid_external"]),
    }


def run_reproduction(out: str | Path = "out/reproduce", progress=print, law_form="per_step",
                     figures: bool = True, base: Scenario | None = None, **overrides) -> dict:
    """Run the four paper scenarios, write figures, ``summary.json`` and ``summary.md`` to out.

    Returns the JSON document as a dict. ``base`` and ``overrides`` go to
    :func:`paper_scenario` (``base``: the arm, ball, trajectory, limits and timing of every
    study, e.g. ``Scenario.from_dict`` of a file). Turns on
    float64 for the process (the reference numbers are float64): call it before other JAX work.
    """
    jax.config.update("jax_enable_x64", True)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    logs, summaries, configs = {}, {}, {}
    for i, name in enumerate(PAPER_SCENARIOS, 1):
        sc: Scenario = paper_scenario(name, base, law_form=law_form, **overrides)
        t0 = time.perf_counter()
        log = jax.block_until_ready(rollout(sc))
        elapsed = time.perf_counter() - t0
        summaries[name] = metrics.to_json(metrics.summarise(log))
        logs[name] = log
        configs[name] = scenario_config(sc)
        d = summaries[name]
        status = "completed" if d["completed"] else f"{d['failure']} at {d['failure_time_s']:.3f} s"
        progress(f"[{i}/{len(PAPER_SCENARIOS)}] {name:20s} {status:20s} "
                 f"({sc.n_steps} steps in {elapsed:.2f} s incl. compile)")
    shares = {name: effort_shares(paper_scenario(name, base, law_form=law_form, **overrides),
                                  logs[name])
              for name in ("task_space_external", "hybrid_external")}
    doc = {"scenarios": summaries, "claims": claims(summaries), "effort_shares": shares,
           "config": configs}
    (out / "summary.json").write_text(json.dumps(doc, indent=1))
    table = format_table(summaries)
    claim_lines = ["| claim | measured | holds |", "|---|---|---|"]
    for c in doc["claims"]:
        mark = "yes" if c["holds"] else "no"
        if "ten_times" in c:
            mark += "; more than 10x: " + ("yes" if c["ten_times"] else "no")
        if "adaptive_holds" in c:
            mark += "; adaptive terms alone: " + ("yes" if c["adaptive_holds"] else "no")
        claim_lines.append(f"| {c['claim']} | {c['measured']} | {mark} |")
    share_lines = ["| scenario | gravity | adapted feedforward (task; joint) | gravity + "
                   "feedforward | basic, eq. (14) | adaptive terms |", "|---|---|---|---|---|---|"]
    for name, f in shares.items():
        share_lines.append(
            f"| {name} | {f['gravity']:.0%} | {f['task_feedforward']:.0%}; "
            f"{f['joint_feedforward']:.0%} | {f['gravity_and_feedforward']:.0%} | "
            f"{f['basic']:.0%} | {f['adaptive']:.0%} |")
    md = ("# jaxbiman reproduction\n\n## Outcomes\n\n"
          + "ε_x = de_x/dt + κ e_x is the paper's sliding variable, eq. (19) (κ = 20 at the "
          "paper's gains; units "
          "m/s and rad/s mixed, so it is reported as a plain number); the position error "
          "‖x − x*‖ is in mm.\n\n" + table + "\n\n## The paper's claims\n\n"
          + "\n".join(claim_lines)
          + "\n\n## Effort: shares of ∫‖τ_u‖² dt (both arms)\n\n"
          + "Each column is ∫‖part‖² dt over ∫‖τ_u‖² dt. The parts overlap (gravity and "
          "feedforward are inside the basic torque) and their cross terms, which can be "
          "negative, are not counted, so a row need not add up to 100 %.\n\n"
          + "\n".join(share_lines) + "\n")
    (out / "summary.md").write_text(md)
    if figures:
        progress("writing figures")
        for fname, fig in paper_figures(logs).items():
            fig.savefig(out / fname, dpi=110)
            plots.plt.close(fig)
        progress("writing animations")
        for name in PAPER_SCENARIOS:  # one short GIF per scenario (30 frames, ~0.3 MB)
            sc = paper_scenario(name, base, law_form=law_form, **overrides)
            plots.save_gif(plots.animate(logs[name], sc, frames=30, title=name),
                           out / f"animation_{name}.gif")
    progress(table)
    progress("\n".join(claim_lines))
    progress(f"wrote {out}/summary.json, summary.md"
             + (", figures and animations" if figures else ""))
    return doc
