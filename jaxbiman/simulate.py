"""The engine: state, one control step for both arms and the ball, and the ``lax.scan`` rollout.

Timing: the controller runs every ``control_dt`` and its torque is held (zero-order hold) over
``substeps`` physics steps of semi-implicit Euler. Each physics step costs one fused kinematics
pass (:func:`jaxbiman.robot.arm_terms`) per arm, shared with the controller on the first
substep; the state carries only what cannot be derived (q, qd, ball, adapted terms).

The reference step is staged with the fast kernels' stage names (:func:`measure`,
:func:`references`, :func:`sensing`, :func:`task_errors`, :func:`true_errors`,
:func:`controls`, :func:`actuate`, :func:`physics`, :func:`check_failure`, :func:`log_row`);
each stage calls the models' own code (``control``, ``adaptation`` via the scenario's laws,
``dynamics``, ``failure``, ``hardware``, ``metrics``), which the fast engine runs too, on
:class:`~jaxbiman.algebra.Vec`.

With ``Scenario.sensors`` the controller works on the measured (q, qd) (:mod:`jaxbiman.hardware`)
and the physics computes its own kinematics at the true state; with ``Scenario.actuators`` the
physics gets the delayed, lagged and limited torque (``Log.tau_applied``). Without them (the
default) both are the paper's ideal loop, unchanged.

Failure is data, not an exception: the ball is *dropped* when the hands are 2r apart; a run is
*unstable* when its state turns non-finite or leaves ``scenario.limits``. Both are detected inside
the scan with their time; afterwards the state is frozen (after an instability at the last state
within the limits, not the blown-up one), so the scan keeps its length and gradients stay
finite.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from . import control, dynamics, failure, hardware, metrics, robot, trajectory
from .algebra import diagonal
from .failure import FAILURE_NAMES
from .kernels import step as _kernel
from .linalg import mv as _mv
from .linalg import spd_solve
from .payload import BallState
from .scenarios import Scenario, arm_pair, validate
from .trees import is_concrete, is_vmapped

__all__ = ["SimState", "Log", "FAILURE_NAMES", "ENGINES", "initial_state", "reference_step",
           "rollout", "evaluate"]

_AXIS = (0.0, 1.0, 0.0)  # grasp axis, world +y (eq. (13))

#: ``'fast'``: the scalar-tuple kernels of :mod:`jaxbiman.kernels`, built to vectorise under
#: ``vmap`` (much faster than the reference in wide batches, but slower on one unbatched
#: rollout, where it compiles to thousands of tiny kernels; docs/PERFORMANCE.md);
#: ``'reference'``: the readable array step :func:`reference_step` they equal; ``'auto'``
#: (default): ``'fast'`` when the scenario arrives batched by ``jax.vmap``, else ``'reference'``.
ENGINES = ("auto", "fast", "reference")


class SimState(NamedTuple):
    """State of both arms (leading axis 2: left, right), the ball and the adapted terms."""

    q: jax.Array  # (2, n) rad
    qd: jax.Array  # (2, n) rad/s
    ball: BallState
    control: control.ControllerState  # leaves with leading axis 2
    reference: jax.Array  # (2, n) joint reference q* predicted for this step, rad
    hardware: hardware.HardwareState  # sensor and actuator memory (leading axis 2), or None
    alive: jax.Array  # () bool
    failure: jax.Array  # () int32, see FAILURE_NAMES
    failure_time: jax.Array  # () s, nan while alive


class Log(NamedTuple):
    """Time series of a rollout, one row per control step (leading axis N; arms axis 2).

    Task-space quantities are in the world frame. After a failure, rows repeat the frozen state
    and ``alive`` is False.
    """

    t: jax.Array  # (N,) s
    dt: jax.Array  # (N,) control period, s
    q: jax.Array  # (N, 2, n) rad
    q_ref: jax.Array  # (N, 2, n) rad
    qd: jax.Array  # (N, 2, n) rad/s
    qd_ref: jax.Array  # (N, 2, n) rad/s
    x: jax.Array  # (N, 2, 3) hand position, m
    x_ref: jax.Array  # (N, 2, 3) m
    xd: jax.Array  # (N, 2, 6) hand twist [m/s; rad/s]
    xd_ref: jax.Array  # (N, 2, 6)
    e_x: jax.Array  # (N, 2, 6) task error [m; rad], as the controller measured it
    e_true: jax.Array  # (N, 2, 6) task error of the true hands (= e_x without sensors)
    eps_x: jax.Array  # (N, 2, 6) task sliding error
    eps: jax.Array  # (N, 2, n) joint sliding error, rad/s
    force: jax.Array  # (N, 2, 6) adapted feedforward F_x, N / N m
    stiffness_diag: jax.Array  # (N, 2, 6) diag K_x
    damping_diag: jax.Array  # (N, 2, 6) diag D_x
    joint_force: jax.Array  # (N, 2, n) adapted joint feedforward tau_sh, N m
    joint_stiffness_diag: jax.Array  # (N, 2, n) diag K_sh
    joint_damping_diag: jax.Array  # (N, 2, n) diag D_sh
    tau: jax.Array  # (N, 2, n) control torque tau_u (commanded), N m
    tau_applied: jax.Array  # (N, 2, n) torque the actuators applied (= tau without them), N m
    q_sensed: jax.Array  # (N, 2, n) q as the controller measured it (= q without sensors), rad
    qd_sensed: jax.Array  # (N, 2, n) qd as the controller measured it, rad/s
    tau_basic: jax.Array  # (N, 2, n) eq. (14)
    tau_task: jax.Array  # (N, 2, n) eq. (22)
    tau_joint: jax.Array  # (N, 2, n) eq. (15)/(33)
    hand_force: jax.Array  # (N, 2, 3) force of the ball (springs + vibration) on each hand, N
    hand_distance: jax.Array  # (N,) m
    ball_position: jax.Array  # (N, 3) m
    alive: jax.Array  # (N,) bool, state at t was live
    failure: jax.Array  # (N,) int32, failure code after the step
    margin: jax.Array  # (N,) the step's failure margin (failure.detect), <= 0 where it fails


class _Setup(NamedTuple):
    arms: robot.Arm  # both arms' models, leading axis 2 (scenarios.arm_pair)
    bases: jax.Array  # (2, 3)
    p0: jax.Array  # (2, 3) hand start positions, base frames
    x0: jax.Array  # (2, 3) hand start positions, world
    R0: jax.Array  # (2, 3, 3) hand start orientations
    axis: jax.Array  # (3,)


def _setup(sc: Scenario) -> _Setup:
    dtype = jnp.result_type(sc.q0)
    axis = jnp.asarray(_AXIS, dtype)
    bases = jnp.stack([sc.left_base, sc.left_base + sc.hand_distance * axis
                       + sc.right_base_offset]).astype(dtype)
    arms = arm_pair(sc)
    poses = jax.vmap(robot.fkine)(arms, sc.q0)
    p0 = poses[:, :3, 3]
    return _Setup(arms, bases, p0, bases + p0, poses[:, :3, :3], axis)


def initial_state(sc: Scenario) -> SimState:
    """Arms at rest at q0, the ball at rest midway between the hands, adapted terms zero."""
    dtype = jnp.result_type(sc.q0)
    su = _setup(sc)
    n = sc.arm.n
    ctrl0 = control.init(sc.controller, n, dtype)
    ctrl0 = jax.tree_util.tree_map(lambda x: jnp.stack([x, x]), ctrl0)
    ball = BallState(0.5 * (su.x0[0] + su.x0[1]), jnp.zeros(3, dtype))
    return SimState(
        q=jnp.asarray(sc.q0, dtype),
        qd=jnp.zeros_like(sc.q0, dtype),
        ball=ball,
        control=ctrl0,
        reference=jnp.asarray(sc.q0, dtype),
        hardware=jax.vmap(lambda q: hardware.init(sc.sensors, sc.actuators, q))(
            jnp.asarray(sc.q0, dtype)),
        alive=jnp.array(True),
        failure=jnp.array(0, jnp.int32),
        failure_time=jnp.array(jnp.nan, dtype),
    )


def _terms(su: _Setup, q):
    return jax.vmap(robot.arm_terms)(su.arms, q)


# ----------------------------------------------------------------- the reference step, staged
# Stage names as in the fast kernels (jaxbiman.kernels.step); the maths of every model comes
# from its module (control, adaptation, payload, disturbance, dynamics, failure, metrics),
# which the fast engine runs too. Arms are the leading axis 2 here (jax.vmap over them).


def measure(sc: Scenario, state: SimState, k):
    """Stage 0: what the controllers measure, ``(q_m, qd_m, sensor memory)`` (2, n) each
    (``hardware.sense``); the true state when the scenario has no sensors."""
    if sc.sensors is None:
        return state.q, state.qd, None
    z = hardware.noise(sc.sensors, k, (2, 2, sc.arm.n), state.q.dtype)
    memory, q_m, qd_m = jax.vmap(hardware.sense, in_axes=(None, 0, 0, 0, 0, 0, None, None))(
        sc.sensors, state.hardware.sensors, state.q, state.qd, z[:, 0], z[:, 1],
        sc.control_dt, k == 0)
    return q_m, qd_m, memory


def actuate(sc: Scenario, state: SimState, tau, k):
    """Stage 3b: the torques (2, n) the actuators apply this period and their memory
    (``hardware.actuate``); ``tau`` itself when the scenario has no actuators."""
    if sc.actuators is None:
        return tau, None
    memory, applied = jax.vmap(hardware.actuate, in_axes=(None, 0, 0, None, None))(
        sc.actuators, state.hardware.actuators, tau, sc.control_dt, k == 0)
    return applied, memory


class Reference(NamedTuple):
    """Stage 1: task and joint references of both arms at t (leading axis 2)."""

    x: jax.Array  # (2, 3) m
    xd: jax.Array  # (2, 6)
    R: jax.Array  # (2, 3, 3)
    joint: trajectory.JointReference  # (2, n) each
    q_next: jax.Array  # (2, n) q* predicted for the next step


def references(sc: Scenario, su: _Setup, q_pred, t) -> Reference:
    """The hands' planned task references, eqs. (9)-(10), and each arm's joint reference
    step, eqs. (11)-(12)."""
    eye = jnp.eye(3, dtype=q_pred.dtype)
    q_next, joint = jax.vmap(
        trajectory.joint_reference_step, in_axes=(0, None, 0, None, None, 0, None, None, 0)
    )(su.arms, eye, (su.p0, su.R0), sc.trajectory, sc.control_dt, q_pred, t, sc.redundancy,
      jnp.asarray(sc.q0, q_pred.dtype))
    x, v, _ = jax.vmap(trajectory.task_reference, in_axes=(None, 0, None))(sc.trajectory,
                                                                            su.x0, t)
    return Reference(x, jnp.concatenate([v, jnp.zeros_like(v)], axis=-1), su.R0, joint, q_next)


class Sensed(NamedTuple):
    """Stage 2: kinematics and dynamics of both arms at the measured state."""

    terms: robot.ArmTerms  # leading axis 2
    x: jax.Array  # (2, 3) hand positions, world, m
    R: jax.Array  # (2, 3, 3)
    xd: jax.Array  # (2, 6) hand twists


def sensing(sc: Scenario, su: _Setup, q, qd) -> Sensed:
    """Forward kinematics, Jacobian, M and G of both arms at (q, qd)."""
    terms = _terms(su, q)
    return Sensed(terms, su.bases + terms.origins[:, -1], terms.rotations[:, -1],
                  _mv(terms.jacobian, qd))


def task_errors(sc: Scenario, su: _Setup, q, qd, ref: Reference, sensed: Sensed):
    """The hands' references of eq. (13) (planned or leader-follower) and the errors of both
    arms, eqs. (16), (19), at the measured (q, qd) (2, n); returns (errors, x_ref, xd_ref,
    R_ref)."""
    x_ref, xd_ref, R_ref = control.hand_references(
        sc.controller, ref.x, ref.xd, ref.R, sensed.x, sensed.xd, sensed.R, su.x0,
        su.R0[0].T @ su.R0[1], jnp.matmul)
    x_ref, xd_ref, R_ref = jnp.stack(x_ref), jnp.stack(xd_ref), jnp.stack(R_ref)
    err = jax.vmap(control.errors, in_axes=(None,) + (0,) * 10)(
        sc.controller.kappa, q, qd, ref.joint.q, ref.joint.qd, sensed.x, sensed.R,
        sensed.xd, x_ref, R_ref, xd_ref)
    return err, x_ref, xd_ref, R_ref


def true_errors(sc: Scenario, su: _Setup, state: SimState, sensed: Sensed, err, x_ref, R_ref):
    """The true hands' task errors (2, 6) and distance (``control.pose_error``): with sensors
    the controller's are of the measured hands, so the true ones take one forward kinematics
    pass at the true q; without, they are the controller's."""
    if sc.sensors is None:
        return err.e_x, jnp.linalg.norm(sensed.x[1] - sensed.x[0])
    poses = jax.vmap(robot.fkine)(su.arms, state.q)
    x = su.bases + poses[:, :3, 3]
    return (jax.vmap(control.pose_error)(x, poses[:, :3, :3], x_ref, R_ref),
            jnp.linalg.norm(x[1] - x[0]))


def controls(sc: Scenario, state: SimState, qd, sensed: Sensed, err, ref: Reference):
    """Both laws and the torques of both arms (``control.step``) at the measured qd (2, n),
    with C qd* by polarisation; also returns C qd for the physics."""
    joint = ref.joint
    # h(w) = C(q, qd) w at w = qd + qd*, qd, qd*: C qd* by polarisation, C qd for the physics
    speeds = jnp.stack([qd + joint.qd, qd, joint.qd], axis=1)  # (2, 3, n)
    vp = jax.vmap(lambda tm, w: jax.vmap(tm.velocity_product)(w))(sensed.terms, speeds)
    coriolis_ref = 0.5 * (vp[:, 0] - vp[:, 1] - vp[:, 2])
    t = sensed.terms
    ctrl_new, torques = jax.vmap(control.step, in_axes=(None, 0, 0, 0, 0, 0, 0, 0, 0, None))(
        sc.controller, state.control, err, t.mass, coriolis_ref, t.gravity, t.jacobian,
        joint.qd, joint.qdd, sc.control_dt)
    return ctrl_new, torques, vp[:, 1]


def _physics_step(sc: Scenario, su: _Setup, q, qd, ball, tau_u, t, h, terms=None, coriolis=None):
    """One semi-implicit Euler step of both arms and the ball under held torques tau_u
    (``dynamics``); ``terms`` and ``coriolis`` (2, n) = C qd when the caller has them."""
    if terms is None:
        terms = _terms(su, q)
    J = terms.jacobian  # (2, 6, n), world = base orientation
    f_hand, ball_acc = dynamics.hand_wrenches(sc.ball, sc.vibration, ball,
                                              su.bases + terms.origins[:, -1],
                                              _mv(J[:, :3, :], qd), su.axis, t)
    if coriolis is None:
        coriolis = jax.vmap(robot.ArmTerms.velocity_product)(terms, qd)
    friction = jax.vmap(robot.friction_torque)(su.arms, qd)

    def accel(tm, f, tau, cq, fr):
        jac = lambda link: tm.jacobian if link is None else tm.point_jacobian(link)
        return dynamics.joint_acceleration(sc.push, t, jac, tm.jacobian, f, tau, cq,
                                           tm.gravity, fr, lambda b: spd_solve(tm.mass, b))

    f_hand = jnp.stack(f_hand)
    qdd = jax.vmap(accel)(terms, f_hand, tau_u, coriolis, friction)
    q_new, qd_new = dynamics.euler(q, qd, qdd, h)
    return q_new, qd_new, dynamics.ball_euler(ball, ball_acc, h), f_hand


def physics(sc: Scenario, su: _Setup, state: SimState, tau_u, t, sensed: Sensed | None,
            coriolis):
    """``substeps`` physics steps under the held torques (the first reuses the controller's
    kinematics unless ``sensed`` is None: the controller saw another state); returns (q, qd,
    ball) after the period and the first substep's hand forces."""
    h = sc.control_dt / sc.substeps

    def sub(carry, j, terms=None, coriolis=None):
        *new, f_hand = _physics_step(sc, su, *carry, tau_u, t + j * h, h, terms, coriolis)
        return tuple(new), f_hand

    if sensed is None:
        carry, f_hand = sub((state.q, state.qd, state.ball), 0)
    else:
        carry, f_hand = sub((state.q, state.qd, state.ball), 0, sensed.terms, coriolis)
    if sc.substeps > 1:
        steps = jnp.arange(1, sc.substeps, dtype=state.q.dtype)
        carry, _ = jax.lax.scan(sub, carry, steps)
    return (*carry, f_hand)


def check_failure(sc: Scenario, su: _Setup, state: SimState, candidate, e_x, t):
    """Drop and instability checks after the period (``failure.detect``), then freezing: after
    an instability the last state within the limits is kept. ``candidate`` is (q, qd, ball,
    control, hardware) after the period; the new state's reference is set by the caller.
    Returns ``(new_state, margin)``, the margin of the step's checks."""
    q_new, qd_new, ball_new = candidate[:3]
    hands = su.bases + jax.vmap(robot.fkine)(su.arms, q_new)[:, :3, 3]
    v = failure.detect(sc.limits, sc.ball.radius, state.alive, (q_new, qd_new, ball_new),
                       qd_new, hands, e_x)
    old = (state.q, state.qd, state.ball, state.control, state.hardware)
    q, qd, ball, ctrl, hw = jax.tree_util.tree_map(lambda a, b: jnp.where(v.accept, a, b),
                                                   candidate, old)
    return SimState(q, qd, ball, ctrl, reference=state.reference, hardware=hw, alive=v.alive,
                    failure=jnp.where(v.failed_now, v.code, state.failure),
                    failure_time=jnp.where(v.failed_now, t + sc.control_dt,
                                           state.failure_time)), v.margin


def log_row(sc, state: SimState, new: SimState, ref: Reference, sensed: Sensed, err, x_ref,
            xd_ref, ctrl_new, torques, f_hand, t, margin, applied, q_m, qd_m, truth) -> Log:
    """The :class:`Log` row of the step (the state at t, what the controller did)."""
    task = jax.vmap(sc.controller.task.terms, axis_size=2)(ctrl_new.task)
    joint = jax.vmap(sc.controller.joint.terms, axis_size=2)(ctrl_new.joint)
    return Log(
        t=t, dt=jnp.asarray(sc.control_dt, state.q.dtype), q=state.q, q_ref=ref.joint.q,
        qd=state.qd, qd_ref=ref.joint.qd, x=sensed.x, x_ref=x_ref, xd=sensed.xd, xd_ref=xd_ref,
        e_x=err.e_x, e_true=truth[0], eps_x=err.eps_x, eps=err.eps, force=task.force,
        stiffness_diag=diagonal(task.stiffness), damping_diag=diagonal(task.damping),
        joint_force=joint.force, joint_stiffness_diag=diagonal(joint.stiffness),
        joint_damping_diag=diagonal(joint.damping), tau=torques.total,
        tau_applied=applied, q_sensed=q_m, qd_sensed=qd_m, tau_basic=torques.basic,
        tau_task=torques.task, tau_joint=torques.joint,
        hand_force=f_hand, hand_distance=truth[1],
        ball_position=state.ball.position, alive=state.alive, failure=new.failure,
        margin=margin)


def reference_step(sc: Scenario, su: _Setup, state: SimState, k):
    """Control period k: references, sensing, controls, physics, failure, log row.

    The readable array formulation, kept as the reference that the fast kernels
    (:func:`jaxbiman.kernels.step.control_step`) equal; ``su`` is the rollout's setup.
    Returns ``(new_state, row)`` with ``row`` a :class:`Log` row."""
    t = k * sc.control_dt
    q_m, qd_m, sensor_memory = measure(sc, state, k)
    ref = references(sc, su, state.reference, t)
    sensed = sensing(sc, su, q_m, qd_m)
    err, x_ref, xd_ref, R_ref = task_errors(sc, su, q_m, qd_m, ref, sensed)
    truth = true_errors(sc, su, state, sensed, err, x_ref, R_ref)
    ctrl_new, torques, coriolis = controls(sc, state, qd_m, sensed, err, ref)
    applied, actuator_memory = actuate(sc, state, torques.total, k)
    q_new, qd_new, ball_new, f_hand = physics(sc, su, state, applied, t,
                                              sensed if sc.sensors is None else None, coriolis)
    memory = hardware.HardwareState(sensor_memory, actuator_memory)
    new, margin = check_failure(sc, su, state, (q_new, qd_new, ball_new, ctrl_new, memory),
                                truth[0], t)
    new = new._replace(reference=ref.q_next)
    return new, log_row(sc, state, new, ref, sensed, err, x_ref, xd_ref, ctrl_new, torques,
                        f_hand, t, margin, applied, q_m, qd_m, truth)


def _scan_inputs(sc: Scenario):
    return jnp.arange(sc.n_steps, dtype=jnp.result_type(sc.q0))


def _choose_engine(engine: str, scenario) -> str:
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
    if engine != "auto":
        return engine
    return "fast" if is_vmapped(scenario) else "reference"


def _fast_scan(sc: Scenario, body, carry0, state0: SimState):
    """Scan body and initial carry of the fast kernel's control step from ``state0``;
    ``body(row, acc) -> (acc, out)`` folds each row."""
    su = _setup(sc)
    prep = _kernel.prepare(sc, su.arms, su.bases, su.p0, su.x0, su.R0, su.axis)

    def step(carry, k):
        state, acc = carry
        state, row = _kernel.control_step(prep, state, k, Log)
        acc, out = body(row, acc)
        return (state, acc), out

    return step, (_kernel.to_state(state0), carry0)


def _rollout(sc: Scenario, engine: str = "fast"):
    if engine == "reference":
        su = _setup(sc)
        return jax.lax.scan(lambda s, k: reference_step(sc, su, s, k), initial_state(sc),
                            _scan_inputs(sc))
    state0 = initial_state(sc)
    step, carry0 = _fast_scan(sc, lambda row, acc: (acc, _kernel.merge_tree(row)), (),
                              state0)
    (state, _), log = jax.lax.scan(step, carry0, _scan_inputs(sc))
    return _kernel.from_state(state, state0), log


def _evaluate(sc: Scenario, checkpoint: bool = False, engine: str = "fast"):
    """Summary of a rollout; ``checkpoint`` rematerialises each step in the backward pass
    (``jax.checkpoint`` on the scan body), trading recomputation for gradient memory."""
    acc0 = metrics.init(sc.arm.n, jnp.result_type(sc.q0))
    if engine == "reference":
        su = _setup(sc)

        def body(carry, k):
            state, acc = carry
            state, row = reference_step(sc, su, state, k)
            return (state, metrics.update(acc, row)), None

        carry0 = (initial_state(sc), acc0)
    else:
        body, carry0 = _fast_scan(
            sc, lambda row, acc: (metrics.update(acc, row), None),
            _kernel.split_tree(acc0), initial_state(sc))
    if checkpoint or engine != "reference":
        # the fast kernels always rematerialise: their reverse mode then compiles and runs
        # faster (docs/PERFORMANCE.md), and the forward pass is unchanged
        body = jax.checkpoint(body)
    (_, acc), _ = jax.lax.scan(body, carry0, _scan_inputs(sc))
    if engine != "reference":
        acc = _kernel.merge_tree(acc)
    return metrics.finalize(acc)


_rollout_jit = jax.jit(_rollout, static_argnames=("engine",))
_evaluate_jit = jax.jit(_evaluate, static_argnames=("checkpoint", "engine"))


def rollout(scenario: Scenario, *, return_state: bool = False, engine: str = "auto"):
    """Simulate a scenario; returns the :class:`Log` (and the final :class:`SimState`).

    Validates the scenario first when its values are concrete (a ``ValueError`` names the
    field); compiled once per static structure. ``jax.vmap(rollout)`` batches it. ``engine``
    is one of :data:`ENGINES` (the same numbers to round-off).
    """
    engine = _choose_engine(engine, scenario)
    if is_concrete(scenario):
        validate(scenario)
    final, log = _rollout_jit(scenario, engine=engine)
    return (log, final) if return_state else log


def evaluate(scenario: Scenario, *, checkpoint: bool = False,
             engine: str = "auto") -> metrics.Summary:
    """Simulate a scenario and return only its :class:`~jaxbiman.metrics.Summary`.

    Same numbers as ``summarise(rollout(scenario))`` but keeps no time series, so memory does not
    grow with the horizon: the function to ``vmap`` over thousands of conditions or to
    differentiate (``jax.vmap``, ``jax.grad`` and ``jax.jit`` compose with it; validation runs
    only on concrete inputs). ``checkpoint=True`` cuts the memory of ``jax.grad`` through it
    (each step is recomputed in the backward pass instead of stored). ``engine`` is one of
    :data:`ENGINES`; the fast engine always checkpoints (its gradient compiles slowly, the
    reference's several times faster: for gradients of one scenario, or where compile time
    matters, use ``engine='reference'``; see docs/PERFORMANCE.md).
    """
    engine = _choose_engine(engine, scenario)
    if is_concrete(scenario):
        validate(scenario)
    return _evaluate_jit(scenario, checkpoint=checkpoint, engine=engine)
