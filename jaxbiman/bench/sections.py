"""The bench sections, each ``bench_*(cfg, ...) -> dict`` of JSON-able numbers."""

from __future__ import annotations

import json
import os
import statistics
import sys
import time
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from ..arms import robot
from ..arms.puma560 import puma560
from ..core.trees import cast_floating
from ..engine import simulate
from ..engine.scenarios import paper_scenario, validate
from ..studies import sweep
from ..studies.tuning import RobustObjective
from .computed_torque import ct_reference, ct_scan_jit
from .config import CT_DISPLACEMENT, CT_DT, CT_GAINS, MUJOCO_MISSING, PIN_MISSING, Config
from .mujoco_adapter import check_mujoco_model, import_mujoco, mujoco_rows
from .pin_adapter import (
    build_pinocchio_model,
    check_pinocchio_model,
    ct_job_pinocchio,
    import_pinocchio,
)
from .timing import block, compile_timed, memory, timeit

__all__ = ["paper", "bench_rollout", "batch_rows", "batch_subprocess", "bench_batch",
           "bench_grad", "bench_batched_grad", "bench_dynamics", "bench_pinocchio",
           "bench_robust_update", "bench_arms", "bench_mujoco"]

def paper(n_steps: int | None = None, arm: str = "puma560"):
    sc = paper_scenario("hybrid_external", **({} if arm == "puma560" else {"arm": arm}))
    return sc if n_steps is None else sc.replace(n_steps=n_steps)


def bench_rollout(cfg: Config) -> dict:
    sc = paper()
    steps = sc.n_steps * sc.substeps
    out = {"scenario": "hybrid_external", "control_steps": sc.n_steps,
           "physics_steps": steps, "arms": 2}
    paths = (("evaluate", partial(simulate.evaluate, engine="reference")),
             ("rollout", partial(simulate.rollout, engine="reference")),
             ("evaluate_fast", partial(simulate.evaluate, engine="fast")))
    for name, path in paths if cfg.rollout_fast else paths[:2]:
        fn = jax.jit(path)
        compiled, compile_s = compile_timed(fn, sc)
        t = timeit(compiled, sc, repeats=cfg.repeats, budget_s=cfg.budget_s)
        out[name] = {"compile_s": compile_s, **t, "steps_per_s": steps / t["median_s"],
                     "memory": memory(compiled)}
        if name == "evaluate":
            s = compiled(sc)
            out["completed"] = bool(s.completed)
            out["rms_tracking_error"] = np.asarray(s.rms_tracking_error).tolist()
    return out


# --------------------------------------------------------------------------- 2. batches


def batch_rows(sizes, steps: int, engine: str, dtype: str = "float64", repeats: int = 2,
               budget_s: float = 10.0, arm: str = "puma560") -> list:
    """Throughput of ``vmap(evaluate)`` over ``sizes`` conditions (vibration amplitude in
    [0, 20] N) on every device of this process (the batch sharded over them, as sweeps do),
    for two of the shipped ``arm`` (:mod:`jaxbiman.arms`)."""
    sc = paper(steps, arm)
    if dtype == "float32":
        sc = cast_floating(sc, jnp.float32)
    devices = jax.devices()
    sharding = None
    if len(devices) > 1:
        mesh = jax.sharding.Mesh(np.array(devices), ("batch",))
        sharding = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch"))
    rows = []
    for size in sizes:
        batched, in_axes = sweep.batched_scenario(
            sc, {"vibration.amplitude": np.linspace(0.0, 20.0, size).astype(dtype)})
        validate(batched, batched=True)
        if sharding is not None and size % len(devices) == 0:
            batched = jax.tree_util.tree_map(
                lambda x, a: x if a is None else jax.device_put(x, sharding), batched, in_axes,
                is_leaf=lambda x: x is None)
        fn = jax.jit(jax.vmap(partial(simulate.evaluate, engine=engine), in_axes=(in_axes,)))
        compiled, compile_s = compile_timed(fn, batched)
        t = timeit(compiled, batched, repeats=repeats, budget_s=budget_s)
        done = float(np.mean(np.asarray(compiled(batched).completed)))
        total = size * sc.n_steps * sc.substeps
        rows.append({"arm": arm, "joints": sc.arm.n, "batch": size, "engine": engine,
                     "dtype": dtype, "devices": len(devices),
                     "control_steps": sc.n_steps, "compile_s": compile_s, **t,
                     "steps_per_s": total / t["median_s"],
                     "us_per_step": 1e6 * t["median_s"] / total, "completed_fraction": done})
    return rows


def batch_subprocess(devices: int, sizes, steps, engine, dtype, cfg, arm="puma560") -> list:
    """:func:`batch_rows` in a fresh process with ``devices`` XLA:CPU devices (the device count
    must be set before JAX starts); the fast engine's under XLA:CPU's multi-output fusion, as
    ``jaxbiman sweep`` runs it (:func:`jaxbiman.engine.fast.xla.with_multi_output_fusion`)."""
    import subprocess

    from ..engine.fast import xla

    code = ("import json, jax\n"
            f"jax.config.update('jax_num_cpu_devices', {devices})\n"
            "jax.config.update('jax_enable_x64', True)\n"
            "from jaxbiman import bench\n"
            f"rows = bench.batch_rows({list(sizes)!r}, {steps}, {engine!r}, {dtype!r}, "
            f"{cfg.repeats}, {cfg.budget_s}, {arm!r})\n"
            "print('JSON' + json.dumps(rows))\n")
    env = dict(os.environ)
    if engine == "fast":
        env["XLA_FLAGS"] = xla.with_multi_output_fusion(env.get("XLA_FLAGS", ""))
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    for line in res.stdout.splitlines():
        if line.startswith("JSON"):
            return json.loads(line[4:])
    return [{"arm": arm, "batch": s, "engine": engine, "dtype": dtype, "devices": devices,
             "error": (res.stderr.strip().splitlines() or ["failed"])[-1]} for s in sizes]


def bench_batch(cfg: Config, progress) -> dict:
    rows = []
    progress(f"  fast engine, sizes {cfg.batch_sizes}, 1 device")
    rows += batch_rows(cfg.batch_sizes, cfg.batch_steps, "fast", repeats=cfg.repeats,
                       budget_s=cfg.budget_s)
    progress(f"  reference engine, sizes {cfg.reference_sizes}, 1 device")
    rows += batch_rows(cfg.reference_sizes, cfg.batch_steps, "reference", repeats=cfg.repeats,
                       budget_s=cfg.budget_s)
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    for dtype in ("float64", "float32") if cfg.batch_devices else ():
        progress(f"  fast engine, {dtype}, {cores} devices (one per core)")
        rows += batch_subprocess(cores, cfg.multi_sizes, cfg.batch_steps, "fast", dtype, cfg)
    return {"horizon_steps": cfg.batch_steps, "vary": "vibration.amplitude in [0, 20] N",
            "cores": cores, "rows": rows}


def bench_arms(cfg: Config, progress) -> dict:
    """The fast engine's batched throughput for two of each shipped arm (the 7-joint Panda,
    the UR5, the PUMA 560), one run side by side, on every core."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    rows = []
    for arm in ("puma560", "ur5", "panda"):
        progress(f"  {arm}: fast engine, float64, batch {cfg.arm_batch}, {cores} devices")
        rows += batch_subprocess(cores, [cfg.arm_batch], cfg.batch_steps, "fast", "float64", cfg,
                                 arm)
    return {"horizon_steps": cfg.batch_steps, "vary": "vibration.amplitude in [0, 20] N",
            "cores": cores, "rows": rows}


# --------------------------------------------------------------------------- 3. gradient


def loss(evaluate, q_stiffness, sc):
    summary = evaluate(sc.replace(controller__task__q_stiffness=q_stiffness))
    return jnp.sum(summary.rms_tracking_error)


def bench_grad(cfg: Config, progress) -> dict:
    sc = paper(cfg.grad_steps)
    qs = jnp.asarray(sc.controller.task.q_stiffness)
    out = {"control_steps": sc.n_steps, "wrt": "controller.task.q_stiffness (6,)",
           "loss": "sum(rms_tracking_error)"}
    fwd = jax.jit(partial(loss, partial(simulate.evaluate, engine="reference")))
    compiled, compile_s = compile_timed(fwd, qs, sc)
    t = timeit(compiled, qs, sc, repeats=cfg.repeats, budget_s=cfg.budget_s)
    out["forward"] = {"compile_s": compile_s, **t, "memory": memory(compiled)}
    value = float(compiled(qs, sc))
    variants = (("grad", partial(simulate.evaluate, engine="reference")),
                ("grad_checkpointed", partial(simulate.evaluate, checkpoint=True,
                                              engine="reference")))
    grads = {}
    for name, evaluate in variants:
        progress(f"  {name}")
        g = jax.jit(jax.grad(partial(loss, evaluate)))
        compiled, compile_s = compile_timed(g, qs, sc)
        t = timeit(compiled, qs, sc, repeats=cfg.repeats, budget_s=cfg.budget_s)
        grads[name] = np.asarray(compiled(qs, sc))
        out[name] = {"compile_s": compile_s, **t, "memory": memory(compiled),
                     "ratio_to_forward": t["median_s"] / out["forward"]["median_s"]}
    out["loss_value"] = value
    if "grad" in grads:
        out["gradient"] = grads["grad"].tolist()
    if len(grads) == 2:
        g0, g1 = grads["grad"], grads["grad_checkpointed"]
        out["checkpoint_max_rel_diff"] = float(np.max(np.abs(g1 - g0))
                                               / max(np.max(np.abs(g0)), 1e-300))
    out["checkpoint_note"] = "simulate.evaluate(checkpoint=True): jax.checkpoint on the scan body"
    out["batched"] = bench_batched_grad(cfg, progress)
    return out


def bench_batched_grad(cfg: Config, progress) -> list:
    """d mean(rms_tracking_error) / d q_stiffness over a vmapped batch, both engines, with
    ``jax.checkpoint`` per step (plain reverse mode would store every step of every element)."""
    sc = paper(cfg.grad_steps)
    batched, in_axes = sweep.batched_scenario(
        sc, {"vibration.amplitude": np.linspace(0.0, 20.0, cfg.grad_batch)})
    qs = jnp.asarray(sc.controller.task.q_stiffness)
    rows = []
    for engine in cfg.batched_grad_engines:
        ev = jax.vmap(partial(simulate.evaluate, engine=engine, checkpoint=True),
                      in_axes=(in_axes,))
        loss = lambda q, b, ev=ev: jnp.mean(
            ev(b.replace(controller__task__q_stiffness=q)).rms_tracking_error)
        row = {"engine": engine, "batch": cfg.grad_batch, "control_steps": sc.n_steps}
        for name, fn in (("forward", jax.jit(loss)), ("grad", jax.jit(jax.grad(loss)))):
            progress(f"  batched {name}, {engine} engine, {cfg.grad_batch} x {sc.n_steps}")
            compiled, compile_s = compile_timed(fn, qs, batched)
            t = timeit(compiled, qs, batched, repeats=cfg.repeats, budget_s=cfg.budget_s)
            row[name] = {"compile_s": compile_s, **t, "memory": memory(compiled)}
            if name == "grad":
                row["gradient"] = np.asarray(compiled(qs, batched)).tolist()
        row["ratio_to_forward"] = row["grad"]["median_s"] / row["forward"]["median_s"]
        rows.append(row)
    if len(rows) == 2:
        g_ref, g_fast = (np.asarray(r["gradient"]) for r in rows)
        rows[1]["max_rel_diff_to_reference"] = float(np.max(np.abs(g_fast - g_ref))
                                                     / max(np.max(np.abs(g_ref)), 1e-300))
    return rows


# --------------------------------------------------------------------------- 6. robust update

#: the gains of sweeps/tune_robust.py: kappa, L (6), task Q_F and Q_Kx (6 each).
ROBUST_PATHS = ("controller.kappa", "controller.margin", "controller.task.q_force",
                "controller.task.q_stiffness")


def bench_robust_update(cfg: Config, progress) -> dict:
    """One robust tuning update as ``tune_robust`` compiles it: ``value_and_grad`` of the
    :class:`~jaxbiman.studies.tuning.RobustObjective` (19 log-gains, a batch of ``cfg.grad_batch``
    push conditions, the paper horizon, reference engine), against one batched forward;
    compile, run and XLA memory with ``jax.checkpoint`` on the scan body, and the compiled
    memory plan without it (compiled, not run: plain reverse mode stores every step of every
    rollout)."""
    sc = paper(cfg.grad_steps)
    train = sweep.sample({"push.amplitude": (10.0, 100.0), "push.frequency": (0.2, 10.0)},
                         cfg.grad_batch, seed=0)
    out = {"batch": cfg.grad_batch, "control_steps": sc.n_steps, "gains": list(ROBUST_PATHS)}
    for checkpoint in (True, False):
        objective = RobustObjective(sc, ROBUST_PATHS, train, checkpoint=checkpoint,
                                    engine="reference")
        theta = objective.theta0()
        passes = (("forward", objective), ("update", jax.value_and_grad(objective)))
        for name, fn in passes:
            if name == "forward" and not checkpoint:
                continue  # checkpointing changes nothing in a forward pass
            key = name if checkpoint else "update_no_checkpoint"
            progress(f"  robust {key}: {cfg.grad_batch} x {sc.n_steps}")
            compiled, compile_s = compile_timed(jax.jit(fn), theta)
            row = {"compile_s": compile_s, "memory": memory(compiled)}
            if checkpoint:
                row.update(timeit(compiled, theta, repeats=min(cfg.repeats, 2),
                                  budget_s=cfg.budget_s))
            out[key] = row
    out["ratio_to_forward"] = out["update"]["median_s"] / out["forward"]["median_s"]
    out["n_gains"] = int(sum(np.size(v) for v in RobustObjective(
        sc, ROBUST_PATHS, train).theta0().values()))
    return out


# --------------------------------------------------------------------------- 4. dynamics


def dyn_functions(arm):
    return {
        "mass_matrix": (lambda q, qd, u: robot.mass_matrix(arm, q)),
        "inverse_dynamics": (lambda q, qd, u: robot.inverse_dynamics(arm, q, qd, u)),
        "forward_dynamics": (lambda q, qd, u: robot.forward_dynamics(arm, q, qd, u)),
        "coriolis_matrix": (lambda q, qd, u: robot.coriolis_matrix(arm, q, qd)),
        "arm_terms": (lambda q, qd, u: robot.arm_terms(arm, q)),
        "arm_terms + C qd": (lambda q, qd, u: bias(robot.arm_terms(arm, q), qd)),
    }


def bias(terms, qd):
    return terms, terms.velocity_product(qd)


PIN_EQUIVALENT = {
    "mass_matrix": "crba",
    "inverse_dynamics": "rnea",
    "forward_dynamics": "aba",
    "coriolis_matrix": "computeCoriolisMatrix",
    "arm_terms": "computeAllTerms",
    "arm_terms + C qd": "computeAllTerms",
}


def per_call_python(fn, args_list, repeats: int) -> float:
    """Median over repeats of the mean seconds per call of a Python loop over args_list."""
    means = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for args in args_list:
            block(fn(*args))
        means.append((time.perf_counter() - t0) / len(args_list))
    return statistics.median(means)


def scan_sum(f):
    """A function of stacked (Q, QD, U) that calls ``f`` once per row inside ``lax.scan``."""

    def run(Q, QD, U):
        def body(acc, x):
            leaves = jax.tree_util.tree_leaves(f(*x))
            return acc + sum(jnp.sum(v) for v in leaves), None

        return jax.lax.scan(body, jnp.zeros((), Q.dtype), (Q, QD, U))[0]

    return run


def pin_call_s(pin, model, data, which, Q, QD, U, repeats: int) -> float:
    """Median over repeats of the mean seconds per Pinocchio call ``which`` from Python."""
    fn = {
        "crba": lambda q, qd, u: pin.crba(model, data, q),
        "rnea": lambda q, qd, u: pin.rnea(model, data, q, qd, u),
        "aba": lambda q, qd, u: pin.aba(model, data, q, qd, u),
        "computeCoriolisMatrix": lambda q, qd, u: pin.computeCoriolisMatrix(model, data, q, qd),
        "computeAllTerms": lambda q, qd, u: pin.computeAllTerms(model, data, q, qd),
    }[which]
    means = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for q, qd, u in zip(Q, QD, U, strict=True):
            fn(q, qd, u)
        means.append((time.perf_counter() - t0) / len(Q))
    return statistics.median(means)


def bench_dynamics(cfg: Config, progress) -> dict:
    arm = puma560()
    rng = np.random.default_rng(0)
    nb = cfg.dyn_batch
    Q = jnp.asarray(rng.uniform(-np.pi, np.pi, (nb, 6)))
    QD = jnp.asarray(rng.uniform(-2, 2, (nb, 6)))
    U = jnp.asarray(rng.uniform(-5, 5, (nb, 6)))
    pin = import_pinocchio()
    pm = build_pinocchio_model(arm)[0] if pin else None
    pd = pm.createData() if pin else None
    rows = []
    for name, f in dyn_functions(arm).items():
        progress(f"  {name}")
        single = jax.jit(f)
        args = [(Q[i], QD[i], U[i]) for i in range(64)]
        block(single(*args[0]))
        t_single = per_call_python(single, args, cfg.repeats + 1)

        k = min(cfg.dyn_scan, nb)

        scan_c, _ = compile_timed(jax.jit(scan_sum(f)), Q[:k], QD[:k], U[:k])
        t_scan = timeit(scan_c, Q[:k], QD[:k], U[:k], repeats=cfg.repeats + 1,
                         budget_s=cfg.budget_s)["median_s"] / k
        batched_c, _ = compile_timed(jax.jit(jax.vmap(f)), Q, QD, U)
        t_batch = timeit(batched_c, Q, QD, U, repeats=cfg.repeats + 1,
                          budget_s=cfg.budget_s)["median_s"] / nb
        row = {"function": name, "single_call_us": 1e6 * t_single, "in_scan_us": 1e6 * t_scan,
               "vmap_per_element_us": 1e6 * t_batch, "batch": nb,
               "pinocchio": PIN_EQUIVALENT[name], "pinocchio_call_us": None}
        if pin:
            row["pinocchio_call_us"] = 1e6 * pin_call_s(
                pin, pm, pd, PIN_EQUIVALENT[name], *(np.asarray(x[:64]) for x in (Q, QD, U)),
                repeats=cfg.repeats + 1)
        rows.append(row)
    return {"rows": rows, "batch": nb, "scan_calls": min(cfg.dyn_scan, nb)}


def bench_pinocchio(cfg: Config, progress) -> dict:
    arm = puma560(armature=True, friction=False)
    ref = ct_reference(n_steps=cfg.pin_steps)
    n_steps = ref[0].shape[0]
    out = {"steps": n_steps, "dt_s": CT_DT, "gains": {"kp": CT_GAINS[0], "kd": CT_GAINS[1]},
           "displacement_rad": list(CT_DISPLACEMENT),
           "control_law": ("tau = M qdd* + C(q,qd) qd* + G - Kp e - Kd ed; "
                           "qdd = M^-1(tau - C qd - G)")}
    # jaxbiman
    ref_j = tuple(jnp.asarray(r) for r in ref)
    args = (arm, ref_j[0][0], ref_j, jnp.asarray(CT_DT), CT_GAINS[0], CT_GAINS[1])
    compiled, compile_s = compile_timed(ct_scan_jit, *args)
    t = timeit(compiled, *args, repeats=cfg.repeats + 1, budget_s=cfg.budget_s)
    qs_jax, q_end_jax, _ = compiled(*args)
    qs_jax = np.asarray(qs_jax)
    final_err = float(np.max(np.abs(np.asarray(q_end_jax) - ref[0][-1])))
    out["jaxbiman"] = {"compile_s": compile_s, **t, "steps_per_s": n_steps / t["median_s"],
                       "max_tracking_error_rad": float(np.max(np.abs(qs_jax - ref[0]))),
                       "final_error_rad": final_err}
    pin = import_pinocchio()
    if pin is None:
        out["pinocchio"] = {"error": PIN_MISSING}
        return out
    progress("  checking the Pinocchio model against jaxbiman")
    model, info = build_pinocchio_model(arm)
    check = check_pinocchio_model(arm)
    out["model_check"] = check
    tol = 1e-10
    bad = {k: v for k, v in check["max_abs_diff"].items() if k != "coriolis" and v > tol}
    if bad:
        out["pinocchio"] = {"error": f"Pinocchio model disagrees with jaxbiman: {bad}"}
        return out
    out["coriolis_matches_christoffel"] = check["max_abs_diff"]["coriolis"] <= tol
    if not out["coriolis_matches_christoffel"]:  # pragma: no cover - not so for pin 4.1
        out["note"] = ("Pinocchio's C differs from the Christoffel C; C qd* differs between "
                       "valid factorizations, so compare trajectories with care")
    progress(f"  Pinocchio loop, {n_steps} steps")
    ct_job_pinocchio(model, info, tuple(r[:50] for r in ref))  # warm-up
    times = []
    for _ in range(cfg.pin_repeats):
        t0 = time.perf_counter()
        qs_pin, q_end_pin, _ = ct_job_pinocchio(model, info, ref)
        times.append(time.perf_counter() - t0)
        if sum(times) > cfg.budget_s:
            break
    med = statistics.median(times)
    out["pinocchio"] = {"version": pin.__version__, "median_s": med, "min_s": min(times),
                        "repeats": len(times), "steps_per_s": n_steps / med,
                        "final_error_rad": float(np.max(np.abs(q_end_pin - ref[0][-1]))),
                        "calls_per_step": "crba, computeCoriolisMatrix, "
                                          "computeGeneralizedGravity, aba"}
    out["max_abs_q_diff_rad"] = float(max(np.max(np.abs(qs_pin - qs_jax)),
                                          np.max(np.abs(q_end_pin - np.asarray(q_end_jax)))))
    out["speed_ratio_jax_over_pin"] = out["jaxbiman"]["steps_per_s"] / out["pinocchio"][
        "steps_per_s"]
    return out


# --------------------------------------------------------------------------- 8. MuJoCo


def bench_mujoco(cfg: Config, progress) -> dict:
    """MuJoCo side by side on the same two PUMA 560s (the model checked first): its batched
    ``mujoco.rollout`` on 1 and all cores, its C step loop and a Python loop, against
    jaxbiman's batched fast engine on every core and one jaxbiman rollout (both engines), with
    the ratios. MuJoCo's rows are physics only; jaxbiman's run the whole paper scenario."""
    if import_mujoco() is None:
        return {"error": MUJOCO_MISSING}
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    sc = paper()
    progress("  MuJoCo: the model against jaxbiman's M, C qd + G and hand positions")
    check = check_mujoco_model(sc)
    progress(f"  MuJoCo: mujoco.rollout, batch {cfg.mujoco_batch} x {cfg.mujoco_steps} steps, "
             f"1 and {cores} threads; the C step loop; a Python loop")
    mj = mujoco_rows(sc, cfg.mujoco_batch, cfg.mujoco_steps, threads=sorted({1, cores}),
                     repeats=cfg.repeats)
    progress(f"  jaxbiman: batched fast engine, batch {cfg.mujoco_batch}, {cores} devices")
    batched = batch_subprocess(cores, [cfg.mujoco_batch], cfg.batch_steps, "fast", "float64",
                               cfg)[0]
    single = {}
    for engine in ("fast", "reference"):
        progress(f"  jaxbiman: one rollout, {engine} engine, {sc.n_steps} steps")
        compiled, compile_s = compile_timed(jax.jit(partial(simulate.evaluate, engine=engine)),
                                            sc)
        t = timeit(compiled, sc, repeats=cfg.repeats, budget_s=cfg.budget_s)
        single[engine] = {"compile_s": compile_s, **t, "steps": sc.n_steps * sc.substeps,
                          "steps_per_s": sc.n_steps * sc.substeps / t["median_s"]}
    rate = {(r["path"], r["threads"]): r["steps_per_s"] for r in mj["rows"]}
    best_single = max(x["steps_per_s"] for x in single.values())
    ratios = {"batched_vs_rollout_1_thread": batched.get("steps_per_s", np.nan)
              / rate[("mujoco.rollout", 1)],
              f"batched_vs_rollout_{cores}_threads": batched.get("steps_per_s", np.nan)
              / rate[("mujoco.rollout", cores)],
              "single_vs_c_loop": best_single / rate[("mj_step(nstep) C loop", 1)],
              "single_vs_python_loop": best_single
              / rate[("Python loop of mj_step + numpy PD", 1)]}
    return {"cores": cores, "check": check, "mujoco": mj, "batched": batched,
            "single": single, "ratios": ratios}
