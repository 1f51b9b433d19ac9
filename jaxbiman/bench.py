"""Benchmarks of the simulator on the machine it runs on (``jaxbiman bench [--quick] [--json F]``).

Sections (each timed after a warm-up, median of several repeats, ``jax.block_until_ready``):

1. one paper rollout (``hybrid_external``, 4800 control steps of two arms): compile and run
   time of the metrics-only evaluate and of the rollout with its log;
2. batched throughput: ``vmap`` of the evaluate over scenarios that differ in vibration
   amplitude, for several batch sizes, on a shorter horizon;
3. one gradient through the rollout, d(sum rms_tracking_error)/d(controller.task.q_stiffness):
   compile and run time relative to the forward pass, and XLA's memory analysis, plain and
   with ``jax.checkpoint`` around the scan body;
4. the dynamics alone (mass matrix, inverse and forward dynamics, the fused ``arm_terms``):
   one jitted call, per call inside a jitted scan, per element of a ``vmap`` over 4096 q;
5. Pinocchio side by side: one PUMA 560 under computed-torque control, semi-implicit Euler at
   1 ms for 4800 steps, as a Python loop over Pinocchio and as a jitted ``lax.scan`` over
   jaxbiman; the Pinocchio model is built from the same DH rows and checked first.

``run_bench`` returns every number as a JSON-able dict; ``format_table`` renders it.
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import statistics
import sys
import time
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from . import robot, simulate, sweep, trajectory
from .linalg import mv, spd_solve
from .puma560 import QN, puma560
from .scenarios import paper_scenario, validate
from .trees import cast_floating

__all__ = [
    "run_bench",
    "format_table",
    "environment",
    "build_pinocchio_model",
    "check_pinocchio_model",
    "ct_reference",
    "ct_job_jax",
    "ct_job_pinocchio",
    "PIN_MISSING",
]

#: what the Pinocchio rows say when the package is absent.
PIN_MISSING = "pinocchio not installed: pip install .[bench]"

#: the one-arm computed-torque job of section 5.
CT_GAINS = (100.0, 20.0)  # Kp 1/s^2, Kd 1/s (diagonal): critically damped at 10 rad/s
CT_DISPLACEMENT = (0.3, -0.2, 0.2, 0.1, 0.1, 0.1)  # rad, from QN
CT_DURATION = 4.8  # s
CT_DT = 1e-3  # s


@dataclasses.dataclass(frozen=True)
class _Config:
    repeats: int  # timed repeats after one warm-up (fewer when one run is slow)
    budget_s: float  # stop repeating a measurement once its timed runs add up to this
    batch_sizes: tuple
    batch_steps: int  # horizon of the batched sweep, control steps
    grad_steps: int  # horizon of the gradient section
    dyn_batch: int
    dyn_scan: int  # calls per jitted scan in section 4
    pin_repeats: int
    reference_sizes: tuple = (1, 256, 1024)  # batch sizes of the reference engine
    multi_sizes: tuple = (1024, 4096)  # batch sizes on every core, float64 and float32
    grad_batch: int = 64  # batch of the batched gradient in section 3
    pin_steps: int = int(round(CT_DURATION / CT_DT))  # steps of the section-5 job


_QUICK = _Config(repeats=2, budget_s=5.0, batch_sizes=(1, 256), batch_steps=100,
                 grad_steps=500, dyn_batch=4096, dyn_scan=200, pin_repeats=2,
                 reference_sizes=(256,), multi_sizes=(256,), grad_batch=8)
_FULL = _Config(repeats=5, budget_s=20.0, batch_sizes=(1, 16, 256, 1024, 4096), batch_steps=200,
                grad_steps=4800, dyn_batch=4096, dyn_scan=1000, pin_repeats=5)


# --------------------------------------------------------------------------- timing helpers


def _block(x):
    return jax.block_until_ready(x)


def _timeit(fn, *args, repeats: int, budget_s: float, warmup: int = 1) -> dict:
    """Median wall time of ``fn(*args)`` over ``repeats`` runs after ``warmup`` runs."""
    for _ in range(warmup):
        _block(fn(*args))
    times = []
    for _ in range(max(repeats, 1)):
        t0 = time.perf_counter()
        _block(fn(*args))
        times.append(time.perf_counter() - t0)
        if sum(times) > budget_s:
            break
    return {"median_s": statistics.median(times), "min_s": min(times), "repeats": len(times)}


def _compile(fn, *args):
    """AOT-compile a jitted ``fn`` for ``args``; returns (compiled, seconds to lower+compile)."""
    t0 = time.perf_counter()
    compiled = fn.lower(*args).compile()
    return compiled, time.perf_counter() - t0


def _memory(compiled) -> dict | None:
    """XLA's memory analysis of a compiled computation, bytes (None where unsupported)."""
    try:
        ma = compiled.memory_analysis()
    except Exception:  # noqa: BLE001 - backends without the analysis
        return None
    if ma is None:
        return None
    keys = ("temp_size_in_bytes", "argument_size_in_bytes", "output_size_in_bytes",
            "alias_size_in_bytes", "generated_code_size_in_bytes")
    out = {k: int(getattr(ma, k, 0) or 0) for k in keys}
    out["peak_estimate_bytes"] = (out["temp_size_in_bytes"] + out["argument_size_in_bytes"]
                                  + out["output_size_in_bytes"] - out["alias_size_in_bytes"])
    return out


def environment() -> dict:
    """What the numbers were measured on."""
    try:
        affinity = len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        affinity = os.cpu_count()
    try:
        import jaxlib

        jaxlib_version = jaxlib.__version__
    except (ImportError, AttributeError):
        jaxlib_version = None
    pin = _import_pinocchio()
    return {
        "platform": platform.platform(),
        "machine": platform.machine(),
        "processor": platform.processor() or _cpu_model(),
        "cpu_count": os.cpu_count(),
        "cpus_usable": affinity,
        "python": sys.version.split()[0],
        "numpy": np.__version__,
        "jax": jax.__version__,
        "jaxlib": jaxlib_version,
        "backend": jax.default_backend(),
        "devices": [str(d) for d in jax.devices()],
        "dtype": str(jnp.result_type(float)),
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
        "pinocchio": getattr(pin, "__version__", None) if pin else None,
        "time": time.strftime("%Y-%m-%d %H:%M:%S"),
    }


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return ""


# --------------------------------------------------------------------------- 1. one rollout


def _paper(n_steps: int | None = None):
    sc = paper_scenario("hybrid_external")
    return sc if n_steps is None else sc.replace(n_steps=n_steps)


def _bench_rollout(cfg: _Config) -> dict:
    sc = _paper()
    steps = sc.n_steps * sc.substeps
    out = {"scenario": "hybrid_external", "control_steps": sc.n_steps,
           "physics_steps": steps, "arms": 2}
    paths = (("evaluate", partial(simulate.evaluate, engine="reference")),
             ("rollout", partial(simulate.rollout, engine="reference")),
             ("evaluate_fast", partial(simulate.evaluate, engine="fast")))
    for name, path in paths:
        fn = jax.jit(path)
        compiled, compile_s = _compile(fn, sc)
        t = _timeit(compiled, sc, repeats=cfg.repeats, budget_s=cfg.budget_s)
        out[name] = {"compile_s": compile_s, **t, "steps_per_s": steps / t["median_s"],
                     "memory": _memory(compiled)}
        if name == "evaluate":
            s = compiled(sc)
            out["completed"] = bool(s.completed)
            out["rms_tracking_error"] = np.asarray(s.rms_tracking_error).tolist()
    return out


# --------------------------------------------------------------------------- 2. batches


def batch_rows(sizes, steps: int, engine: str, dtype: str = "float64", repeats: int = 2,
               budget_s: float = 10.0) -> list:
    """Throughput of ``vmap(evaluate)`` over ``sizes`` conditions (vibration amplitude in
    [0, 20] N) on every device of this process (the batch sharded over them, as sweeps do)."""
    sc = _paper(steps)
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
        compiled, compile_s = _compile(fn, batched)
        t = _timeit(compiled, batched, repeats=repeats, budget_s=budget_s)
        done = float(np.mean(np.asarray(compiled(batched).completed)))
        total = size * sc.n_steps * sc.substeps
        rows.append({"batch": size, "engine": engine, "dtype": dtype, "devices": len(devices),
                     "control_steps": sc.n_steps, "compile_s": compile_s, **t,
                     "steps_per_s": total / t["median_s"],
                     "us_per_step": 1e6 * t["median_s"] / total, "completed_fraction": done})
    return rows


def _batch_subprocess(devices: int, sizes, steps, engine, dtype, cfg) -> list:
    """:func:`batch_rows` in a fresh process with ``devices`` XLA:CPU devices (the device count
    must be set before JAX starts)."""
    import subprocess

    code = ("import json, jax\n"
            f"jax.config.update('jax_num_cpu_devices', {devices})\n"
            "jax.config.update('jax_enable_x64', True)\n"
            "from jaxbiman import bench\n"
            f"rows = bench.batch_rows({list(sizes)!r}, {steps}, {engine!r}, {dtype!r}, "
            f"{cfg.repeats}, {cfg.budget_s})\n"
            "print('JSON' + json.dumps(rows))\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    for line in res.stdout.splitlines():
        if line.startswith("JSON"):
            return json.loads(line[4:])
    return [{"batch": s, "engine": engine, "dtype": dtype, "devices": devices,
             "error": (res.stderr.strip().splitlines() or ["failed"])[-1]} for s in sizes]


def _bench_batch(cfg: _Config, progress) -> dict:
    rows = []
    progress(f"  fast engine, sizes {cfg.batch_sizes}, 1 device")
    rows += batch_rows(cfg.batch_sizes, cfg.batch_steps, "fast", repeats=cfg.repeats,
                       budget_s=cfg.budget_s)
    progress(f"  reference engine, sizes {cfg.reference_sizes}, 1 device")
    rows += batch_rows(cfg.reference_sizes, cfg.batch_steps, "reference", repeats=cfg.repeats,
                       budget_s=cfg.budget_s)
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    for dtype in ("float64", "float32"):
        progress(f"  fast engine, {dtype}, {cores} devices (one per core)")
        rows += _batch_subprocess(cores, cfg.multi_sizes, cfg.batch_steps, "fast", dtype, cfg)
    return {"horizon_steps": cfg.batch_steps, "vary": "vibration.amplitude in [0, 20] N",
            "cores": cores, "rows": rows}


# --------------------------------------------------------------------------- 3. gradient


def _loss(evaluate, q_stiffness, sc):
    summary = evaluate(sc.replace(controller__task__q_stiffness=q_stiffness))
    return jnp.sum(summary.rms_tracking_error)


def _bench_grad(cfg: _Config, progress) -> dict:
    sc = _paper(cfg.grad_steps)
    qs = jnp.asarray(sc.controller.task.q_stiffness)
    out = {"control_steps": sc.n_steps, "wrt": "controller.task.q_stiffness (6,)",
           "loss": "sum(rms_tracking_error)"}
    fwd = jax.jit(partial(_loss, partial(simulate.evaluate, engine="reference")))
    compiled, compile_s = _compile(fwd, qs, sc)
    t = _timeit(compiled, qs, sc, repeats=cfg.repeats, budget_s=cfg.budget_s)
    out["forward"] = {"compile_s": compile_s, **t, "memory": _memory(compiled)}
    value = float(compiled(qs, sc))
    variants = (("grad", partial(simulate.evaluate, engine="reference")),
                ("grad_checkpointed", partial(simulate.evaluate, checkpoint=True,
                                              engine="reference")))
    grads = {}
    for name, evaluate in variants:
        progress(f"  {name}")
        g = jax.jit(jax.grad(partial(_loss, evaluate)))
        compiled, compile_s = _compile(g, qs, sc)
        t = _timeit(compiled, qs, sc, repeats=cfg.repeats, budget_s=cfg.budget_s)
        grads[name] = np.asarray(compiled(qs, sc))
        out[name] = {"compile_s": compile_s, **t, "memory": _memory(compiled),
                     "ratio_to_forward": t["median_s"] / out["forward"]["median_s"]}
    out["loss_value"] = value
    if "grad" in grads:
        out["gradient"] = grads["grad"].tolist()
    if len(grads) == 2:
        g0, g1 = grads["grad"], grads["grad_checkpointed"]
        out["checkpoint_max_rel_diff"] = float(np.max(np.abs(g1 - g0))
                                               / max(np.max(np.abs(g0)), 1e-300))
    out["checkpoint_note"] = "simulate.evaluate(checkpoint=True): jax.checkpoint on the scan body"
    out["batched"] = _bench_batched_grad(cfg, progress)
    return out


def _bench_batched_grad(cfg: _Config, progress) -> list:
    """d mean(rms_tracking_error) / d q_stiffness over a vmapped batch, both engines, with
    ``jax.checkpoint`` per step (plain reverse mode would store every step of every element)."""
    sc = _paper(cfg.grad_steps)
    batched, in_axes = sweep.batched_scenario(
        sc, {"vibration.amplitude": np.linspace(0.0, 20.0, cfg.grad_batch)})
    qs = jnp.asarray(sc.controller.task.q_stiffness)
    rows = []
    for engine in ("reference", "fast"):
        ev = jax.vmap(partial(simulate.evaluate, engine=engine, checkpoint=True),
                      in_axes=(in_axes,))
        loss = lambda q, b, ev=ev: jnp.mean(
            ev(b.replace(controller__task__q_stiffness=q)).rms_tracking_error)
        row = {"engine": engine, "batch": cfg.grad_batch, "control_steps": sc.n_steps}
        for name, fn in (("forward", jax.jit(loss)), ("grad", jax.jit(jax.grad(loss)))):
            progress(f"  batched {name}, {engine} engine, {cfg.grad_batch} x {sc.n_steps}")
            compiled, compile_s = _compile(fn, qs, batched)
            t = _timeit(compiled, qs, batched, repeats=cfg.repeats, budget_s=cfg.budget_s)
            row[name] = {"compile_s": compile_s, **t, "memory": _memory(compiled)}
            if name == "grad":
                row["gradient"] = np.asarray(compiled(qs, batched)).tolist()
        row["ratio_to_forward"] = row["grad"]["median_s"] / row["forward"]["median_s"]
        rows.append(row)
    g_ref, g_fast = (np.asarray(r["gradient"]) for r in rows)
    rows[1]["max_rel_diff_to_reference"] = float(np.max(np.abs(g_fast - g_ref))
                                                 / max(np.max(np.abs(g_ref)), 1e-300))
    return rows


# --------------------------------------------------------------------------- 4. dynamics


def _dyn_functions(arm):
    return {
        "mass_matrix": (lambda q, qd, u: robot.mass_matrix(arm, q)),
        "inverse_dynamics": (lambda q, qd, u: robot.inverse_dynamics(arm, q, qd, u)),
        "forward_dynamics": (lambda q, qd, u: robot.forward_dynamics(arm, q, qd, u)),
        "coriolis_matrix": (lambda q, qd, u: robot.coriolis_matrix(arm, q, qd)),
        "arm_terms": (lambda q, qd, u: robot.arm_terms(arm, q)),
        "arm_terms + C qd": (lambda q, qd, u: _bias(robot.arm_terms(arm, q), qd)),
    }


def _bias(terms, qd):
    return terms, terms.velocity_product(qd)


_PIN_EQUIVALENT = {
    "mass_matrix": "crba",
    "inverse_dynamics": "rnea",
    "forward_dynamics": "aba",
    "coriolis_matrix": "computeCoriolisMatrix",
    "arm_terms": "computeAllTerms",
    "arm_terms + C qd": "computeAllTerms",
}


def _per_call_python(fn, args_list, repeats: int) -> float:
    """Median over repeats of the mean seconds per call of a Python loop over args_list."""
    means = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for args in args_list:
            _block(fn(*args))
        means.append((time.perf_counter() - t0) / len(args_list))
    return statistics.median(means)


def _scan_sum(f):
    """A function of stacked (Q, QD, U) that calls ``f`` once per row inside ``lax.scan``."""

    def run(Q, QD, U):
        def body(acc, x):
            leaves = jax.tree_util.tree_leaves(f(*x))
            return acc + sum(jnp.sum(v) for v in leaves), None

        return jax.lax.scan(body, jnp.zeros((), Q.dtype), (Q, QD, U))[0]

    return run


def _pin_call_s(pin, model, data, which, Q, QD, U, repeats: int) -> float:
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


def _bench_dynamics(cfg: _Config, progress) -> dict:
    arm = puma560()
    rng = np.random.default_rng(0)
    nb = cfg.dyn_batch
    Q = jnp.asarray(rng.uniform(-np.pi, np.pi, (nb, 6)))
    QD = jnp.asarray(rng.uniform(-2, 2, (nb, 6)))
    U = jnp.asarray(rng.uniform(-5, 5, (nb, 6)))
    pin = _import_pinocchio()
    pm = build_pinocchio_model(arm)[0] if pin else None
    pd = pm.createData() if pin else None
    rows = []
    for name, f in _dyn_functions(arm).items():
        progress(f"  {name}")
        single = jax.jit(f)
        args = [(Q[i], QD[i], U[i]) for i in range(64)]
        _block(single(*args[0]))
        t_single = _per_call_python(single, args, cfg.repeats + 1)

        k = min(cfg.dyn_scan, nb)

        scan_c, _ = _compile(jax.jit(_scan_sum(f)), Q[:k], QD[:k], U[:k])
        t_scan = _timeit(scan_c, Q[:k], QD[:k], U[:k], repeats=cfg.repeats + 1,
                         budget_s=cfg.budget_s)["median_s"] / k
        batched_c, _ = _compile(jax.jit(jax.vmap(f)), Q, QD, U)
        t_batch = _timeit(batched_c, Q, QD, U, repeats=cfg.repeats + 1,
                          budget_s=cfg.budget_s)["median_s"] / nb
        row = {"function": name, "single_call_us": 1e6 * t_single, "in_scan_us": 1e6 * t_scan,
               "vmap_per_element_us": 1e6 * t_batch, "batch": nb,
               "pinocchio": _PIN_EQUIVALENT[name], "pinocchio_call_us": None}
        if pin:
            row["pinocchio_call_us"] = 1e6 * _pin_call_s(
                pin, pm, pd, _PIN_EQUIVALENT[name], *(np.asarray(x[:64]) for x in (Q, QD, U)),
                repeats=cfg.repeats + 1)
        rows.append(row)
    return {"rows": rows, "batch": nb, "scan_calls": min(cfg.dyn_scan, nb)}


# --------------------------------------------------------------------------- 5. Pinocchio


def _import_pinocchio():
    try:
        import pinocchio
    except ImportError:
        return None
    return pinocchio


def _dh_placement(pin, d, a, alpha):
    """SE3 of Tz(d) Tx(a) Rx(alpha)."""
    c, s = np.cos(alpha), np.sin(alpha)
    R = np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    return pin.SE3(R, np.array([a, 0.0, d]))


def build_pinocchio_model(arm=None):
    """A Pinocchio model of a standard-DH :class:`~jaxbiman.robot.Arm` (default: PUMA 560).

    Joint i is a revolute-z joint at frame i-1 (turned by the DH offset); the link frame i is
    ``Tz(d_i) Tx(a_i) Rx(alpha_i)`` after it, which places the body inertia (given about the COM
    in link frame i) and the next joint. Armature ``Jm G^2`` goes to ``model.armature``; friction
    is not modelled.

    Returns:
        ``(model, info)``; info says whether crba and aba include the armature (checked here) so
        callers can add it by hand where they do not.

    Raises:
        ImportError: with :data:`PIN_MISSING` when Pinocchio is absent.
    """
    pin = _import_pinocchio()
    if pin is None:
        raise ImportError(PIN_MISSING)
    arm = puma560() if arm is None else arm
    d, a, alpha, offset = (np.asarray(getattr(arm, k), np.float64)
                           for k in ("d", "a", "alpha", "offset"))
    mass, com, inertia = (np.asarray(getattr(arm, k), np.float64)
                          for k in ("mass", "com", "inertia"))
    model = pin.Model()
    model.name = "puma560_dh"
    parent, prev = 0, pin.SE3.Identity()
    for i in range(arm.n):
        c, s = np.cos(offset[i]), np.sin(offset[i])
        rz = pin.SE3(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), np.zeros(3))
        jid = model.addJoint(parent, pin.JointModelRZ(), prev * rz, f"joint{i + 1}")
        link = _dh_placement(pin, d[i], a[i], alpha[i])
        model.appendBodyToJoint(jid, pin.Inertia(mass[i], com[i], inertia[i]), link)
        parent, prev = jid, link
    model.armature = np.asarray(arm.armature, np.float64)
    model.gravity = pin.Motion(np.asarray(arm.gravity, np.float64), np.zeros(3))

    # does Pinocchio put the armature on the diagonal of M (crba) and into aba?
    bare = model.copy()
    bare.armature = np.zeros(arm.n)
    data, data0 = model.createData(), bare.createData()
    q = np.linspace(-1.0, 1.0, arm.n)
    qd = np.linspace(0.5, -0.5, arm.n)
    tau = np.linspace(-2.0, 3.0, arm.n)
    dM = _sym(pin.crba(model, data, q)) - _sym(pin.crba(bare, data0, q))
    crba_ok = bool(np.allclose(dM, np.diag(model.armature), atol=1e-12))
    M = _sym(pin.crba(bare, data0, q)) + np.diag(model.armature)
    nle = pin.rnea(bare, data0, q, qd, np.zeros(arm.n))
    aba_ok = bool(np.allclose(pin.aba(model, data, q, qd, tau),
                              np.linalg.solve(M, tau - nle), atol=1e-9))
    M_raw = np.array(pin.crba(model, data, q))
    info = {"crba_includes_armature": crba_ok, "aba_includes_armature": aba_ok,
            "crba_fills_lower_triangle": bool(np.allclose(M_raw, M_raw.T))}
    return model, info


def _sym(M):
    """Symmetric matrix from the upper triangle (what crba is documented to fill)."""
    M = np.asarray(M)
    return np.triu(M) + np.triu(M, 1).T


def _pin_mass(pin, model, data, q, info):
    M = _sym(pin.crba(model, data, q))
    return M if info["crba_includes_armature"] else M + np.diag(model.armature)


def check_pinocchio_model(arm=None, samples: int = 8, seed: int = 0) -> dict:
    """Largest differences between Pinocchio and jaxbiman at random states (float64).

    Keys: fkine, mass (M), gravity (G), bias (C qd + G, from rnea with qdd = 0), coriolis
    (Pinocchio's computeCoriolisMatrix against jaxbiman's Christoffel C from autodiff of M),
    coriolis_times_qd (the same times qd), velocity_product and coriolis_times (Pinocchio's
    C qd and C v against the hot path's ``ArmTerms.velocity_product`` / ``coriolis_times``),
    forward (aba against forward_dynamics).
    """
    pin = _import_pinocchio()
    arm = puma560() if arm is None else arm
    model, info = build_pinocchio_model(arm)
    data = model.createData()
    n = arm.n
    rng = np.random.default_rng(seed)
    err = dict.fromkeys(("fkine", "mass", "gravity", "bias", "coriolis", "coriolis_times_qd",
                         "velocity_product", "coriolis_times", "forward"), 0.0)
    jit = {k: jax.jit(partial(f, arm)) for k, f in (
        ("fkine", robot.fkine), ("mass", robot.mass_matrix), ("gravity", robot.gravity_torque),
        ("coriolis", robot.coriolis_matrix), ("forward", robot.forward_dynamics),
        ("terms", _hot_path))}
    for _ in range(samples):
        q = rng.uniform(-np.pi, np.pi, n)
        qd = rng.uniform(-2.0, 2.0, n)
        tau = rng.uniform(-10.0, 10.0, n)
        pin.forwardKinematics(model, data, q)
        diffs = {
            "fkine": data.oMi[n].homogeneous - np.asarray(jit["fkine"](q)),
            "mass": _pin_mass(pin, model, data, q, info) - np.asarray(jit["mass"](q)),
        }
        G_jax = np.asarray(jit["gravity"](q))
        C_jax = np.asarray(jit["coriolis"](q, qd))
        diffs["gravity"] = pin.computeGeneralizedGravity(model, data, q) - G_jax
        diffs["bias"] = pin.rnea(model, data, q, qd, np.zeros(n)) - (C_jax @ qd + G_jax)
        C_pin = np.array(pin.computeCoriolisMatrix(model, data, q, qd))
        diffs["coriolis"] = C_pin - C_jax
        diffs["coriolis_times_qd"] = C_pin @ qd - C_jax @ qd
        v = rng.uniform(-2.0, 2.0, n)
        h, cv = (np.asarray(x) for x in jit["terms"](q, qd, v))
        diffs["velocity_product"] = C_pin @ qd - h
        diffs["coriolis_times"] = C_pin @ v - cv
        fwd = np.asarray(jit["forward"](q, qd, tau))
        diffs["forward"] = (pin.aba(model, data, q, qd, tau) - fwd
                            if info["aba_includes_armature"] else np.zeros(n))
        for k, v in diffs.items():
            err[k] = max(err[k], float(np.max(np.abs(v))))
    return {"max_abs_diff": err, "samples": samples, **info}


def _hot_path(arm, q, qd, v):
    """C(q, qd) qd and C(q, qd) v the simulator's way (analytic, from arm_terms)."""
    terms = robot.arm_terms(arm, q)
    return terms.velocity_product(qd), terms.coriolis_times(qd, v)


def ct_reference(q0=QN, displacement=CT_DISPLACEMENT, duration=CT_DURATION, dt=CT_DT,
                 n_steps: int | None = None):
    """Minimum-jerk joint reference q0 -> q0 + displacement over ``duration`` s, sampled at
    t_k = k dt: (q, qd, qdd), each (N, n) float64 numpy."""
    n_steps = int(round(duration / dt)) if n_steps is None else n_steps
    t = np.arange(n_steps) * dt
    s = np.clip(t / duration, 0.0, 1.0)
    G, dG, ddG = (np.asarray(x) for x in trajectory.minimum_jerk(s))
    dq = np.asarray(displacement, np.float64)
    q0 = np.asarray(q0, np.float64)
    return (q0 + G[:, None] * dq, (dG / duration)[:, None] * dq,
            (ddG / duration**2)[:, None] * dq)


def _ct_scan(arm, q0, ref, dt, kp, kd):
    def step(carry, r):
        q, qd = carry
        q_ref, qd_ref, qdd_ref = r
        tm = robot.arm_terms(arm, q)
        c_ref = tm.coriolis_times(qd, qd_ref)  # C(q, qd) qd*, Christoffel C
        tau = mv(tm.mass, qdd_ref) + c_ref + tm.gravity - kp * (q - q_ref) - kd * (qd - qd_ref)
        qdd = spd_solve(tm.mass, tau - tm.velocity_product(qd) - tm.gravity)  # as the engine
        qd = qd + dt * qdd  # semi-implicit Euler
        return (q + dt * qd, qd), q

    (q, qd), qs = jax.lax.scan(step, (q0, jnp.zeros_like(q0)), ref)
    return qs, q, qd


_ct_scan_jit = jax.jit(_ct_scan)


def ct_job_jax(arm=None, ref=None, dt=CT_DT, gains=CT_GAINS):
    """The one-arm computed-torque job with jaxbiman under ``lax.scan``.

    ``tau = M qdd* + C(q, qd) qd* + G - Kp e - Kd ed`` (Christoffel C, ``coriolis_times``), then
    ``qdd = M^-1 (tau - C qd - G)`` (``velocity_product``, Cholesky) and semi-implicit Euler, as
    the simulator's hot path does. Starts at rest on the reference.

    Returns:
        (q (N, n) before each step, q after the last step, qd after the last step), jax arrays.
    """
    arm = puma560() if arm is None else arm
    ref = ct_reference() if ref is None else ref
    ref = tuple(jnp.asarray(r) for r in ref)
    return _ct_scan_jit(arm, ref[0][0], ref, jnp.asarray(dt), gains[0], gains[1])


def ct_job_pinocchio(model, info, ref, dt=CT_DT, gains=CT_GAINS):
    """The same job as :func:`ct_job_jax` in a Python loop over Pinocchio (crba,
    computeCoriolisMatrix, computeGeneralizedGravity, aba). Returns numpy arrays like it."""
    pin = _import_pinocchio()
    data = model.createData()
    kp, kd = gains
    q_ref, qd_ref, qdd_ref = ref
    q = np.array(q_ref[0], np.float64)
    qd = np.zeros_like(q)
    out = np.empty_like(q_ref)
    armature = None if info["crba_includes_armature"] else np.diag(model.armature)
    use_aba = info["aba_includes_armature"]
    for k in range(q_ref.shape[0]):
        out[k] = q
        M = _sym(pin.crba(model, data, q))
        if armature is not None:
            M = M + armature
        C = pin.computeCoriolisMatrix(model, data, q, qd)
        G = pin.computeGeneralizedGravity(model, data, q)
        tau = M @ qdd_ref[k] + C @ qd_ref[k] + G - kp * (q - q_ref[k]) - kd * (qd - qd_ref[k])
        if use_aba:
            qdd = pin.aba(model, data, q, qd, tau)
        else:
            qdd = np.linalg.solve(M, tau - C @ qd - G)
        qd = qd + dt * qdd
        q = q + dt * qd
    return out, q, qd


def _bench_pinocchio(cfg: _Config, progress) -> dict:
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
    compiled, compile_s = _compile(_ct_scan_jit, *args)
    t = _timeit(compiled, *args, repeats=cfg.repeats + 1, budget_s=cfg.budget_s)
    qs_jax, q_end_jax, _ = compiled(*args)
    qs_jax = np.asarray(qs_jax)
    final_err = float(np.max(np.abs(np.asarray(q_end_jax) - ref[0][-1])))
    out["jaxbiman"] = {"compile_s": compile_s, **t, "steps_per_s": n_steps / t["median_s"],
                       "max_tracking_error_rad": float(np.max(np.abs(qs_jax - ref[0]))),
                       "final_error_rad": final_err}
    pin = _import_pinocchio()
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


# --------------------------------------------------------------------------- driver


_SECTIONS = (
    ("rollout", "1/5 one paper rollout (hybrid_external, two arms)"),
    ("batch", "2/5 batched throughput (vmap over vibration amplitude)"),
    ("gradient", "3/5 gradient through the rollout"),
    ("dynamics", "4/5 dynamics per call"),
    ("pinocchio", "5/5 one-arm computed-torque job: Pinocchio vs jaxbiman"),
)


def run_bench(quick: bool = False, json_path: str | None = None, progress=print) -> dict:
    """Run every section and return the results (also written to ``json_path`` if given).

    ``quick`` uses fewer repeats, smaller batches and shorter horizons for the batch and
    gradient sections; ``progress(msg)`` is called before each section.
    """
    cfg = _QUICK if quick else _FULL
    results = {"mode": "quick" if quick else "full", "environment": environment(),
               "config": dataclasses.asdict(cfg)}
    runners = {
        "rollout": lambda: _bench_rollout(cfg),
        "batch": lambda: _bench_batch(cfg, progress),
        "gradient": lambda: _bench_grad(cfg, progress),
        "dynamics": lambda: _bench_dynamics(cfg, progress),
        "pinocchio": lambda: _bench_pinocchio(cfg, progress),
    }
    t0 = time.perf_counter()
    for key, title in _SECTIONS:
        progress(title)
        results[key] = runners[key]()
    results["total_s"] = time.perf_counter() - t0
    if json_path:
        with open(json_path, "w") as f:
            json.dump(results, f, indent=2, default=_json_default)
    return results


def _json_default(x):
    if isinstance(x, (np.generic, jax.Array)):
        return np.asarray(x).tolist()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


# --------------------------------------------------------------------------- tables


def _table(headers, rows) -> str:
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


def format_table(results: dict) -> str:
    """Markdown tables of a :func:`run_bench` result."""
    env = results["environment"]
    out = [f"## jaxbiman bench ({results['mode']})", "",
           f"{env['platform']}, {env['processor']}, {env['cpus_usable']} of {env['cpu_count']} "
           f"CPUs usable; Python {env['python']}, jax {env['jax']} (jaxlib {env['jaxlib']}), "
           f"backend {env['backend']}, dtype {env['dtype']}; "
           f"pinocchio {env['pinocchio'] or 'not installed'}. Times: median of the repeats "
           "after a warm-up."]

    r = results.get("rollout")
    if r:
        out += ["", f"### 1. One paper rollout: {r['scenario']}, {r['control_steps']} control "
                f"steps, two arms (completed: {r['completed']})", ""]
        rows = [[name, _s(r[name]["compile_s"]), _s(r[name]["median_s"]),
                 _n(r[name]["steps_per_s"]), r[name]["repeats"]]
                for name in ("evaluate", "rollout", "evaluate_fast") if name in r]
        out.append(_table(["path", "compile", "run", "two-arm steps/s", "repeats"], rows))
        out.append("\nevaluate / rollout = metrics only / with the full log, reference engine "
                   "(the default for one unbatched run); evaluate_fast = the batched engine's "
                   "kernels on one rollout.")

    b = results.get("batch")
    if b:
        out += ["", f"### 2. Batched throughput: vmap of evaluate, {b['horizon_steps']}-step "
                f"horizon (shortened from 4800), {b['vary']}", ""]
        rows = []
        for x in b["rows"]:
            head = [x.get("engine", "reference"), x.get("dtype", "float64"), x.get("devices", 1),
                    x["batch"]]
            if "error" in x:
                rows.append(head + ["-", "-", "-", "-", x["error"]])
                continue
            rows.append(head + [_s(x["compile_s"]), _s(x["median_s"]), _n(x["steps_per_s"]),
                                _us(x["us_per_step"]), f"{x['completed_fraction']:.0%}"])
        out.append(_table(["engine", "dtype", "devices", "batch", "compile", "run",
                           "two-arm steps/s", "µs per two-arm step", "completed"], rows))
        out.append("\nDevices > 1: one XLA:CPU device per core (`jax_num_cpu_devices`), the "
                   "batch sharded over them, measured in a fresh process.")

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
        out.append(_table(["pass", "compile", "run", "x forward", "XLA temp memory",
                           "temp+args+out"], rows))
        if g.get("batched"):
            out += ["", "Batched gradient, d mean(rms_tracking_error) / d q_stiffness over a vmap "
                    "of the evaluate, jax.checkpoint per step:", ""]
            rows = [[r["engine"], f"{r['batch']} x {r['control_steps']}",
                     _s(r["forward"]["compile_s"]), _s(r["forward"]["median_s"]),
                     _s(r["grad"]["compile_s"]), _s(r["grad"]["median_s"]),
                     f"{r['ratio_to_forward']:.2f}", _mib(r["grad"]["memory"])]
                    for r in g["batched"]]
            out.append(_table(["engine", "batch x steps", "forward compile", "forward run",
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
        out.append(_table(["function", "jitted single call", f"in jitted scan ({d['scan_calls']})",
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
        out.append(_table(["implementation", "run", "steps/s", "final max abs(q - q*), rad"], rows))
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
    out.append(f"\nTotal bench time {results.get('total_s', 0):.0f} s.")
    return "\n".join(out)


if __name__ == "__main__":  # pragma: no cover
    import argparse

    jax.config.update("jax_enable_x64", True)

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true")
    parser.add_argument("--json", default=None)
    ns = parser.parse_args()
    print(format_table(run_bench(quick=ns.quick, json_path=ns.json)))
