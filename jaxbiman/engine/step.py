"""One control period of both arms and the ball, written once for both engines.

The stages and their order live here; the numbers of every model come from its module
(``control``, the scenario's laws, ``trajectory``, ``dynamics``, ``hardware``, ``failure``).
What differs between the engines is supplied by a *backend* (:class:`Backend`): how the two
arms' values are laid out and mapped over, the arm's kinematics and dynamics terms, the SPD
solve, the rotation layout and where fusion cuts go. Two backends implement it:
:mod:`jaxbiman.engine.arrays` (the reference: arrays with the arms on a leading axis, ``jax.vmap``
over them, :mod:`jaxbiman.arms.robot`'s link sums) and :mod:`jaxbiman.engine.fast.backend` (the fast
engine: tuples of scalars, the arms unrolled, O(n) recursions and fusion cuts).

*Per-arm values.* A stage hands a per-arm value to :meth:`Backend.each` and gets per-arm
values back; it indexes an arm (``x[0]``, ``x[1]``) only on plain vectors and rotations (the
stages that couple the arms: the hands' references, the ball, the hand distance). In the
reference a per-arm value is a pytree whose leaves have a leading axis 2; in the fast engine a
pytree whose first :class:`~jaxbiman.core.algebra.Vec` on every path holds the two arms.

Timing: the controller runs every ``dt`` and its torque is held over ``substeps`` physics steps
of semi-implicit Euler; the first reuses the controller's arm terms unless sensors make it see
another state. Failure is data: after a drop or an instability the state is frozen (at the last
state within the limits), so a scan keeps its length and gradients stay finite.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol

import jax
import jax.numpy as jnp

from ..core.algebra import concat, diagonal, mv, norm, where
from ..models import control, dynamics, failure, hardware, trajectory
from ..models.payload import BallState

__all__ = ["STAGES", "Backend", "Prepared", "SimState", "Log", "Kinematics", "Reference",
           "Sensed", "Records", "control_step"]

#: the stages of :func:`control_step`, in order; each is a ``jax.named_scope`` of that name, so
#: a profile or the compiled program (``benchmarks/gradient_routes.py``) attributes work to it.
STAGES = ("measure", "references", "sensing", "task_errors", "true_errors", "controls",
          "actuate", "physics", "check_failure", "log_row")


class Kinematics(NamedTuple):
    """One arm's terms at a configuration: the hand in the base frame, the world-frame
    Jacobian, the mass matrix and gravity, and what the backend keeps for the velocity products
    and point Jacobians (``terms``)."""

    x: object  # (3,) hand position, base frame, m
    R: object  # hand rotation, the backend's layout
    J: object  # (6, n) end-effector Jacobian [v; omega], world orientation
    M: object  # (n, n) mass matrix, armature included, kg m^2
    G: object  # (n,) gravity torque, N m
    terms: object  # the backend's own (robot.ArmTerms, or the kernels' chain and links)


class Backend(Protocol):
    """What an engine supplies to :func:`control_step` (one instance per traced step)."""

    def each(self, fn, *per_arm):
        """``fn`` on each arm's slice of the per-arm arguments; per-arm results."""

    def pair(self, left, right):
        """A per-arm value from the two arms' values."""

    def layout(self, array):
        """An array (arms on its leading axis where it has them) in the backend's layout."""

    def cut(self, values):
        """``values`` unchanged, materialised once (a fusion barrier; or the identity)."""

    def joint_reference(self, p, arm, p0, R0, posture, q_pred, t, path):
        """One arm's joint reference step, eqs. (11)-(12): ``(q_pred_next, JointReference)``."""

    def kinematics(self, arm, q) -> Kinematics:
        """One arm's :class:`Kinematics` at q (n,) rad (rotations (3, 3) by rows, as
        :mod:`jaxbiman.core.algebra` reads them)."""

    def hand(self, arm, q):
        """One arm's hand ``(x, R)`` in its base frame at q (forward kinematics only)."""

    def velocity_products(self, kin, a, b):
        """``(C(q, a) a, C(q, a) b)`` (n,) each, at the configuration of ``kin``."""

    def velocity_product(self, kin, w):
        """C(q, w) w (n,)."""

    def point_jacobian(self, kin, link):
        """(6, n) Jacobian of the origin of frame ``link`` (joints from ``link`` on zero)."""

    def friction(self, arm, qd):
        """Joint friction torque (n,) at qd, N m."""

    def solver(self, M):
        """``b -> M^-1 b`` for one arm's SPD mass matrix."""



class Prepared(NamedTuple):
    """What is constant over a rollout, in the backend's layout (per-arm values marked)."""

    arms: object  # per arm: the arm model (base yaw folded into P_0, scenarios.arm_pair)
    bases: object  # per arm (3,) base positions, world, m
    p0: object  # per arm (3,) hand start, base frame
    x0: object  # per arm (3,) hand start, world
    R0: object  # per arm hand start rotation
    R_rel: object  # R0_L^T R0_R
    axis: object  # (3,) grasp axis, world
    posture: object  # per arm (n,) the start posture q0 (a redundant arm's self-motion target)
    dt: object  # control period, s
    dtype: object  # the rollout's floating dtype
    n: int  # joints per arm
    substeps: int
    controller: object  # control.Controller
    ball: object  # payload.Ball
    vibration: object  # the object's disturbance
    push: object  # the arms' disturbance
    limits: object  # failure.Limits
    trajectory: object  # trajectory.MinimumJerk
    redundancy: object  # trajectory.Redundancy
    sensors: object  # hardware.Sensors or None
    actuators: object  # hardware.Actuators or None


class SimState(NamedTuple):
    """State of both arms (per-arm values: leading axis 2, left then right), the ball and the
    adapted terms."""

    q: jax.Array  # (2, n) rad
    qd: jax.Array  # (2, n) rad/s
    ball: BallState
    control: control.ControllerState  # per arm
    reference: jax.Array  # (2, n) joint reference q* predicted for this step, rad
    hardware: hardware.HardwareState  # sensor and actuator memory, per arm (or None)
    alive: jax.Array  # () bool
    failure: jax.Array  # () int32, see failure.FAILURE_NAMES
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
    failure_margin: jax.Array  # (N,) the step's failure margin (failure.detect), <= 0: fails


# --------------------------------------------------------------------------- the stages


def measure(be: Backend, p: Prepared, state: SimState, k):
    """What the controllers measure, ``(q_m, qd_m, sensor memory)`` per arm
    (``hardware.sense``); the true state when the scenario has no sensors."""
    if p.sensors is None:
        return state.q, state.qd, None
    z = be.layout(hardware.noise(p.sensors, k, (2, 2, p.n), p.dtype))
    memory, q_m, qd_m = be.each(
        lambda mem, q, qd, z: hardware.sense(p.sensors, mem, q, qd, z[0], z[1], p.dt, k == 0),
        state.hardware.sensors, state.q, state.qd, z)
    return q_m, qd_m, memory


class Reference(NamedTuple):
    """The references of both arms at t (per-arm values)."""

    x: object  # (3,) planned hand position, world, m
    xd: object  # (6,) planned hand twist
    R: object  # hand rotation (held at the start's)
    joint: trajectory.JointReference  # (n,) each
    q_next: object  # (n,) q* predicted for the next step


def references(be: Backend, p: Prepared, q_pred, t) -> Reference:
    """The hands' planned task references, eqs. (9)-(10), and each arm's joint reference step,
    eqs. (11)-(12)."""
    zero = be.layout(jnp.zeros(3, p.dtype))
    path = trajectory.task_reference(p.trajectory, zero, t)
    q_next, joint = be.each(
        lambda *arm: be.joint_reference(p, *arm, t, path), p.arms, p.p0, p.R0, p.posture,
        q_pred)
    xd = concat(path[1], zero)
    return Reference(be.each(lambda x0: x0 + path[0], p.x0), be.pair(xd, xd), p.R0, joint,
                     q_next)


class Sensed(NamedTuple):
    """Kinematics and dynamics of both arms at the measured state (per-arm values)."""

    kin: Kinematics
    x: object  # (3,) hand position, world, m
    R: object  # hand rotation
    xd: object  # (6,) hand twist


def sensing(be: Backend, p: Prepared, q, qd) -> Sensed:
    """Forward kinematics, Jacobian, M and G of both arms at (q, qd)."""
    def arm(arm, base, q, qd):
        kin = be.kinematics(arm, q)
        return Sensed(kin, base + kin.x, kin.R, mv(kin.J, qd))

    return be.each(arm, p.arms, p.bases, q, qd)


def task_errors(be: Backend, p: Prepared, q, qd, ref: Reference, sensed: Sensed):
    """The hands' references of eq. (13) (``control.hand_references``) and the errors of both
    arms, eqs. (16), (19) (``control.errors``), at the measured (q, qd). Returns (errors,
    x_ref, xd_ref, R_ref), per arm."""
    refs = control.hand_references(p.controller, ref.x, ref.xd, ref.R, sensed.x, sensed.xd,
                                   sensed.R, p.x0, p.R_rel)
    x_ref, xd_ref, R_ref = (be.pair(*r) for r in refs)
    err = be.each(lambda *arm: control.errors(p.controller.kappa, *arm),
                  q, qd, ref.joint.q, ref.joint.qd, sensed.x, sensed.R, sensed.xd, x_ref,
                  R_ref, xd_ref)
    return err, x_ref, xd_ref, R_ref


def true_errors(be: Backend, p: Prepared, state: SimState, sensed: Sensed, err, x_ref, R_ref):
    """The true hands' task errors (per arm) and distance (``control.pose_error``): with
    sensors the controller's are of the measured hands, so the true ones take one forward
    kinematics pass at the true q; without, they are the controller's."""
    if p.sensors is None:
        return err.e_x, norm(sensed.x[1] - sensed.x[0])

    def arm(arm, base, q, x_ref, R_ref):
        x, R = be.hand(arm, q)
        x = base + x
        return control.pose_error(x, R, x_ref, R_ref), x

    e_x, x = be.each(arm, p.arms, p.bases, state.q, x_ref, R_ref)
    return e_x, norm(x[1] - x[0])


def controls(be: Backend, p: Prepared, ctrl, sensed: Sensed, err, ref: Reference, qd):
    """Both laws and the torques of both arms (``control.step``) at the measured qd, with
    C(q, qd) qd* from the backend's velocity products; also returns C qd for the physics."""
    def arm(ctrl, err, kin, qd, joint):
        c_qd, c_ref = be.velocity_products(kin, qd, joint.qd)
        new, torques = control.step(p.controller, ctrl, err, kin.M, c_ref, kin.G, kin.J,
                                    joint.qd, joint.qdd, p.dt)
        return new, torques, c_qd

    return be.each(arm, ctrl, err, sensed.kin, qd, ref.joint)


def actuate(be: Backend, p: Prepared, state: SimState, tau, k):
    """The torques the actuators apply this period (per arm) and their memory
    (``hardware.actuate``); ``tau`` itself when the scenario has no actuators."""
    if p.actuators is None:
        return tau, None
    memory, applied = be.each(
        lambda mem, tau: hardware.actuate(p.actuators, mem, tau, p.dt, k == 0),
        state.hardware.actuators, tau)
    return applied, memory


def _physics_step(be: Backend, p: Prepared, q, qd, ball, tau_u, t, h, kin=None,
                  coriolis=None):
    """One semi-implicit Euler step of both arms and the ball under held torques tau_u
    (``dynamics``); ``kin`` and ``coriolis`` (C qd) per arm when the controller computed them
    at the same state."""
    if kin is None:
        kin = be.each(be.kinematics, p.arms, q)
    x = be.each(lambda base, kin: base + kin.x, p.bases, kin)
    v = be.each(lambda kin, qd: mv(kin.J[:3], qd), kin, qd)
    f_hand, ball_acc = dynamics.hand_wrenches(p.ball, p.vibration, ball, x, v, p.axis, t)
    f_hand = be.pair(*f_hand)

    def arm(arm, kin, q, qd, f, tau, c_qd):
        if c_qd is None:
            c_qd = be.velocity_product(kin, qd)
        jacobian = lambda link: kin.J if link is None else be.point_jacobian(kin, link)
        torque = dynamics.joint_torque(p.push, t, jacobian, kin.J, f, tau, c_qd, kin.G,
                                       be.friction(arm, qd))
        qdd = be.solver(kin.M)(torque)  # eq. (6)
        return dynamics.euler(q, qd, qdd, h)

    q_new, qd_new = be.each(arm, p.arms, kin, q, qd, f_hand, tau_u, coriolis)
    return q_new, qd_new, dynamics.ball_euler(ball, ball_acc, h), f_hand


def physics(be: Backend, p: Prepared, state: SimState, tau_u, t, sensed: Sensed | None,
            coriolis):
    """``substeps`` physics steps under the held torques (the first reuses the controller's
    terms unless ``sensed`` is None: the controller saw another state); returns (q, qd, ball)
    after the period and the first substep's hand forces."""
    h = p.dt / p.substeps
    reuse = () if sensed is None else (sensed.kin, coriolis)
    q, qd, ball, f_hand = _physics_step(be, p, state.q, state.qd, state.ball, tau_u, t, h,
                                        *reuse)
    if p.substeps > 1:
        def sub(carry, j):
            return _physics_step(be, p, *carry, tau_u, t + j * h, h)[:3], None

        steps = jnp.arange(1, p.substeps, dtype=p.dtype)
        (q, qd, ball), _ = jax.lax.scan(sub, (q, qd, ball), steps)
    return q, qd, ball, f_hand


def check_failure(be: Backend, p: Prepared, state: SimState, candidate, e_x, t):
    """Drop and instability checks after the period (``failure.detect``), then freezing: after
    an instability the last state within the limits is kept. ``candidate`` is (q, qd, ball,
    control, hardware) after the period; the new state's reference is set by the caller.
    Returns ``(new_state, failure_margin)``, the failure margin of the step's checks."""
    # the physics' outputs and the verdict are materialised once: the verdict is consumed by
    # every state value; the controller's state was materialised by its stage
    q_new, qd_new, ball_new = be.cut(candidate[:3])
    candidate = (q_new, qd_new, ball_new) + tuple(candidate[3:])
    hands = be.each(lambda arm, base, q: base + be.hand(arm, q)[0], p.arms, p.bases, q_new)
    v = be.cut(failure.detect(p.limits, p.ball.radius, state.alive,
                              (q_new, qd_new, ball_new), qd_new, hands, e_x))
    q, qd, ball, ctrl, hw = where(v.accept, candidate, (state.q, state.qd, state.ball,
                                                        state.control, state.hardware))
    return state._replace(q=q, qd=qd, ball=ball, control=ctrl, hardware=hw, alive=v.alive,
                          failure=jnp.where(v.failed_now, v.code, state.failure),
                          failure_time=jnp.where(v.failed_now, t + p.dt,
                                                 state.failure_time)), v.failure_margin


class Records(NamedTuple):
    """What the stages of one period computed, for its :class:`Log` row (per-arm values
    unless marked)."""

    t: object  # () s
    q_m: object  # measured q
    qd_m: object  # measured qd
    ref: Reference
    sensed: Sensed
    err: control.Errors
    x_ref: object
    xd_ref: object
    true_e_x: object  # task errors of the true hands
    distance: object  # () hand distance, m
    control: control.ControllerState  # the adapted terms at t
    torques: control.Torques
    applied: object  # the torque the actuators applied
    f_hand: object  # the ball's force on each hand
    failure_margin: object  # () the step's failure margin


def log_row(be: Backend, p: Prepared, state: SimState, new: SimState, r: Records) -> Log:
    """The :class:`Log` row of the step (the state at t, what the controller did)."""
    def laws(ctrl):
        task, joint = p.controller.task.terms(ctrl.task), p.controller.joint.terms(ctrl.joint)
        return (task.force, diagonal(task.stiffness), diagonal(task.damping), joint.force,
                diagonal(joint.stiffness), diagonal(joint.damping))

    force, k_x, d_x, joint_force, k_j, d_j = be.each(laws, r.control)
    return Log(
        t=r.t, dt=jnp.asarray(p.dt, p.dtype), q=state.q, q_ref=r.ref.joint.q, qd=state.qd,
        qd_ref=r.ref.joint.qd, x=r.sensed.x, x_ref=r.x_ref, xd=r.sensed.xd, xd_ref=r.xd_ref,
        e_x=r.err.e_x, e_true=r.true_e_x, eps_x=r.err.eps_x, eps=r.err.eps, force=force,
        stiffness_diag=k_x, damping_diag=d_x, joint_force=joint_force,
        joint_stiffness_diag=k_j, joint_damping_diag=d_j, tau=r.torques.total,
        tau_applied=r.applied, q_sensed=r.q_m, qd_sensed=r.qd_m, tau_basic=r.torques.basic,
        tau_task=r.torques.task, tau_joint=r.torques.joint, hand_force=r.f_hand,
        hand_distance=r.distance, ball_position=state.ball.position, alive=state.alive,
        failure=new.failure, failure_margin=r.failure_margin)


def control_step(be: Backend, p: Prepared, state: SimState, k):
    """Control period k (a float): the stages in order. Returns ``(new_state, row)`` with the
    row a :class:`Log` row in the backend's layout."""
    t = k * p.dt
    scope = jax.named_scope  # each stage's work is named in the compiled program (STAGES)
    with scope("measure"):
        q_m, qd_m, sensor_memory = measure(be, p, state, k)
    with scope("references"):
        # cut on its own: the reference stays unbatched when only the disturbances are swept
        ref = be.cut(references(be, p, state.reference, t))
    with scope("sensing"):
        sensed = sensing(be, p, q_m, qd_m)
    with scope("task_errors"):
        err, x_ref, xd_ref, R_ref = task_errors(be, p, q_m, qd_m, ref, sensed)
    with scope("true_errors"):
        true_e_x, distance = be.cut(true_errors(be, p, state, sensed, err, x_ref, R_ref))
    with scope("sensing"):
        # the chain and the link inertias were materialised in their stage; the rest once here
        J, M, G, x, xd, err = be.cut((sensed.kin.J, sensed.kin.M, sensed.kin.G, sensed.x,
                                      sensed.xd, err))
        sensed = sensed._replace(kin=sensed.kin._replace(J=J, M=M, G=G), x=x, xd=xd)
    with scope("controls"):
        # the controller's new state has one consumer (the failure stage's select) and is not
        # cut; the torques and C qd feed the physics' solves and are
        ctrl_new, torques, coriolis = controls(be, p, state.control, sensed, err, ref, qd_m)
        torques, coriolis = be.cut((torques, coriolis))
    with scope("actuate"):
        applied, actuator_memory = actuate(be, p, state, torques.total, k)
    with scope("physics"):
        q_new, qd_new, ball_new, f_hand = physics(be, p, state, applied, t,
                                                  sensed if p.sensors is None else None,
                                                  coriolis)
    memory = hardware.HardwareState(sensor_memory, actuator_memory)
    with scope("check_failure"):
        new, failure_margin = check_failure(be, p, state,
                                            (q_new, qd_new, ball_new, ctrl_new, memory),
                                            true_e_x, t)
    new = new._replace(reference=ref.q_next)
    with scope("log_row"):
        row = log_row(be, p, state, new, Records(
            t, q_m, qd_m, ref, sensed, err, x_ref, xd_ref, true_e_x, distance, ctrl_new,
            torques, applied, f_hand, failure_margin))
    return new, row
