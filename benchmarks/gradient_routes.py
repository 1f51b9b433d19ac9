"""Routes to the tuning gradient, measured side by side in one run (the goals for one rollout's
speed, the gradient's compile and run, and the engine tuning takes).

The parts below, each written into ``gradient_routes.json`` as soon as it is measured (a part run
again replaces its own entry), and all of them rendered into ``gradient_routes.md``:

* ``engines``: one robust tuning update (``value_and_grad`` of the RobustObjective, the 19
  log-gains of sweeps/tune_robust.py, reverse mode with ``jax.checkpoint`` per step) and one
  batched forward, on the reference and the fast engine, at each batch: compile and run time,
  the update over its forward, and the number of updates from which the fast engine's faster
  updates repay its longer compile (what ``tuning.gradient_engine`` decides on);
* ``forward-mode``: the same gradient by forward mode (``jax.jacfwd``: the 19 tangents vmapped,
  no tape) beside reverse mode, on the fast engine; ``forward-mode-all`` forward mode alone at
  every adaptation gain of the controller (:data:`ALL_GAINS`, 43 log-gains);
* ``thunks``: one paper rollout on each engine: the XLA:CPU thunks (top-level HLO
  instructions) its compiled step runs, the time per step and per thunk, and the cost of a
  ``lax.scan`` step that does almost nothing;
* ``compile-options``: the fast gradient compiled under XLA options that trade run time for
  compile time (LLVM's expensive passes off, backend optimisation level 0);
* ``batched``: the batched fast engine's step: its thunks, the array elements they write and
  the operations inside its fusions, per batch element and step, in all and per stage
  (``step.STAGES``, each a named scope in the compiled program), and the elements
  its fusions read;
* ``profile``: the batched fast engine's step on one device, one call traced by
  ``jax.profiler``: the thunks' run time per stage and kind, and how busy each of XLA:CPU's
  worker threads is;
* ``gradient-profile``: the fast engine's robust tuning update traced the same way: its run
  time per pass (forward sweep, the backward's recomputed forward, the transposed step) and
  stage, beside the batch's forward (what a hand-written adjoint of a stage could save).

    python benchmarks/gradient_routes.py [--part thunks,batched,profile,engines,
        forward-mode,forward-mode-all,compile-options,gradient-profile]
        [--batches 4,16] [--steps 4800] [--fm-batch 4] [--fm-steps 300]
        [--gp-batch 64] [--gp-steps 200]
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import pathlib
import re
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import jaxbiman as jb  # noqa: E402
from jaxbiman import simulate, sweep, tuning  # noqa: E402
from jaxbiman.bench.config import QUICK  # noqa: E402
from jaxbiman.bench.sections import ROBUST_PATHS, batch_subprocess  # noqa: E402
from jaxbiman.bench.timing import compile_timed, cpu_model, memory, source  # noqa: E402
from jaxbiman.engine.step import STAGES  # noqa: E402

HERE = pathlib.Path(__file__).resolve().parent
PUSH_BOX = {"push.amplitude": (10.0, 100.0), "push.frequency": (0.2, 10.0)}
UPDATES = 20  # tune_robust's default number of updates: the gradient_engine row uses it
#: every adaptation gain of the controller (43 log-gains): forward mode's cost grows with them
ALL_GAINS = ROBUST_PATHS + ("controller.task.q_damping", "controller.joint.q_force",
                            "controller.joint.q_stiffness", "controller.joint.q_damping")


def _run_s(compiled, *args) -> float:
    """Wall time of one call of an AOT-compiled function (no warm-up is needed after AOT)."""
    t0 = time.perf_counter()
    jax.block_until_ready(compiled(*args))
    return time.perf_counter() - t0


def _objective(batch: int, steps: int, engine: str, paths=ROBUST_PATHS):
    sc = jb.paper_scenario("hybrid_external", n_steps=steps)
    return tuning.RobustObjective(sc, paths, sweep.sample(PUSH_BOX, batch, seed=0),
                                  engine=engine)


def _timed(fn, theta) -> dict:
    compiled, compile_s = compile_timed(jax.jit(fn), theta)
    mem = memory(compiled) or {}
    return {"compile_s": compile_s, "run_s": _run_s(compiled, theta),
            "temp_mib": mem.get("temp_size_in_bytes", 0) / 2 ** 20}


def part_engines(batches, steps, show):
    """Yields one row per batch as soon as it is measured."""
    for batch in batches:
        row = {"batch": batch, "steps": steps, "date": time.strftime("%Y-%m-%d")}
        for engine in ("reference", "fast"):
            obj = _objective(batch, steps, engine)
            theta = obj.theta0()
            for name, fn in (("forward", obj), ("update", jax.value_and_grad(obj))):
                show(f"engines: {engine} {name}, {batch} x {steps}")
                row[f"{engine}_{name}"] = _timed(fn, theta)
            row[f"{engine}_ratio"] = (row[f"{engine}_update"]["run_s"]
                                      / row[f"{engine}_forward"]["run_s"])
        ref, fast = row["reference_update"], row["fast_update"]
        saved = ref["run_s"] - fast["run_s"]
        row["break_even_updates"] = ((fast["compile_s"] - ref["compile_s"]) / saved
                                     if saved > 0 else None)
        row["auto_pick"] = tuning.gradient_engine("auto", UPDATES + 1, batch, steps)
        yield row


def part_forward_mode(batch, steps, show, paths=ROBUST_PATHS, reverse=True) -> dict:
    """Forward mode (``jax.jacfwd``) beside the forward and, if ``reverse``, reverse mode,
    for the log-gains at ``paths``."""
    obj = _objective(batch, steps, "fast", paths)
    theta = obj.theta0()
    out = {"batch": batch, "steps": steps, "engine": "fast",
           "gains": int(sum(v.size for v in theta.values()))}
    passes = [("forward", obj)] + ([("reverse", jax.value_and_grad(obj))] if reverse else []) + [
        ("forward_mode", jax.jacfwd(obj))]
    for name, fn in passes:
        show(f"forward-mode: {name}, {batch} x {steps}, {out['gains']} gains")
        out[name] = _timed(fn, theta)
        if name != "forward":
            out[f"{name}_ratio"] = out[name]["run_s"] / out["forward"]["run_s"]
    return out


#: XLA options that trade run time for compile time, tried on the fast gradient
COMPILE_OPTIONS = {
    "default": None,
    "LLVM's expensive passes off": {"xla_llvm_disable_expensive_passes": True},
    "backend optimisation level 0": {"xla_backend_optimization_level": 0},
    "both": {"xla_llvm_disable_expensive_passes": True, "xla_backend_optimization_level": 0},
}


def part_compile_options(batch, steps, show) -> list:
    """The fast engine's update compiled under each of :data:`COMPILE_OPTIONS`: compile and
    run time, and its largest difference from the default's gradient (relative)."""
    obj = _objective(batch, steps, "fast")
    theta = obj.theta0()
    lowered = jax.jit(jax.value_and_grad(obj)).lower(theta)
    rows, first = [], None
    for label, options in COMPILE_OPTIONS.items():
        show(f"compile options: {label}, {batch} x {steps}")
        t0 = time.perf_counter()
        compiled = lowered.compile(compiler_options=options)
        compile_s = time.perf_counter() - t0
        _run_s(compiled, theta)
        run_s = min(_run_s(compiled, theta) for _ in range(2))
        grad = np.concatenate([np.ravel(g) for g in jax.tree_util.tree_leaves(
            compiled(theta)[1])])
        first = grad if first is None else first
        rows.append({"options": label, "flags": options, "compile_s": compile_s,
                     "run_s": run_s, "max_rel_diff": float(np.max(np.abs(grad - first))
                                                           / np.max(np.abs(first)))})
    return rows


# ---------------------------------------------------------------------------------- thunks

FREE = {"parameter", "get-tuple-element", "tuple", "constant", "bitcast"}


def _computations(text: str) -> dict:
    comps, name = {}, None
    for line in text.splitlines():
        head = re.match(r"^(?:ENTRY )?%?([\w.\-]+) .*\{\s*$", line)
        if head and not line.startswith(" "):
            name, comps[head.group(1)] = head.group(1), []
        elif line.startswith("}"):
            name = None
        elif name is not None and "=" in line:
            comps[name].append(line.strip())
    return comps


def _opcode(line: str) -> str:
    rhs = line.split("=", 1)[1].strip()
    m = re.match(r"^(?:\([^)]*\)|[\w\[\]{},:\d ]+?)\s+([\w\-]+)\(", rhs)
    return m.group(1) if m else rhs.split("(")[0].split()[-1]


def _instructions(comps: dict, name: str):
    """Yields ``(opcode, line)`` for each top-level instruction of computation ``name`` (free
    ones left out), descending into the bodies of while loops, conditionals and calls."""
    for line in comps.get(name, []):
        op = _opcode(line)
        if op in FREE:
            continue
        yield op, line
        if op in ("while", "conditional", "call"):
            subs = re.findall(r"(?:body|to_apply|true_computation|false_computation)=%?([\w.\-]+)",
                              line)
            for group in re.findall(r"branch_computations=\{([^}]*)\}", line):
                subs += [s.strip().lstrip("%") for s in group.split(",")]
            for sub in subs:
                yield from _instructions(comps, sub)


def _thunks(comps: dict, name: str) -> collections.Counter:
    """The thunks of computation ``name`` by opcode (:func:`_instructions`)."""
    return collections.Counter(op for op, _ in _instructions(comps, name))


def _written(comps: dict, name: str) -> int:
    """Array elements the thunks of computation ``name`` write (their outputs)."""
    return sum(_elements(line, op) for op, line in _instructions(comps, name))


def _stage_of(line: str) -> str:
    """The fast step's stage (``step.STAGES``, a named scope) that an instruction
    belongs to, from its ``op_name`` metadata; "rest" outside every stage (the loop's carry,
    the metrics)."""
    m = re.search(r'op_name="([^"]*)"', line)
    scopes = m.group(1).split("/") if m else []
    return next((s for s in scopes if s in STAGES), "rest")


def _written_by_stage(comps: dict, name: str) -> dict:
    """Per stage (:func:`_stage_of`): ``(thunks, elements written, operations, elements read)``
    of computation ``name``: its thunks (:func:`_instructions`), the array elements they write
    (as :func:`_written` counts them), the operations inside its fusions (each fused
    instruction's output elements) and the elements its fusions read (their parameters)."""
    out = collections.defaultdict(lambda: [0, 0, 0, 0])
    for op, line in _instructions(comps, name):
        row = out[_stage_of(line)]
        row[0] += 1
        row[1] += _elements(line, op)
        if op == "fusion" and (m := re.search(r"calls=%?([\w.\-]+)", line)):
            for inner in comps.get(m.group(1), []):
                inner_op = _opcode(inner)
                if inner_op == "parameter":
                    row[3] += _elements(inner, inner_op)
                elif inner_op not in FREE:
                    row[2] += _elements(inner, inner_op)
    return dict(out)


def _elements(line: str, op: str) -> int:
    """Array elements an instruction's output holds."""
    lhs = line.split("=", 1)[1].split(op + "(", 1)[0]
    return sum(int(np.prod([int(d) for d in dims.split(",") if d] or [1]))
               for dims in re.findall(r"\b(?:pred|[suf]\d+)\[([\d,]*)\]", lhs))


def _loop_bodies(comps: dict) -> list:
    """The names of the bodies of every while loop in the HLO computations ``comps``."""
    return list(dict.fromkeys(
        m.group(1) for body in comps.values() for line in body
        if _opcode(line) == "while" and (m := re.search(r"body=%?([\w.\-]+)", line))))


def _where(comps: dict, bodies, key) -> dict:
    """instruction name -> ``(opcode, key(line))`` for the thunks of the loop ``bodies``
    (:func:`_instructions`): what :func:`_traced` files a traced thunk under."""
    return {_name(line): (op, key(line)) for b in bodies for op, line in _instructions(comps, b)}


def _main_loop(compiled) -> tuple:
    comps = _computations(compiled.as_text())
    return comps, max(_loop_bodies(comps), key=lambda b: sum(_thunks(comps, b).values()))


def _batched_step(batch: int, steps: int):
    """The fast engine's ``vmap`` over ``batch`` vibration amplitudes, ``steps`` steps, compiled
    on one device: ``(compiled, compile_s, batched scenario, HLO computations, loop body)``."""
    sc = jb.paper_scenario("hybrid_external", n_steps=steps)
    batched, axes = sweep.batched_scenario(sc, {"vibration.amplitude": np.linspace(0, 20, batch)})
    fn = jax.jit(jax.vmap(lambda s: simulate.evaluate(s, engine="fast"), in_axes=(axes,)))
    compiled, compile_s = compile_timed(fn, batched)
    return (compiled, compile_s, batched, *_main_loop(compiled))


def part_batched(batch: int, steps: int, show) -> dict:
    """The batched fast engine at ``batch``: two-arm steps/s on every core (``bench``'s own
    section-2 measurement, in a fresh process with one XLA:CPU device per core, which inherits
    ``XLA_FLAGS``), and, compiled on one device here, its step's thunks and the array elements
    they write per batch element (the memory traffic of PERFORMANCE.md's limits analysis)."""
    cores = os.cpu_count() or 1
    show(f"batched: fast engine, {batch} x {steps}, {cores} devices")
    row = batch_subprocess(cores, [batch], steps, "fast", "float64", QUICK)[0]
    show(f"batched: counting the thunks of one device's step, {batch} x {steps}")
    _, _, _, comps, body = _batched_step(batch, steps)
    stages = _written_by_stage(comps, body)
    return {"batch": batch, "steps": steps, "devices": row.get("devices"),
            "compile_s": row.get("compile_s"), "steps_per_s": row.get("steps_per_s"),
            "error": row.get("error"), "thunks_per_step": sum(_thunks(comps, body).values()),
            "values_written_per_element_step": _written(comps, body) / batch,
            "values_read_per_element_step": sum(v[3] for v in stages.values()) / batch,
            "by_stage": {k: {"thunks": t, "values_per_element_step": w / batch,
                             "operations_per_element_step": n / batch,
                             "values_read_per_element_step": r / batch}
                         for k, (t, w, n, r) in sorted(stages.items(),
                                                       key=lambda kv: -kv[1][1])}}


def _traced(compiled, args, where: dict) -> tuple:
    """One call of ``compiled(*args)`` traced by ``jax.profiler`` (XLA:CPU records each thunk
    it runs, and on which worker thread). ``where`` maps a thunk's instruction name to
    ``(opcode, key)``. Returns ``(traced_s, ns per key, ns per thunk kind, thunks per kind,
    busy share per worker thread)``; containers (loops, conditionals, calls) are left out,
    their thunks counted."""
    import tempfile

    with tempfile.TemporaryDirectory() as tmp:
        jax.profiler.start_trace(tmp)
        traced_s = _run_s(compiled, *args)
        jax.profiler.stop_trace()
        trace = next(pathlib.Path(tmp).rglob("*.xplane.pb"))
        data = jax.profiler.ProfileData.from_serialized_xspace(trace.read_bytes())
    key_ns, kind_ns, kind_n, threads = (collections.Counter(), collections.Counter(),
                                        collections.Counter(), {})
    for plane in data.planes:
        for line in plane.lines:
            busy, first, last = 0, None, None
            for ev in line.events:
                op, key = where.get(ev.name, (None, None))
                if op is None or op in ("conditional", "while", "call"):
                    continue  # not a thunk of the step, or a container of thunks counted
                busy += ev.duration_ns
                first = ev.start_ns if first is None else min(first, ev.start_ns)
                last = max(last or 0, ev.start_ns + ev.duration_ns)
                key_ns[key] += ev.duration_ns
                kind = "fusion" if op == "fusion" else op
                kind_ns[kind] += ev.duration_ns
                kind_n[kind] += 1
            if first is not None:
                threads[line.name] = busy / (last - first)
    return traced_s, key_ns, kind_ns, kind_n, threads


def _name(line: str) -> str:
    return line.split("=", 1)[0].strip().lstrip("%")


def part_profile(batch: int, steps: int, show) -> dict:
    """Where the batched step's time goes: the fast engine at ``batch`` on one device, one call
    traced (:func:`_traced`). Per stage (:func:`_stage_of`) the thunks' summed run time; per
    worker thread the share of the call it spent in thunks; and the call's wall time without
    the profiler."""
    show(f"profile: compiling the fast engine's batch, {batch} x {steps}, one device")
    compiled, compile_s, batched, comps, body = _batched_step(batch, steps)
    where = _where(comps, [body], _stage_of)
    _run_s(compiled, batched)
    wall_s = min(_run_s(compiled, batched) for _ in range(3))
    show("profile: one traced call")
    traced_s, stage_ns, kind_ns, kind_n, threads = _traced(compiled, (batched,), where)
    total = sum(stage_ns.values())
    return {"batch": batch, "steps": steps, "compile_s": compile_s, "wall_s": wall_s,
            "traced_s": traced_s, "steps_per_s": batch * steps / wall_s,
            "thunks_per_step": sum(kind_n.values()) / steps, "threads_busy": threads,
            "us_per_thunk": {k: kind_ns[k] / kind_n[k] / 1e3 for k in kind_n},
            "thunks_by_kind_per_step": {k: kind_n[k] / steps for k in kind_n},
            "stage_share": {k: v / total for k, v in stage_ns.most_common()}}


#: the passes of a checkpointed reverse-mode update, from an instruction's ``op_name``
PASSES = ("forward sweep", "backward: recomputed forward", "backward: transposed")


def _pass_of(line: str) -> str:
    """Which pass of ``value_and_grad`` with ``jax.checkpoint`` per step an instruction runs
    in (:data:`PASSES`): the backward sweep's ops are named ``transpose(jvp(...))`` and its
    recomputation of the step ``.../rematted_computation/...``."""
    m = re.search(r'op_name="([^"]*)"', line)
    name = m.group(1) if m else ""
    if "transpose(" not in name:
        return PASSES[0]
    return PASSES[1] if "rematted_computation" in name else PASSES[2]


def _lowered_compiled(fn, *args) -> tuple:
    """``jax.jit(fn)`` lowered and compiled for ``args``: ``(compiled, lower_s, compile_s)``
    (JAX's tracing and lowering, then XLA's compile)."""
    t0 = time.perf_counter()
    lowered = jax.jit(fn).lower(*args)
    t1 = time.perf_counter()
    compiled = lowered.compile()
    return compiled, t1 - t0, time.perf_counter() - t1


def part_gradient_profile(batch: int, steps: int, show) -> dict:
    """Where the fast engine's robust tuning update spends its time, by pass (:data:`PASSES`)
    and stage: ``value_and_grad`` of the RobustObjective (19 log-gains, ``batch`` push
    conditions, ``steps`` steps) on one device, beside the batch's forward (cost only), one
    call of each traced (:func:`_traced`); each pass's thunk time is also given over the
    forward's (both summed over the worker threads, loops only). The share of the transposed
    arm stages (sensing, physics) bounds what a hand-written adjoint of the RNEA/CRBA could
    save. The compile time is split into JAX's tracing and lowering and XLA's compile."""
    obj = _objective(batch, steps, "fast")
    theta = obj.theta0()
    out = {"batch": batch, "steps": steps, "gains": int(sum(v.size for v in theta.values()))}
    loop_ns = {}
    for name, fn in (("forward", obj), ("update", jax.value_and_grad(obj))):
        show(f"gradient profile: lowering and compiling the {name}, {batch} x {steps}")
        compiled, lower_s, compile_s = _lowered_compiled(fn, theta)
        comps = _computations(compiled.as_text())
        where = _where(comps, _loop_bodies(comps), lambda line: (_pass_of(line), _stage_of(line)))
        _run_s(compiled, theta)
        run_s = min(_run_s(compiled, theta) for _ in range(3))
        show(f"gradient profile: one traced call of the {name}")
        traced_s, key_ns, _, _, threads = _traced(compiled, (theta,), where)
        loop_ns[name] = key_ns
        out[name] = {"lower_s": lower_s, "compile_s": compile_s, "run_s": run_s,
                     "traced_s": traced_s, "threads_busy": threads,
                     "loop_thunk_s": sum(key_ns.values()) / 1e9}
    out["ratio"] = out["update"]["run_s"] / out["forward"]["run_s"]
    fwd_ns = sum(loop_ns["forward"].values())
    by_pass = collections.Counter()
    for (ps, _), ns in loop_ns["update"].items():
        by_pass[ps] += ns
    total = sum(by_pass.values())
    out["pass_share"] = {k: by_pass[k] / total for k in PASSES}
    out["pass_over_forward"] = {k: by_pass[k] / fwd_ns for k in PASSES}
    out["share"] = {f"{ps} / {st}": v / total for (ps, st), v in loop_ns["update"].most_common()}
    out["forward_share"] = {st: v / fwd_ns for (_, st), v in loop_ns["forward"].most_common()}
    return out


def part_thunks(show) -> dict:
    sc = jb.paper_scenario("hybrid_external")
    out = {"steps": sc.n_steps}
    for engine in ("reference", "fast"):
        show(f"thunks: one rollout, {engine} engine")
        fn = jax.jit(lambda s, e=engine: simulate.evaluate(s, engine=e))
        compiled, compile_s = compile_timed(fn, sc)
        _run_s(compiled, sc)
        run_s = min(_run_s(compiled, sc) for _ in range(3))
        text = compiled.as_text()
        comps, body = _main_loop(compiled)
        step = _thunks(comps, body)
        us = run_s / sc.n_steps * 1e6
        out[engine] = {"compile_s": compile_s, "run_s": run_s, "steps_per_s": sc.n_steps / run_s,
                       "us_per_step": us, "thunks_per_step": sum(step.values()),
                       "us_per_thunk": us / sum(step.values()),
                       "ops": dict(step.most_common(6)),
                       "one_kernel": "xla_cpu_small_call" in text}

    # tune's gradient: one unbatched rollout, the reference engine, d sum(rms eps) / d Q_Kx
    show("thunks: the gradient of one rollout, reference engine")
    qs = jnp.asarray(sc.controller.task.q_stiffness)

    def loss(q, s):
        s = s.replace(controller__task__q_stiffness=q)
        return jnp.sum(simulate.evaluate(s, engine="reference").rms_tracking_error)

    compiled, compile_s = compile_timed(jax.jit(jax.grad(loss)), qs, sc)
    _run_s(compiled, qs, sc)
    run_s = min(_run_s(compiled, qs, sc) for _ in range(3))
    out["one_gradient"] = {"compile_s": compile_s, "run_s": run_s,
                           "ratio": run_s / out["reference"]["run_s"],
                           "one_kernel": "xla_cpu_small_call" in compiled.as_text()}

    def idle(x):  # a step of one small fusion that XLA cannot fold away
        return jax.lax.scan(lambda c, _: (jnp.sin(c) + 1e-3, None), x, None,
                            length=100_000)[0]

    x = jnp.ones(6)
    compiled, _ = compile_timed(jax.jit(idle), x)
    _run_s(compiled, x)
    out["idle_scan_us_per_step"] = min(_run_s(compiled, x) for _ in range(3)) * 10
    return out


# ------------------------------------------------------------------------------- tables


def _f(x, unit="s"):
    return "-" if x is None else f"{x:.3g} {unit}".strip()


def _n(x) -> str:
    """A count with thousands separators; "-" where an older run did not measure it."""
    return "-" if x is None else f"{x:,.0f}"


def markdown(doc: dict) -> str:
    lines = ["# Routes to the tuning gradient and the one-rollout speed", "",
             f"Written by `python benchmarks/gradient_routes.py` ({doc.get('machine', '')}; "
             "float64, one call each after an AOT compile, so single runs: the machine's "
             "run-to-run spread is about ±15 %). Each section below is one setting of "
             "`XLA_FLAGS`, measured in its own process.", ""]
    for label, sub in doc.get("settings", {}).items():
        lines += [f"# XLA_FLAGS: {label}", ""] + _tables(sub)
    return "\n".join(lines)


def _tables(doc: dict) -> list:
    lines = []
    if "engines" in doc:
        lines += ["## One robust tuning update per engine", "",
                  "`value_and_grad` of the RobustObjective, 19 log-gains, push conditions, "
                  "`jax.checkpoint` per step; forward = the batch cost alone.", "",
                  "| batch x steps | engine | forward compile / run | update compile / run "
                  "| update / forward | XLA temp |", "|---|---|---|---|---|---|"]
        for r in doc["engines"]:
            for e in ("reference", "fast"):
                f, u = r[f"{e}_forward"], r[f"{e}_update"]
                when = f" ({r['date']})" if "date" in r else ""
                lines.append(f"| {r['batch']} x {r['steps']}{when} | {e} | {_f(f['compile_s'])} / "
                             f"{_f(f['run_s'])} | {_f(u['compile_s'])} / {_f(u['run_s'])} | "
                             f"{r[f'{e}_ratio']:.2f}x | {u['temp_mib']:.0f} MiB |")
        lines += ["", "| batch x steps | speed of the fast update (reference time / fast "
                  "time) | the fast engine "
                  "repays its longer compile from | `gradient_engine` at "
                  f"{UPDATES} updates |", "|---|---|---|---|"]
        for r in doc["engines"]:
            speed = r["reference_update"]["run_s"] / r["fast_update"]["run_s"]
            be = r["break_even_updates"]
            lines.append(f"| {r['batch']} x {r['steps']} | {speed:.2f}x | "
                         f"{'never' if be is None else f'{be:.1f} updates'} | "
                         f"{r['auto_pick']} |")
        lines.append("")
    for key in ("forward_mode", "forward_mode_all"):
        if key not in doc:
            continue
        m = doc[key]
        lines += ["## Forward mode against reverse mode" if key == "forward_mode" else
                  "## Forward mode at every adaptation gain", "",
                  f"Fast engine, {m['batch']} x {m['steps']} steps, {m['gains']} log-gains.", "",
                  "| pass | compile | run | x forward | XLA temp |", "|---|---|---|---|---|"]
        for name, label in (("forward", "forward (cost only)"),
                            ("reverse", "reverse mode, checkpoint per step"),
                            ("forward_mode", "forward mode (jacfwd)")):
            if name not in m:
                continue
            r = m[name]
            ratio = "1" if name == "forward" else f"{m[f'{name}_ratio']:.2f}"
            lines.append(f"| {label} | {_f(r['compile_s'])} | {_f(r['run_s'])} | {ratio} | "
                         f"{r['temp_mib']:.0f} MiB |")
        lines.append("")
    if "compile_options" in doc:
        c = doc["compile_options"]
        lines += ["## XLA compile options on the fast gradient", "",
                  f"`value_and_grad` of the RobustObjective on the fast engine, {c['batch']} x "
                  f"{c['steps']} steps, lowered once and compiled under each option set.", "",
                  "| options | compile | run | gradient vs default (relative) |",
                  "|---|---|---|---|"]
        for r in c["rows"]:
            lines.append(f"| {r['options']} | {_f(r['compile_s'])} | {_f(r['run_s'])} | "
                         f"{r['max_rel_diff']:.1e} |")
        lines.append("")
    if "thunks" in doc:
        t = doc["thunks"]
        lines += ["## One rollout: what XLA:CPU runs per step", "",
                  f"One paper rollout ({t['steps']} steps, metrics only). A thunk is one "
                  "top-level instruction of the compiled step (a fusion, a copy, a loop), "
                  "which XLA:CPU runs one after another.", "",
                  "| engine | compile | two-arm steps/s | µs per step | thunks per step | "
                  "µs per thunk | kinds |", "|---|---|---|---|---|---|---|"]
        for e in ("reference", "fast"):
            r = t[e]
            kinds = ("one kernel (the loop is XLA:CPU's small call) of " if r.get("one_kernel")
                     else "") + ", ".join(f"{k} {v}" for k, v in r["ops"].items())
            lines.append(f"| {e} | {_f(r['compile_s'])} | {r['steps_per_s']:,.0f} | "
                         f"{r['us_per_step']:.1f} | {r['thunks_per_step']} | "
                         f"{r['us_per_thunk']:.2f} | {kinds} |")
        if "one_gradient" in t:
            g = t["one_gradient"]
            lines += ["", f"The gradient of one rollout (reference engine, d sum(rms ε_x) / d "
                      f"Q_Kx, what `tune` runs): compile {_f(g['compile_s'])}, run "
                      f"{_f(g['run_s'])} = {g['ratio']:.2f}x its forward"
                      f"{', one kernel' if g['one_kernel'] else ''}."]
        lines += ["", f"A `lax.scan` step of one small fusion (sin of a 6-vector): "
                  f"{t['idle_scan_us_per_step']:.2f} µs.", ""]
    if "batched" in doc:
        b = doc["batched"]
        speed = (f"error: {b['error']}" if b.get("error") else
                 f"{b['steps_per_s']:,.0f} two-arm steps/s on {b['devices']} devices (compile "
                 f"{_f(b['compile_s'])})")
        lines += ["## The batched step: what it writes", "",
                  f"Fast engine, `vmap` over {b['batch']} vibration amplitudes, {b['steps']} "
                  f"steps: {speed}; on one device, {b['thunks_per_step']} thunks per step, "
                  "which write "
                  f"{b['values_written_per_element_step']:,.0f} array elements per batch element "
                  "per step (their outputs, read back by the next thunks).", ""]
        if "by_stage" in b:
            lines += ["| stage (`step.STAGES`) | thunks per step | elements written per "
                      "batch element and step | elements read | fused operations |",
                      "|---|---|---|---|---|"]
            lines += [f"| {k} | {v['thunks']} | {v['values_per_element_step']:,.0f} | "
                      f"{_n(v.get('values_read_per_element_step'))} | "
                      f"{_n(v.get('operations_per_element_step'))} |"
                      for k, v in b["by_stage"].items()]
            lines += ["", "A fusion cut (a conditional) counts its outputs and the fusions of "
                      "its branch that never runs, so the counts overstate the traffic by the "
                      "same rule before and after a change.", ""]
    if "gradient_profile" in doc:
        g = doc["gradient_profile"]
        f, u = g["forward"], g["update"]
        busy = ", ".join(f"{v:.0%}" for v in u["threads_busy"].values())
        lines += ["## The robust tuning update: where its time goes", "",
                  f"`value_and_grad` of the RobustObjective on the fast engine, {g['gains']} "
                  f"log-gains, {g['batch']} push conditions x {g['steps']} steps, "
                  "`jax.checkpoint` per step, one XLA:CPU device, beside the batch's forward "
                  "(cost only). One call of each traced by `jax.profiler`; a thunk's time "
                  "counts in the pass and stage of its root instruction, summed over the "
                  "worker threads, loops only.", "",
                  "| | JAX trace + lowering | XLA compile | run | loop thunks (summed over "
                  "threads) |", "|---|---|---|---|---|"]
        for name, r in (("forward", f), ("update", u)):
            lines.append(f"| {name} | {_f(r['lower_s'])} | {_f(r['compile_s'])} | "
                         f"{_f(r['run_s'])} | {_f(r['loop_thunk_s'])} |")
        lines += ["", f"The update runs in **{g['ratio']:.2f}x** the forward's wall time "
                  f"(its worker threads busy {busy}).", "",
                  "| pass of the update | share of its thunk time | x the forward's thunk "
                  "time |", "|---|---|---|"]
        lines += [f"| {k} | {v:.1%} | {g['pass_over_forward'][k]:.2f} |"
                  for k, v in g["pass_share"].items()]
        lines += ["", "| pass / stage | share of the update | stage's share of the forward |",
                  "|---|---|---|"]
        lines += [f"| {k} | {v:.1%} | "
                  + (f"{g['forward_share'].get(k.split(' / ')[1], 0):.1%} |"
                     if k.startswith(PASSES[0]) else "|")
                  for k, v in g["share"].items() if v >= 0.005]
        lines.append("")
    if "profile" in doc:
        r = doc["profile"]
        busy = ", ".join(f"{v:.0%}" for v in r["threads_busy"].values())
        lines += ["## The batched step: where its time goes", "",
                  f"Fast engine, `vmap` over {r['batch']} vibration amplitudes, {r['steps']} "
                  f"steps, one XLA:CPU device: {r['steps_per_s']:,.0f} two-arm steps/s "
                  f"untraced; one call traced by `jax.profiler` ({_f(r['traced_s'])} against "
                  f"{_f(r['wall_s'])} untraced). XLA:CPU ran its {r['thunks_per_step']:,.0f} "
                  f"thunks per step on {len(r['threads_busy'])} worker threads, each busy in "
                  f"thunks for {busy} of the call.", "",
                  "| stage | share of the thunks' run time |", "|---|---|"]
        lines += [f"| {k} | {v:.1%} |" for k, v in r["stage_share"].items()]
        lines += ["", "| thunk kind | per step | µs each (traced) |", "|---|---|---|"]
        lines += [f"| {k} | {r['thunks_by_kind_per_step'][k]:,.0f} | {v:.2f} |"
                  for k, v in r["us_per_thunk"].items()]
        lines.append("")
    return lines


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--part", default="engines,forward-mode,thunks")
    p.add_argument("--batches", default="4,16")
    p.add_argument("--steps", type=int, default=4800)
    p.add_argument("--fm-batch", type=int, default=4)
    p.add_argument("--fm-steps", type=int, default=300)
    p.add_argument("--batched-batch", type=int, default=1024)
    p.add_argument("--gp-batch", type=int, default=64)
    p.add_argument("--gp-steps", type=int, default=200)
    p.add_argument("--out", default=str(HERE / "gradient_routes"))
    a = p.parse_args(argv)
    path = pathlib.Path(a.out)
    doc = json.loads(path.with_suffix(".json").read_text()) if path.with_suffix(
        ".json").exists() else {}
    doc["machine"] = (f"{cpu_model()}, {os.cpu_count()} cores, {jax.device_count()} XLA "
                      f"device(s), jax {jax.__version__}, {time.strftime('%Y-%m-%d')}")
    doc["source"] = source()  # the commit measured, and whether its tree was dirty
    settings = doc.setdefault("settings", {})
    for part in ("thunks", "batched", "engines", "compile_options", "forward_mode"):
        if part in doc:  # a file written before the settings were keyed
            settings.setdefault("default", {})[part] = doc.pop(part)
    label = os.environ.get("XLA_FLAGS", "").strip() or "default"
    out = settings.setdefault(label, {})

    def show(text):
        print(f"[{time.strftime('%H:%M:%S')}] {text}", flush=True)

    def save():
        path.with_suffix(".json").write_text(json.dumps(doc, indent=1))
        path.with_suffix(".md").write_text(markdown(doc))

    parts = a.part.split(",")
    if "thunks" in parts:
        out["thunks"] = part_thunks(show)
        save()
    if "batched" in parts:
        out["batched"] = part_batched(a.batched_batch, 200, show)
        save()
    if "profile" in parts:
        out["profile"] = part_profile(a.batched_batch, 40, show)
        save()
    if "gradient-profile" in parts:
        out["gradient_profile"] = part_gradient_profile(a.gp_batch, a.gp_steps, show)
        save()
    if "engines" in parts:
        batches = [int(b) for b in a.batches.split(",")]
        # rows of other batch sizes, measured before, stay
        out["engines"] = [r for r in out.get("engines", []) if r["batch"] not in batches]
        for row in part_engines(batches, a.steps, show):
            out["engines"].append(row)
            out["engines"].sort(key=lambda r: r["batch"])
            save()
    if "compile-options" in parts:
        out["compile_options"] = {"batch": a.fm_batch, "steps": a.fm_steps,
                                  "rows": part_compile_options(a.fm_batch, a.fm_steps, show)}
        save()
    if "forward-mode" in parts:
        out["forward_mode"] = part_forward_mode(a.fm_batch, a.fm_steps, show)
        save()
    if "forward-mode-all" in parts:
        out["forward_mode_all"] = part_forward_mode(a.fm_batch, a.fm_steps, show, ALL_GAINS,
                                                    reverse=False)
        save()
    print(markdown(doc))


if __name__ == "__main__":
    main()
