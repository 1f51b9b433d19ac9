"""MuJoCo side by side: an MJCF model of a scenario's two arms, generated from their
:class:`~jaxbiman.arms.robot.Arm` parameters, its check against jaxbiman, and the timings a user
choosing a simulator would compare (``mujoco.rollout`` batched over threads, MuJoCo's C step
loop). MuJoCo is optional (``pip install .[mujoco]``).

MuJoCo's step is **physics only**: the two arms under gravity with open-loop joint torques, no
controller, no ball, no metrics. jaxbiman's rows beside it run the whole paper scenario
(adaptive controller, ball, disturbances, failure checks and streamed metrics)."""

from __future__ import annotations

import numpy as np

from ..arms import robot
from ..engine.scenarios import arm_pair
from .config import MUJOCO_MISSING

__all__ = ["import_mujoco", "mjcf", "build_mujoco_model", "check_mujoco_model"]

#: the right base sits at the left one + p* along this world axis (+ right_base_offset), as in
#: :class:`~jaxbiman.engine.scenarios.Scenario`'s field docs
HAND_AXIS = np.array([0.0, 1.0, 0.0])


def import_mujoco():
    try:
        import mujoco
    except ImportError:
        return None
    return mujoco


def _quat(R) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method)."""
    R = np.asarray(R, np.float64)
    t = np.trace(R)
    if t > 0:
        s = 2.0 * np.sqrt(1.0 + t)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = np.zeros(4)
        q[0] = (R[k, j] - R[j, k]) / s
        q[1 + i] = 0.25 * s
        q[1 + j] = (R[j, i] + R[i, j]) / s
        q[1 + k] = (R[k, i] + R[i, k]) / s
    q = np.asarray(q, np.float64)
    return q / np.linalg.norm(q)


def _rz(angle) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _f(x) -> str:
    return " ".join(repr(float(v)) for v in np.ravel(x))


def _inertial(arm, i: int):
    """Link i's ``(mass, com, principal moments, principal axes quaternion)`` in body i's
    frame: the link frame is the placement P_{i+1} in it."""
    Rl = np.asarray(arm.placement_rotation[i + 1], np.float64)
    tl = np.asarray(arm.placement_translation[i + 1], np.float64)
    Ib = Rl @ np.asarray(arm.inertia[i], np.float64) @ Rl.T
    moments, axes = np.linalg.eigh(0.5 * (Ib + Ib.T))
    if np.linalg.det(axes) < 0:
        axes[:, 0] = -axes[:, 0]
    com = Rl @ np.asarray(arm.com[i], np.float64) + tl
    return float(arm.mass[i]), com, moments, _quat(axes)


def _physical(mass, moments) -> bool:
    """Whether MuJoCo's compiler takes this body: a positive mass, positive moments, and
    A + B >= C (the moments of a real mass distribution)."""
    a, b, c = np.sort(moments)
    return mass > 1e-12 and a > 1e-12 and a + b >= c


def _chain_xml(arm, prefix: str, base, indent: str = "    ") -> list:
    """Nested bodies of one arm: body i's frame is joint i's frame turned by its offset (the
    hinge turns it about z), link i's inertia sits at the placement P_i in it."""
    P_R = np.asarray(arm.placement_rotation, np.float64)
    P_t = np.asarray(arm.placement_translation, np.float64)
    offset = np.asarray(arm.offset, np.float64)
    armature = np.asarray(arm.armature, np.float64)
    lines = [f'{indent}<body name="{prefix}base" pos="{_f(base)}">']
    for i in range(arm.n):
        R = P_R[i] @ _rz(offset[i])  # from the previous body (or the base) to body i
        pad = indent * (i + 2)
        lines.append(f'{pad}<body name="{prefix}link{i + 1}" pos="{_f(P_t[i])}" '
                     f'quat="{_f(_quat(R))}">')
        lines.append(f'{pad}{indent}<joint name="{prefix}q{i + 1}" type="hinge" axis="0 0 1" '
                     f'armature="{float(armature[i])!r}" damping="0" frictionloss="0"/>')
        mass, com, moments, quat = _inertial(arm, i)
        if _physical(mass, moments):
            lines.append(f'{pad}{indent}<inertial pos="{_f(com)}" quat="{_f(quat)}" '
                         f'mass="{mass!r}" diaginertia="{_f(moments)}"/>')
        else:  # the compiler refuses it; build_mujoco_model writes the arm's values after
            lines.append(f'{pad}{indent}<!-- {prefix}link{i + 1}: mass {mass!r} kg, principal '
                         f'moments {_f(moments)} kg m^2 are not those of a real body (MuJoCo '
                         f'refuses them); placeholder, set in the compiled model -->')
            lines.append(f'{pad}{indent}<inertial pos="{_f(com)}" quat="{_f(quat)}" '
                         f'mass="1" diaginertia="1 1 1"/>')
    for i in reversed(range(arm.n + 1)):
        lines.append(indent * (i + 1) + "</body>")
    return lines


def mjcf(sc) -> str:
    """MJCF text of the scenario's two arms (``arm``, ``right_arm``, base yaws and positions as
    both engines place them), with a torque motor on every joint, the physics time step
    ``control_dt / substeps``, MuJoCo's semi-implicit Euler integrator (as jaxbiman's), no
    contacts, no joint damping or friction (jaxbiman's friction must be off to compare)."""
    pair = arm_pair(sc)
    left = np.asarray(sc.left_base, np.float64)
    right = left + float(sc.hand_distance) * HAND_AXIS + np.asarray(sc.right_base_offset,
                                                                   np.float64)
    arms = [robot_arm(pair, k) for k in range(2)]
    dt = float(sc.control_dt) / int(sc.substeps)
    lines = ['<mujoco model="jaxbiman_two_arms">',
             '  <compiler angle="radian" autolimits="true" balanceinertia="false"/>',
             f'  <option timestep="{dt!r}" gravity="{_f(arms[0].gravity)}" '
             'integrator="Euler">',
             '    <flag contact="disable" constraint="disable" energy="disable"/>',
             '  </option>',
             '  <worldbody>']
    for k, (prefix, base) in enumerate((("left_", left), ("right_", right))):
        lines += _chain_xml(arms[k], prefix, base)
    lines += ['  </worldbody>', '  <actuator>']
    for prefix, arm in zip(("left_", "right_"), arms, strict=True):
        lines += [f'    <motor name="{prefix}tau{i + 1}" joint="{prefix}q{i + 1}" gear="1"/>'
                  for i in range(arm.n)]
    lines += ['  </actuator>', '</mujoco>']
    return "\n".join(lines) + "\n"


def robot_arm(pair, k: int):
    """Arm ``k`` (0 left, 1 right) of a stacked pair from
    :func:`~jaxbiman.engine.scenarios.arm_pair`."""
    import jax

    return jax.tree_util.tree_map(lambda x: x[k], pair)


def build_mujoco_model(sc):
    """``(model, data)`` of :func:`mjcf` for the scenario, every link's mass, centre of mass
    and inertia then set in the compiled model from the arm: MuJoCo's compiler refuses
    inertia data that no real body has (the PUMA 560's link 1, massless with two zero
    moments, and Armstrong's link 3, whose moments break A + B >= C), the simulation takes
    them. Raises ImportError (naming the extra) without MuJoCo."""
    mujoco = import_mujoco()
    if mujoco is None:
        raise ImportError(MUJOCO_MISSING)
    model = mujoco.MjModel.from_xml_string(mjcf(sc))
    pair = arm_pair(sc)
    for k, prefix in enumerate(("left_", "right_")):  # every link's inertial, exactly
        arm = robot_arm(pair, k)
        for i in range(arm.n):
            body = model.body(f"{prefix}link{i + 1}").id
            mass, com, moments, quat = _inertial(arm, i)
            model.body_mass[body], model.body_ipos[body] = mass, com
            model.body_inertia[body], model.body_iquat[body] = moments, quat
    data = mujoco.MjData(model)
    mujoco.mj_setConst(model, data)
    return model, data


def check_mujoco_model(sc, samples: int = 8, seed: int = 0) -> dict:
    """Largest relative differences between MuJoCo and jaxbiman at random states (float64),
    each arm: ``mass`` (M(q), armature included; the two arms' cross blocks must be 0),
    ``bias`` (C(q, qd) qd + G(q), MuJoCo's ``qfrc_bias``), ``gravity`` (G alone, at qd = 0)
    and ``hand`` (the end-effector position in the world: MuJoCo's last body frame moved by
    P_n, against the base plus jaxbiman's forward kinematics)."""
    import jax

    mujoco = import_mujoco()
    model, data = build_mujoco_model(sc)
    pair = arm_pair(sc)
    arms = [robot_arm(pair, k) for k in range(2)]
    n = [a.n for a in arms]
    rng = np.random.default_rng(seed)
    fns = [{"M": jax.jit(lambda q, a=a: robot.mass_matrix(a, q)),
            "G": jax.jit(lambda q, a=a: robot.gravity_torque(a, q)),
            "h": jax.jit(lambda q, qd, a=a: robot.arm_terms(a, q).velocity_product(qd)),
            "T": jax.jit(lambda q, a=a: robot.fkine(a, q))} for a in arms]
    err = dict.fromkeys(("mass", "bias", "gravity", "hand"), 0.0)
    left = np.asarray(sc.left_base, np.float64)
    bases = [left, left + float(sc.hand_distance) * HAND_AXIS
             + np.asarray(sc.right_base_offset, np.float64)]
    rel = lambda a, b: float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))  # noqa: E731
    M = np.zeros((model.nv, model.nv))
    for _ in range(samples):
        q = rng.uniform(-np.pi, np.pi, model.nq)
        qd = rng.uniform(-2.0, 2.0, model.nv)
        for vel in (np.zeros_like(qd), qd):
            data.qpos[:], data.qvel[:] = q, vel
            mujoco.mj_forward(model, data)
            mujoco.mj_fullM(model, data, M)
            lo = 0
            for k in range(2):
                sl = slice(lo, lo + n[k])
                lo += n[k]
                G = np.asarray(fns[k]["G"](q[sl]))
                if not vel.any():
                    err["gravity"] = max(err["gravity"], rel(data.qfrc_bias[sl], G))
                    Mj = np.asarray(fns[k]["M"](q[sl]))
                    err["mass"] = max(err["mass"], rel(M[sl, sl], Mj))
                    off = np.delete(M[sl], np.arange(sl.start, sl.stop), axis=1)
                    err["mass"] = max(err["mass"], float(np.max(np.abs(off), initial=0.0)))
                    body = model.body(f"{('left_', 'right_')[k]}link{n[k]}").id
                    tip = data.xpos[body] + data.xmat[body].reshape(3, 3) @ np.asarray(
                        arms[k].placement_translation[-1], np.float64)
                    T = np.asarray(fns[k]["T"](q[sl]))
                    err["hand"] = max(err["hand"], float(np.max(np.abs(tip - bases[k]
                                                                       - T[:3, 3]))))
                else:
                    h = np.asarray(fns[k]["h"](q[sl], vel[sl])) + G
                    err["bias"] = max(err["bias"], rel(data.qfrc_bias[sl], h))
    return err


def mujoco_rows(sc, batch: int, steps: int, threads=(1, 2), repeats: int = 3,
                seed: int = 0) -> dict:
    """MuJoCo's timings on the scenario's two arms (physics only, zero joint torques, from
    random postures): ``mujoco.rollout`` of ``batch`` rollouts x ``steps`` physics steps with
    each thread count (a persistent pool, the output preallocated: its best case), the C step
    loop ``mj_step(model, data, nstep=steps)`` and a Python loop of ``mj_step`` with a numpy
    PD law each step (what a user writes first). Rates in two-arm physics steps per second;
    each the median of ``repeats`` after a warm-up."""
    import statistics
    import time

    mujoco = import_mujoco()
    from mujoco import rollout

    model, data = build_mujoco_model(sc)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    rng = np.random.default_rng(seed)
    states = np.empty((batch, mujoco.mj_stateSize(model, spec)))
    postures = rng.uniform(-np.pi, np.pi, (batch, model.nq))
    for b in range(batch):
        data.qpos[:], data.qvel[:] = postures[b], 0.0
        mujoco.mj_getState(model, data, states[b], spec)
    control = np.zeros((batch, steps, model.nu))
    out = np.empty((batch, steps, states.shape[1]))

    def median(fn):
        fn()
        times = []
        for _ in range(max(repeats, 1)):
            t0 = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t0)
        return statistics.median(times)

    rows = []
    for n in threads:
        datas = [mujoco.MjData(model) for _ in range(n)]
        s = median(lambda d=datas: rollout.rollout(model, d, states, control, nstep=steps,
                                                   state=out, persistent_pool=True))
        rows.append({"path": "mujoco.rollout", "threads": n, "batch": batch, "steps": steps,
                     "median_s": s, "steps_per_s": batch * steps / s})
    one = mujoco.MjData(model)

    def c_loop():
        mujoco.mj_setState(model, one, states[0], spec)
        mujoco.mj_step(model, one, nstep=steps)

    s = median(c_loop)
    rows.append({"path": "mj_step(nstep) C loop", "threads": 1, "batch": 1, "steps": steps,
                 "median_s": s, "steps_per_s": steps / s})
    q0 = postures[0]
    kp, kd = 100.0, 20.0  # N m/rad, N m s/rad: hold the start posture

    def python_loop():
        mujoco.mj_setState(model, one, states[0], spec)
        for _ in range(steps):
            one.ctrl[:] = kp * (q0 - one.qpos) - kd * one.qvel
            mujoco.mj_step(model, one)

    s = median(python_loop)
    rows.append({"path": "Python loop of mj_step + numpy PD", "threads": 1, "batch": 1,
                 "steps": steps, "median_s": s, "steps_per_s": steps / s})
    return {"version": mujoco.__version__, "nq": int(model.nq), "timestep": float(
        model.opt.timestep), "rows": rows}
