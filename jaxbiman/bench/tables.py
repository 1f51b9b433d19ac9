"""Markdown tables of a bench result."""

from __future__ import annotations

__all__ = ["table", "format_table", "format_side_by_side"]

def table(headers, rows) -> str:
    cells = [[str(c) for c in r] for r in rows]
    widths = [max(len(h), *(len(r[i]) for r in cells)) if cells else len(h)
              for i, h in enumerate(headers)]
    line = lambda r: "| " + " | ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) + " |"
    sep = "|" + "|".join("-" * (w + 2) for w in widths) + "|"
    return "\n".join([line(headers), sep, *(line(r) for r in cells)])


def _s(x) -> str:
    return "-" if x is None else f"{x:.3g} s" if x >= 0.1 else f"{1e3 * x:.3g} ms"


def _n(x) -> str:
    return "-" if x is None else f"{x:,.0f}"


def _us(x) -> str:
    return "-" if x is None else f"{x:.2f}" if x < 100 else f"{x:.0f}"


def _mib(m, key="temp_size_in_bytes") -> str:
    return "n/a" if not m else f"{m[key] / 2**20:.1f} MiB"


_THROUGHPUT = ["compile", "run", "two-arm steps/s", "µs per two-arm step", "completed"]


def _throughput(head, x) -> list:
    """A batched-throughput row: ``head`` then the :data:`_THROUGHPUT` columns of ``x``."""
    if "error" in x:
        return head + ["-", "-", "-", "-", x["error"]]
    return head + [_s(x["compile_s"]), _s(x["median_s"]), _n(x["steps_per_s"]),
                   _us(x["us_per_step"]), f"{x['completed_fraction']:.0%}"]


def format_table(results: dict) -> str:
    """Markdown tables of a :func:`run_bench` result."""
    env = results["environment"]
    out = [f"## jaxbiman bench ({results['mode']})", "",
           f"{env['platform']}, {env['processor']}, {env['cpus_usable']} of {env['cpu_count']} "
           f"CPUs usable; Python {env['python']}, jax {env['jax']} (jaxlib {env['jaxlib']}), "
           f"backend {env['backend']}, dtype {env['dtype']}; "
           f"pinocchio {env['pinocchio'] or 'not installed'}; "
           f"mujoco {env.get('mujoco') or 'not installed'}; XLA_FLAGS "
           f"`{env.get('xla_flags') or '(none)'}`. Times: median of the repeats after a "
           "warm-up."]

    r = results.get("rollout")
    if r:
        out += ["", f"### 1. One paper rollout: {r['scenario']}, {r['control_steps']} control "
                f"steps, two arms (completed: {r['completed']})", ""]
        rows = [[name, _s(r[name]["compile_s"]), _s(r[name]["median_s"]),
                 _n(r[name]["steps_per_s"]), r[name]["repeats"]]
                for name in ("evaluate", "rollout", "evaluate_fast") if name in r]
        out.append(table(["path", "compile", "run", "two-arm steps/s", "repeats"], rows))
        out.append("\nevaluate / rollout = metrics only / with the full log, reference engine "
                   "(the default for one unbatched run); evaluate_fast = the batched engine's "
                   "kernels on one rollout.")

    b = results.get("batch")
    if b:
        out += ["", f"### 2. Batched throughput: vmap of evaluate, {b['horizon_steps']}-step "
                f"horizon (shortened from 4800), {b['vary']}", ""]
        rows = [_throughput([x.get("engine", "reference"), x.get("dtype", "float64"),
                             x.get("devices", 1), x["batch"]], x) for x in b["rows"]]
        out.append(table(["engine", "dtype", "devices", "batch"] + _THROUGHPUT, rows))
        out.append("\nDevices > 1: one XLA:CPU device per core (`jax_num_cpu_devices`), the "
                   "batch sharded over them, measured in a fresh process.")

    a = results.get("arms")
    if a:
        out += ["", f"### 7. The shipped arms: batched fast engine, {a['horizon_steps']}-step "
                f"horizon, {a['vary']}, float64", ""]
        rows = [_throughput([x["arm"], x.get("joints", "-"), x.get("devices", 1), x["batch"]],
                            x) for x in a["rows"]]
        out.append(table(["arm", "joints", "devices", "batch"] + _THROUGHPUT, rows))

    g = results.get("gradient")
    if g:
        out += ["", f"### 3. Gradient: d {g['loss']} / d {g['wrt']}, {g['control_steps']} "
                "control steps", ""]
        rows = []
        for name, label in (("forward", "forward (loss only)"), ("grad", "grad"),
                            ("grad_checkpointed", "grad, jax.checkpoint per step")):
            x = g.get(name, {})
            if "error" in x or not x:
                rows.append([label, "-", "-", "-", x.get("error", "n/a (engine option pending)"),
                             "-"])
                continue
            ratio = x.get("ratio_to_forward")
            rows.append([label, _s(x["compile_s"]), _s(x["median_s"]),
                         "1" if ratio is None else f"{ratio:.2f}", _mib(x["memory"]),
                         _mib(x["memory"], "peak_estimate_bytes")])
        out.append(table(["pass", "compile", "run", "x forward", "XLA temp memory",
                           "temp+args+out"], rows))
        if g.get("batched"):
            out += ["", "Batched gradient, d mean(rms_tracking_error) / d q_stiffness over a vmap "
                    "of the evaluate, jax.checkpoint per step:", ""]
            rows = [[r["engine"], f"{r['batch']} x {r['control_steps']}",
                     _s(r["forward"]["compile_s"]), _s(r["forward"]["median_s"]),
                     _s(r["grad"]["compile_s"]), _s(r["grad"]["median_s"]),
                     f"{r['ratio_to_forward']:.2f}", _mib(r["grad"]["memory"])]
                    for r in g["batched"]]
            out.append(table(["engine", "batch x steps", "forward compile", "forward run",
                               "grad compile", "grad run", "x its forward", "XLA temp memory"],
                              rows))
            if "max_rel_diff_to_reference" in g["batched"][-1]:
                out.append(f"\nFast-engine gradient = reference-engine gradient to "
                           f"{g['batched'][-1]['max_rel_diff_to_reference']:.1e} (relative).")
        if "checkpoint_max_rel_diff" in g:
            out.append(f"\nCheckpointed gradient = plain gradient to "
                       f"{g['checkpoint_max_rel_diff']:.1e} (relative); {g['checkpoint_note']}.")

    d = results.get("dynamics")
    if d:
        out += ["", "### 4. Dynamics per call, µs (one PUMA 560, float64)", ""]
        rows = [[x["function"], _us(x["single_call_us"]), _us(x["in_scan_us"]),
                 _us(x["vmap_per_element_us"]),
                 f"{x['pinocchio']}: {_us(x['pinocchio_call_us'])}"
                 if x["pinocchio_call_us"] is not None else f"{x['pinocchio']}: -"]
                for x in d["rows"]]
        out.append(table(["function", "jitted single call", f"in jitted scan ({d['scan_calls']})",
                           f"vmap {d['batch']} per element", "Pinocchio call from Python"], rows))
        out.append("\nSingle call includes Python dispatch. arm_terms = frames, end-effector "
                   "Jacobian, M, G and link geometry; Pinocchio's computeAllTerms also gives "
                   "C qd + G, the Jacobians and more. coriolis_matrix builds C by autodiff of M "
                   "(the hot path uses the analytic velocity product instead).")

    p = results.get("pinocchio")
    if p:
        out += ["", f"### 5. One arm, computed torque, {p['steps']} steps at 1 ms: "
                "Pinocchio (Python loop) vs jaxbiman (jitted scan)", ""]
        rows = [["jaxbiman (lax.scan, arm_terms)", _s(p["jaxbiman"]["median_s"]),
                 _n(p["jaxbiman"]["steps_per_s"]), f"{p['jaxbiman']['final_error_rad']:.1e}"]]
        pp = p["pinocchio"]
        if "error" in pp:
            rows.append([pp["error"], "-", "-", "-"])
        else:
            rows.append([f"Pinocchio {pp['version']} (Python loop)", _s(pp["median_s"]),
                         _n(pp["steps_per_s"]), f"{pp['final_error_rad']:.1e}"])
        out.append(table(["implementation", "run", "steps/s", "final max abs(q - q*), rad"], rows))
        out.append(f"\nLaw: {p['control_law']}; Kp = {p['gains']['kp']:g}, "
                   f"Kd = {p['gains']['kd']:g}. jaxbiman compile {_s(p['jaxbiman']['compile_s'])}.")
        if "max_abs_q_diff_rad" in p:
            c = p["model_check"]["max_abs_diff"]
            out.append(
                f"Trajectories agree: max |q_pin - q_jax| = {p['max_abs_q_diff_rad']:.1e} rad; "
                f"jaxbiman/Pinocchio speed = {p['speed_ratio_jax_over_pin']:.2f}x. Model check "
                f"({p['model_check']['samples']} random states): M {c['mass']:.1e}, "
                f"G {c['gravity']:.1e}, C qd + G {c['bias']:.1e}, aba {c['forward']:.1e}, "
                f"hot-path C qd {c['velocity_product']:.1e} and C v {c['coriolis_times']:.1e}; "
                f"Pinocchio's computeCoriolisMatrix vs jaxbiman's Christoffel C "
                f"{c['coriolis']:.1e}.")
    r = results.get("robust")
    if r:
        out += ["", f"### 6. One robust tuning update: value_and_grad of the RobustObjective, "
                f"{r['n_gains']} log-gains, batch {r['batch']} x {r['control_steps']} steps "
                "(reference engine)", ""]
        rows = []
        for key, label in (("forward", "batched forward (cost only)"),
                           ("update", "update, jax.checkpoint per step"),
                           ("update_no_checkpoint", "update, plain reverse mode (compiled only)")):
            x = r[key]
            ran = "median_s" in x
            ratio = "1" if key == "forward" else (f"{r['ratio_to_forward']:.2f}" if ran else "-")
            rows.append([label, _s(x["compile_s"]), _s(x["median_s"]) if ran else "not run",
                         ratio, _mib(x["memory"]), _mib(x["memory"], "peak_estimate_bytes")])
        out.append(table(["pass", "compile", "run", "x forward", "XLA temp memory",
                           "temp+args+out"], rows))
    m = results.get("mujoco")
    if m and "error" in m:
        out += ["", f"### 8. MuJoCo side by side: {m['error']}"]
    elif m:
        mj, c = m["mujoco"], m["check"]
        out += ["", f"### 8. MuJoCo {mj['version']} side by side, the same two PUMA 560s, "
                f"float64, {m['cores']} cores", "",
                f"The MJCF model (generated from the arms' parameters) against jaxbiman at "
                f"random states, largest relative difference: M {c['mass']:.1e}, C qd + G "
                f"{c['bias']:.1e}, G {c['gravity']:.1e}; hand positions {c['hand']:.1e} m.", ""]
        rows = [[r["path"], r["threads"], f"{r['batch']} x {r['steps']}", _s(r["median_s"]),
                 _n(r["steps_per_s"])] for r in mj["rows"]]
        b = m["batched"]
        rows.append(["jaxbiman, batched fast engine (full scenario)", b.get("devices", "-"),
                     f"{b['batch']} x {b.get('control_steps', '-')}",
                     _s(b.get("median_s")), _n(b.get("steps_per_s"))])
        for engine, x in m["single"].items():
            rows.append([f"jaxbiman, one rollout, {engine} engine (full scenario)", 1,
                         f"1 x {x['steps']}", _s(x["median_s"]), _n(x["steps_per_s"])])
        out.append(table(["path", "threads / devices", "batch x steps", "run",
                          "two-arm steps/s"], rows))
        r = m["ratios"]
        out.append("\nRatios (jaxbiman / MuJoCo, two-arm steps/s): " + "; ".join(
            f"{k.replace('_', ' ')} {v:.2f}x" for k, v in r.items())
            + ". MuJoCo's step is physics only (two arms under open-loop torques, no "
            "controller, no ball, no metrics); jaxbiman's rows run the whole paper scenario "
            "(adaptive controller, ball, disturbances, failure checks, streamed metrics).")
    c = results.get("compile")
    if c:
        out += ["", "### 9. Compile latency: the wait for a first result (fresh processes)", "",
                "Cold: an empty persistent compilation cache; warm: a second process on that "
                "cache (XLA's compile is then a load). First result = trace and lower + "
                "compile + the first call. The programs: `jaxbiman.bench.latency`.", ""]
        rows = []
        for name in c["programs"]:
            r = c["readings"][name]
            if "error" in r:
                rows.append([name, "-", "-", "-", "-", "-", "-", r["error"]])
                continue
            cold, warm = r["cold"], r["warm"]
            rows.append([name, _n(cold["stablehlo_ops"]), _s(cold["trace_lower_s"]),
                         _s(cold["compile_s"]), _s(cold["first_result_s"]),
                         _s(warm["trace_lower_s"]), _s(warm["compile_s"]),
                         _s(warm["first_result_s"])])
        out.append(table(["program", "StableHLO ops", "cold: trace + lower", "cold: compile",
                          "cold: first result", "warm: trace + lower", "warm: load",
                          "warm: first result"], rows))
    out.append(f"\nTotal bench time {results.get('total_s', 0):.0f} s.")
    return "\n".join(out)


def _median(values) -> float:
    import statistics

    return statistics.median(values)


def _spread(values, fmt) -> str:
    """``median (min-max)`` of repeated readings, or the one reading."""
    if len(values) == 1:
        return fmt(values[0])
    return f"{fmt(_median(values))} ({fmt(min(values))}–{fmt(max(values))})"


def format_side_by_side(doc: dict, source: str = "benchmarks/side_by_side.json") -> str:
    """The headline table of a ``benchmarks/side_by_side.py`` run: each figure of this commit
    and of the earlier one, measured alternately in one run, with their ratios; MuJoCo's rows
    beside jaxbiman's batched engine. Medians over the rounds with their range."""
    env, rev = doc["environment"], doc["rev"]
    rounds = doc["rounds"]

    def each(side, figure, key="steps_per_s"):
        return [r[side][figure][key] for r in rounds]

    def ratio(a, b):
        return f"{_median(a) / _median(b):.2f}×"

    new_b, old_b = each("this", "batched"), each("rev", "batched")
    new_r, old_r = each("this", "rollout"), each("rev", "rollout")
    new_t, old_t = each("this", "tangent"), each("rev", "tangent")
    commit = (env.get("commit") or "?")[:7] + (" (uncommitted changes)" if env.get("dirty")
                                               else "")
    head = (f"One run of `python benchmarks/side_by_side.py {rev['name']}` on "
            f"{env['processor']}, {env['cpus_usable']} cores, {env['time'][:10]}: commit "
            f"{commit} against {rev['commit'][:7]}, alternating, {len(rounds)} rounds, each "
            f"figure in a fresh process; medians over the rounds (range). jax {env['jax']}, "
            f"float64, two-arm steps per second. "
            f"Batched: the fast engine's `vmap(evaluate)`, B = {doc['options']['batch']:,} "
            f"conditions x {doc['options']['batch_steps']} control steps over "
            f"{doc['options']['devices']} XLA:CPU devices; one rollout: the reference engine's "
            f"`evaluate` of the paper's hybrid scenario, {doc['options']['rollout_steps']:,} "
            f"control steps; its tangent: the same with the forward-mode derivative of its "
            f"position error along the vibration's amplitude (`jb.boundary` runs the margin's "
            f"so; the earlier commit has no margin). MuJoCo's rows are physics only (no "
            f"controller, ball or metrics), "
            f"{doc['options']['mujoco_batch']:,} x {doc['options']['mujoco_steps']:,} steps. "
            f"Every reading: `{source}`; this table, rendered from it: "
            f"`{source.removesuffix('.json')}.md`.")
    rows = [["batched, this commit", _spread(new_b, _n), ratio(new_b, old_b) + " the earlier"],
            ["batched, earlier commit", _spread(old_b, _n), ""],
            ["one rollout, this commit", _spread(new_r, _n), ratio(new_r, old_r) + " the earlier"],
            ["one rollout, earlier commit", _spread(old_r, _n), ""],
            ["one rollout's tangent (`jb.boundary`), this commit", _spread(new_t, _n),
             ratio(new_t, old_t) + " the earlier"],
            ["one rollout's tangent, earlier commit", _spread(old_t, _n), ""],
            ["batched over one rollout, this commit", "", ratio(new_b, new_r)],
            ["compile: batched / one rollout, this commit",
             f"{_spread(each('this', 'batched', 'compile_s'), lambda x: f'{x:.1f}')} s / "
             f"{_spread(each('this', 'rollout', 'compile_s'), lambda x: f'{x:.1f}')} s", ""]]
    for name in rounds[0]["mujoco"]:
        rates = [r["mujoco"][name] for r in rounds]
        rows.append([f"MuJoCo {name}", _spread(rates, _n),
                     "jaxbiman batched " + ratio(new_b, rates)])
    return head + "\n\n" + table(["figure", "two-arm steps/s", "ratio"], rows) + "\n"
