"""The fast kernels (jaxbiman.engine.fast) against the readable reference they claim to equal:
arm dynamics to 1e-12 relative at random states, whole rollouts to 1e-10, under vmap, and the
fusion cut (a no-op on values that must survive XLA's simplifier)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from bases import hardware_base

import jaxbiman as jb
from jaxbiman import control, robot, simulate, sweep
from jaxbiman.core.algebra import merge, split
from jaxbiman.engine.fast import arm as K
from jaxbiman.engine.fast import tuples, xla

RTOL = 1e-12


def rel(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


def _states(n):
    rng = np.random.default_rng(7)
    return [(rng.uniform(-np.pi, np.pi, n), rng.uniform(-2, 2, n), rng.uniform(-2, 2, n))
            for _ in range(5)]


@pytest.fixture(scope="module")
def states():
    return _states(6)


ARM_MODELS = {"no_friction": lambda: jb.puma560(), "friction": lambda: jb.puma560(friction=True),
        "panda": jb.panda, "ur5": jb.ur5}


@pytest.fixture(scope="module", params=list(ARM_MODELS))
def arm(request):
    """The PUMA 560 (with and without friction) and the shipped URDF arms (7 and 6 joints)."""
    return ARM_MODELS[request.param]()


@pytest.fixture(scope="module")
def fast_terms():
    """Every arm kernel at one state, jitted once; returns arrays shaped like the reference."""

    @jax.jit
    def terms(arm, q, qd, w):
        k = K.constants(arm, q.dtype)
        ch = K.chain(k, tuples.split(q))
        links = K.link_inertias(k, ch)
        M, G = K.mass_and_gravity(k, ch, links)
        J = K.ee_jacobian(ch)
        Jm = jnp.stack([jnp.concatenate([tuples.merge(v), tuples.merge(o)]) for v, o in J], 1)
        elbow = K.point_jacobian(ch, ch.origins[2], 2)
        Je = jnp.stack([jnp.concatenate([tuples.merge(v), tuples.merge(o)]) for v, o in elbow],
                       1)
        R = jnp.stack([jnp.stack([tuples.merge(c) for c in Rf], 1) for Rf in ch.rotations])
        return dict(
            rotations=R, origins=tuples.merge(ch.origins), jacobian=Jm, elbow_jacobian=Je,
            mass=tuples.merge(M), gravity=tuples.merge(G),
            h_qd=tuples.merge(K.velocity_product(ch, links, tuples.split(qd))),
            h_w=tuples.merge(K.velocity_product(ch, links, tuples.split(w))),
            h_pair=[tuples.merge(h) for h in K.velocity_products(ch, links, tuples.split(qd),
                                                                 tuples.split(w))],
            jdot_w=tuples.merge(K.jacobian_rate_times(ch, tuples.split(w))),
            friction=tuples.merge(K.friction(k, tuples.split(qd))),
        )

    return terms


@jax.jit
def reference_terms(arm, q, qd, w):
    """The reference engine's arm terms at one state (robot.py), jitted as one program per arm
    rather than run operation by operation."""
    frames = robot.link_frames(arm, q)
    ref = robot.arm_terms(arm, q)
    return dict(
        rotations=frames[:, :3, :3], origins=frames[:, :3, 3], jacobian=robot.jacobian(arm, q),
        elbow_jacobian=ref.point_jacobian(2), mass=robot.mass_matrix(arm, q),
        gravity=robot.gravity_torque(arm, q), h_qd=ref.velocity_product(qd),
        # C(q, w) w and C(q, qd) w from the autodiff Christoffel symbols
        christoffel_w=robot.coriolis_matrix(arm, q, w) @ w,
        christoffel_qd_w=robot.coriolis_matrix(arm, q, qd) @ w,
        coriolis_times=ref.coriolis_times(qd, w),
        jdot_w=robot.jacobian_rate_times(frames, w), friction=robot.friction_torque(arm, qd))


def test_arm_kernels_equal_the_reference(arm, fast_terms):
    for q, qd, w in _states(arm.n):
        q, qd, w = jnp.asarray(q), jnp.asarray(qd), jnp.asarray(w)
        f, r = fast_terms(arm, q, qd, w), reference_terms(arm, q, qd, w)
        for key in ("rotations", "origins", "jacobian", "elbow_jacobian", "mass", "gravity",
                    "h_qd", "jdot_w", "friction"):
            assert rel(f[key], r[key]) < RTOL, key
        # C(q, w) w by RNEA against the reference's closed form and the autodiff Christoffel C
        assert rel(f["h_w"], r["christoffel_w"]) < 1e-11
        # the one bilinear pass: C(q, qd) qd and C(q, qd) w (the reference polarises three)
        assert rel(f["h_pair"][0], r["h_qd"]) < RTOL
        assert rel(f["h_pair"][1], r["coriolis_times"]) < RTOL
        assert rel(f["h_pair"][1], r["christoffel_qd_w"]) < 1e-11


def test_small_solves_equal_numpy():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(6, 6))
    A = A @ A.T + 6 * np.eye(6)
    b = rng.normal(size=6)
    x = tuples.merge(tuples.cho_solve(tuples.cholesky(tuples.split(jnp.asarray(A))),
                                      tuples.split(jnp.asarray(b))))
    assert rel(x, np.linalg.solve(A, b)) < RTOL
    assert rel(tuples.merge(tuples.cross(tuples.split(jnp.asarray(b[:3])),
                                         tuples.split(jnp.asarray(b[3:])))),
               np.cross(b[:3], b[3:])) < RTOL


def test_control_errors_give_the_same_numbers_in_both_layouts():
    """control.errors is the one definition: on arrays and on the fast engine's Vec layout
    (rotations by rows, algebra.rotation_error's two branches) it gives the same numbers."""
    rng = np.random.default_rng(5)
    v = [jnp.asarray(rng.normal(size=s)) for s in [(6,), (6,), (6,), (6,), (3,), (6,), (3,),
                                                   (6,)]]
    R, R_ref = (jnp.asarray(np.linalg.qr(rng.normal(size=(3, 3)))[0]) for _ in range(2))
    q, qd, q_ref, qd_ref, x, xd, x_ref, xd_ref = v
    ref = control.errors(20.0, q, qd, q_ref, qd_ref, x, R, xd, x_ref, R_ref, xd_ref)
    s = split
    fast = control.errors(20.0, s(q), s(qd), s(q_ref), s(qd_ref), s(x), s(R), s(xd),
                          s(x_ref), s(R_ref), s(xd_ref))
    for name in ref._fields:
        assert rel(merge(getattr(fast, name)), getattr(ref, name)) < RTOL, name


SHORT = 300  # control steps: the paper scenarios of test_simulation and notebook 01, shared


def _options_variant():
    """A scenario that exercises every static option of the step."""
    base = jb.paper_scenario("hybrid_external", n_steps=SHORT // 3, substeps=3,
                             law_form="continuous", arm=jb.puma560(friction=True))
    diagonal = lambda law: dataclasses.replace(law, product="diagonal")
    ctrl = dataclasses.replace(base.controller, margin_space="task", right_reference="measured",
                               task=diagonal(base.controller.task),
                               joint=diagonal(base.controller.joint))
    push = dataclasses.replace(base.push, point="elbow")
    return base.replace(controller=ctrl, push=push, n_steps=SHORT // 3)


def _leaf_batch(base, extra=()):
    """``base`` with every numeric leaf perturbed in turn, found by walking the tree (so a new
    field is covered without editing a test): element 0 is the base itself, element j the base
    with leaf ``numeric[j - 1]`` perturbed; then the scenarios ``extra`` (of the same
    structure). Returns (batch, paths of the numeric leaves)."""
    paths, leaves = zip(*jax.tree_util.tree_flatten_with_path(base)[0], strict=True)
    treedef = jax.tree_util.tree_structure(base)
    numeric = [i for i, x in enumerate(leaves) if jnp.issubdtype(jnp.result_type(x),
                                                                 jnp.floating)]
    others = [jax.tree_util.tree_leaves(sc) for sc in extra]
    B = len(numeric) + 1

    def batch(i, x):  # in numpy: no program to compile per leaf
        x = np.asarray(x)
        stacked = np.array(np.broadcast_to(x, (B,) + x.shape))
        if i in numeric:
            stacked[numeric.index(i) + 1] = x * (1 + 1e-3) + 1e-4
        return np.concatenate([stacked] + [np.asarray(o[i], x.dtype)[None] for o in others])

    batched = jax.tree_util.tree_unflatten(treedef, [batch(i, x) for i, x in enumerate(leaves)])
    return batched, [jax.tree_util.keystr(paths[i]) for i in numeric]


#: the two engines (``simulate.ENGINES`` also holds "auto", which picks one of them)
BOTH = ("fast", "reference")


def _both_engines(batched):
    """Logs and final states of the batch on both engines: one program per engine."""
    return {eng: jax.jit(jax.vmap(lambda s, eng=eng: simulate.rollout(
        s, return_state=True, engine=eng)))(batched) for eng in BOTH}


#: the paper scenarios other than the leaf base, appended to its leaf batch
OTHER_PAPER = [name for name in jb.PAPER_SCENARIOS if name != "hybrid_external"]


@pytest.fixture(scope="module")
def paper_leaves():
    """The leaf batch of hybrid_external (SHORT steps) with the other paper scenarios appended,
    on both engines: one batched program per engine serves the paper scenarios' comparison and
    the paper base's leaf test."""
    base = jb.paper_scenario("hybrid_external", n_steps=SHORT)
    batched, names = _leaf_batch(base, [jb.paper_scenario(n, n_steps=SHORT)
                                        for n in OTHER_PAPER])
    return _both_engines(batched), names


@pytest.fixture(scope="module")
def rollouts(paper_leaves):
    """Logs and final states of both engines for each paper scenario (taken from the paper
    leaf batch) and the all-options variant (one compilation per engine)."""
    runs, names = paper_leaves
    at = {"hybrid_external": 0, **{n: len(names) + 1 + k for k, n in enumerate(OTHER_PAPER)}}
    res = {name: {eng: jax.tree_util.tree_map(lambda x, j=j: x[j], runs[eng])
                  for eng in BOTH} for name, j in at.items()}
    sc = _options_variant()
    res["options"] = {eng: simulate.rollout(sc, return_state=True, engine=eng)
                      for eng in BOTH}
    return res


@pytest.mark.parametrize("name", list(jb.PAPER_SCENARIOS) + ["options"])
def test_fast_rollout_equals_reference(rollouts, name):
    (log_f, fin_f), (log_r, fin_r) = rollouts[name]["fast"], rollouts[name]["reference"]
    for field in log_r._fields:
        a, b = np.asarray(getattr(log_f, field)), np.asarray(getattr(log_r, field))
        assert a.shape == b.shape and a.dtype == b.dtype, field
        if a.dtype.kind == "f":
            assert rel(a, b) < 1e-10, field
        else:
            assert np.array_equal(a, b), field
    for a, b in zip(jax.tree_util.tree_leaves(fin_f), jax.tree_util.tree_leaves(fin_r),
                    strict=True):
        np.testing.assert_allclose(np.asarray(a, float), np.asarray(b, float), rtol=1e-10,
                                   atol=1e-12)


def test_no_adaptation_drop_is_the_same_event(rollouts):
    (_, fin_f), (_, fin_r) = rollouts["no_adaptation"]["fast"], rollouts["no_adaptation"][
        "reference"]
    assert int(fin_f.failure) == int(fin_r.failure) == 1
    assert float(fin_f.failure_time) == pytest.approx(float(fin_r.failure_time), abs=1e-12)


def test_vmapped_evaluate_equals_single_reference_runs():
    """jax.vmap of evaluate over conditions, on its default engine (under vmap: the fast
    one), equals one reference run per condition."""
    base = jb.paper_scenario("task_space", n_steps=100)
    amps = np.array([0.0, 10.0, 40.0])
    batched, axes = sweep.batched_scenario(base, {"vibration.amplitude": amps})
    short, short_axes = (dataclasses.replace(t, n_steps=2) for t in (batched, axes))
    # traced as the fast engine: its fusion cuts are there
    assert _conditionals(short, jax.vmap(simulate.evaluate, in_axes=(short_axes,))) > 0
    out = jax.vmap(simulate.evaluate, in_axes=(axes,))(batched)
    for i, a in enumerate(amps):
        ref = jb.evaluate(base.replace(vibration__amplitude=float(a)), engine="reference")
        for key in ref.keys():
            np.testing.assert_allclose(np.asarray(out[key][i], float), np.asarray(ref[key],
                                       float), rtol=1e-10, atol=1e-12, err_msg=key)


def test_fusion_cut_is_the_identity_and_survives_xla():
    """The cut must change no value and stay in the optimised HLO as a conditional (if a JAX
    release folds it, the fast engine loses its speed: this test says so)."""

    def run(x):
        def body(carry, _):
            tok, v = carry
            v = xla.cut((jnp.sin(v[0]) + v[1], v[0] * v[1]), tok)
            return (xla.advance(tok), v), v[0]

        return jax.lax.scan(body, (xla.token(), x), None, length=5)[1]

    x = (jnp.asarray(0.3), jnp.asarray(1.7))
    fn = jax.jit(run)
    assert "conditional" in fn.lower(x).compile().as_text()
    xla.enabled = False
    try:
        plain = jax.jit(run)(x)
    finally:
        xla.enabled = True
    np.testing.assert_array_equal(np.asarray(fn(x)), np.asarray(plain))


def test_vmapped_calls_are_detected_for_the_auto_engine():
    from jaxbiman.core.trees import is_vmapped

    seen = []
    probe = lambda x: seen.append(is_vmapped(x)) or x
    jax.vmap(probe)(jnp.ones(3))
    jax.jit(probe)(1.0)
    jax.jit(jax.vmap(probe))(jnp.ones(3))
    probe(jnp.ones(3))
    assert seen == [True, False, True, False]
    with pytest.raises(ValueError, match="engine must be one of"):
        jb.evaluate(jb.paper_scenario("task_space", n_steps=5), engine="gpu")


def test_arm_kernels_equal_pinocchio(states, fast_terms):
    """Where Pinocchio is installed (the bench extra): CRBA, gravity and RNEA's C qd."""
    pin = pytest.importorskip("pinocchio")
    from jaxbiman import bench

    arm = jb.puma560()
    model, info = bench.build_pinocchio_model(arm)
    data = model.createData()
    for q, qd, w in states:
        f = fast_terms(arm, jnp.asarray(q), jnp.asarray(qd), jnp.asarray(w))
        M = np.array(pin.crba(model, data, q))
        M = np.triu(M) + np.triu(M, 1).T
        if not info["crba_includes_armature"]:
            M = M + np.diag(model.armature)
        G = np.array(pin.computeGeneralizedGravity(model, data, q))
        h = np.array(pin.rnea(model, data, q, qd, np.zeros(6))) - G
        assert rel(f["mass"], M) < 1e-10
        assert rel(f["gravity"], G) < 1e-10
        assert rel(f["h_qd"], h) < 1e-10


LEAF_STEPS = 40  # the hardware base's horizon
#: leaves that cannot move a hybrid_external log of SHORT steps, each for a stated reason: the
#: smooth Coulomb sign's scale (the default arm has no friction), the joint position, speed and
#: effort limits (data for users, not in the dynamics), the redundancy gains (idle for a
#: 6-joint arm) and the failure limits (thresholds not reached; their margins do not bind, the
#: drop margin being the smallest). The ball radius moves the log's margin column
#: (Log.failure_margin, the drop margin) though the ball is not dropped.
IDLE_LEAVES = {".arm.coulomb_velocity", ".arm.qlim", ".arm.velocity_limit",
               ".arm.effort_limit", ".limits.max_joint_speed", ".limits.max_position_error",
               ".redundancy.gain", ".redundancy.damping"}


@pytest.fixture(scope="module")
def hardware_leaves():
    """The leaf batch of the hardware base (LEAF_STEPS), on both engines."""
    batched, names = _leaf_batch(hardware_base(LEAF_STEPS))
    return _both_engines(batched), names


#: the hardware base has no further idle leaf: its new leaves all move the log.
@pytest.mark.parametrize("leaves", ["paper_leaves", "hardware_leaves"])
def test_every_scenario_leaf_moves_both_engines_the_same_way(leaves, request):
    """Perturb every numeric leaf of a Scenario, one leaf per batch element: both engines must
    give the same log for each. A leaf that one engine ignored would move only the other's. The
    second base switches every hardware model on (jaxbiman.models.hardware and the random
    disturbances), so their leaves are covered too."""
    runs, names = request.getfixturevalue(leaves)
    run = {eng: runs[eng][0] for eng in BOTH}  # the logs
    idle = set()
    for j, name in enumerate(names, start=1):
        changed = False
        for field in run["reference"]._fields:
            f = np.asarray(getattr(run["fast"], field)[j], float)
            r = np.asarray(getattr(run["reference"], field)[j], float)
            r0 = np.asarray(getattr(run["reference"], field)[0], float)
            np.testing.assert_allclose(f, r, rtol=1e-9, atol=1e-12, err_msg=f"{name}: {field}")
            changed |= not np.allclose(r, r0, rtol=1e-12, atol=0, equal_nan=True)
        if not changed:
            idle.add(name)
    # the perturbations are effective: every other leaf moved the log
    assert idle == IDLE_LEAVES


def _conditionals(sc, run=None) -> int:
    """The fusion cuts (``cond`` equations) in ``run(sc)`` (default: the fast engine's
    evaluation), traced afresh: a new function each call, under ``disable_jit``, so that no
    trace cache answers for the flags read at trace."""
    run = run or (lambda s: jb.evaluate(s, engine="fast"))
    with jax.disable_jit():
        return str(jax.make_jaxpr(run)(sc)).count(" cond[")


def _in_a_fresh_process(code: str) -> dict:
    """Run ``code`` in a new Python process whose XLA_FLAGS are only the tests' compile options
    (so the backend options it sets are the ones JAX starts with, and it compiles as quickly as
    this process) and return what it printed as ``JSON{...}``."""
    import json
    import os
    import subprocess
    import sys

    from conftest import TEST_XLA_FLAGS

    env = {**os.environ, "XLA_FLAGS": TEST_XLA_FLAGS}
    res = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=900)
    line = next((x for x in res.stdout.splitlines() if x.startswith("JSON")), None)
    assert line, res.stderr[-2000:]
    return json.loads(line[4:])


def test_cpu_options_compile_a_rollout_as_one_kernel_with_the_same_values(monkeypatch):
    """engine.fast.xla.use_cpu_options: in a fresh process, set before JAX starts, a rollout
    compiles as one kernel (XLA:CPU's small call) on the reference engine and gives this
    process's values (without the backend options) to 1e-12; the fast engine traces its fusion
    cuts under the default options and none under multi-output fusion; a user's own backend
    options are kept. The subprocess compiles the reference program that test_simulation's
    substeps test compiles in this process (task_space, 300 steps)."""
    import os

    user = "--xla_backend_extra_options=xla_cpu_small_while_loop_byte_threshold=0"
    assert xla.with_cpu_options(user) == user
    assert xla.with_cpu_options("--xla_cpu_enable_fast_math=false", multi_output=True) == (
        "--xla_cpu_enable_fast_math=false " + xla.CPU_OPTIONS)
    assert xla.with_multi_output_fusion(xla.with_cpu_options("")) == (
        "--xla_backend_extra_options=" + xla.MULTI_OUTPUT_FUSION + "," + xla.ONE_KERNEL_LOOPS)
    # the fast engine's cuts: in the traced step under default options, gone under
    # multi-output fusion (read from XLA_FLAGS when the step is traced; nothing is compiled)
    short = jb.paper_scenario("hybrid_external", n_steps=2)
    assert not xla.multi_output_fusion()
    assert _conditionals(short) > 0
    monkeypatch.setenv("XLA_FLAGS", xla.with_cpu_options(os.environ.get("XLA_FLAGS", ""),
                                                          multi_output=True))
    assert xla.multi_output_fusion() and _conditionals(short) == 0
    monkeypatch.undo()
    assert not xla.multi_output_fusion()
    code = (
        "import json, jax\n"
        "from jaxbiman.engine.fast import xla\n"
        "assert xla.use_cpu_options() and not xla.use_cpu_options()\n"
        "assert not xla.multi_output_fusion()\n"
        "jax.config.update('jax_enable_x64', True)\n"
        "import numpy as np, jaxbiman as jb\n"
        "sc = jb.paper_scenario('task_space', n_steps=300)\n"
        "c = jax.jit(lambda s: jb.evaluate(s, engine='reference')).lower(sc).compile()\n"
        "s = c(sc)\n"
        "print('JSON' + json.dumps({'one_kernel': 'xla_cpu_small_call' in c.as_text(),\n"
        "    'error': np.asarray(s.rms_tracking_error).tolist(),\n"
        "    'effort': np.asarray(s.effort).tolist()}))\n")
    there = _in_a_fresh_process(code)
    assert there["one_kernel"]
    here = simulate.evaluate(jb.paper_scenario("task_space", n_steps=300))
    np.testing.assert_allclose(there["error"], np.asarray(here.rms_tracking_error), rtol=1e-12)
    np.testing.assert_allclose(there["effort"], np.asarray(here.effort), rtol=1e-12)


def test_multi_output_fusion_gives_the_fast_batch_the_same_values():
    """Under XLA:CPU's multi-output fusion (``use_cpu_options(True)``, what the command line
    turns on for sweeps on the fast engine), set in a fresh process before JAX starts, the fast
    engine's batch traces no fusion cut and gives this process's values (without multi-output
    fusion, the cuts in) to 1e-12: the vmapped evaluate of
    test_vmapped_evaluate_equals_single_reference_runs, whose program this process has compiled
    already."""
    code = (
        "import json, jax\n"
        "from jaxbiman.engine.fast import xla\n"
        "assert xla.use_cpu_options(True) and xla.multi_output_fusion()\n"
        "jax.config.update('jax_enable_x64', True)\n"
        "import numpy as np, jaxbiman as jb\n"
        "from jaxbiman import simulate, sweep\n"
        "base = jb.paper_scenario('task_space', n_steps=100)\n"
        "batched, axes = sweep.batched_scenario(base, {'vibration.amplitude':\n"
        "                                              np.array([0.0, 10.0, 40.0])})\n"
        "run = jax.vmap(simulate.evaluate, in_axes=(axes,))\n"
        "s = run(batched)\n"
        "print('JSON' + json.dumps({'cuts': str(jax.make_jaxpr(run)(batched)).count(' cond['),\n"
        "    'error': np.asarray(s.rms_tracking_error).tolist(),\n"
        "    'effort': np.asarray(s.effort).tolist()}))\n")
    there = _in_a_fresh_process(code)
    assert there["cuts"] == 0  # multi-output fusion duplicates nothing: no cut is needed
    base = jb.paper_scenario("task_space", n_steps=100)
    batched, axes = sweep.batched_scenario(base, {"vibration.amplitude":
                                                  np.array([0.0, 10.0, 40.0])})
    here = jax.vmap(simulate.evaluate, in_axes=(axes,))(batched)
    np.testing.assert_allclose(there["error"], np.asarray(here.rms_tracking_error), rtol=1e-12)
    np.testing.assert_allclose(there["effort"], np.asarray(here.effort), rtol=1e-12)
