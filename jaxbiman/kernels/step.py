"""One control step of both arms and the ball in the :class:`~jaxbiman.algebra.Vec` layout:
the fast counterpart of the reference step in :mod:`jaxbiman.simulate` (``reference_step``).

This module is layout and scheduling only. The maths of every model is its module's, run here
on tuples of scalars: the laws (``Controller.task`` / ``joint``, any
:class:`~jaxbiman.adaptation.Law`), the torques and errors (:mod:`jaxbiman.control`), the
object and its disturbances (:mod:`jaxbiman.dynamics`, ``Scenario.vibration`` / ``push``), the
joint reference step (``trajectory.resolved_rates``), the failure checks
(:mod:`jaxbiman.failure`) and the metrics (``metrics.update``, which the engine folds the
rows of :func:`control_step` with directly). What is the engine's own: the
O(n) arm recursions of :mod:`.arm` (an independent algorithm, tested equal to
:mod:`jaxbiman.robot`), the Cholesky solves and where the fusion cuts go (:mod:`.xla`).

Stages (arms on the outer index, 0 = left, 1 = right), named as in the reference:
:func:`measure`, :func:`references`, :func:`sensing`, :func:`task_errors`,
:func:`true_errors`, :func:`controls`, :func:`actuate`, :func:`physics`, :func:`check_failure`,
:func:`log_row`.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .. import control, dynamics, failure, hardware, trajectory
from ..algebra import Vec, concat, diagonal, merge, mtv, mv, norm, split, vec, where
from ..payload import BallState
from . import arm as K
from .tuples import cho_solve, cholesky, dot, identity, rot
from .xla import advance, cut, token

__all__ = ["STAGES", "Prepared", "State", "prepare", "to_state", "from_state", "references",
           "sensing", "task_errors", "true_errors", "controls", "actuate", "physics", "measure",
           "check_failure", "log_row",
           "control_step", "split_tree", "merge_tree"]

PAIR = (0, 1)  # the two arms, by index
#: the stages of :func:`control_step`, in order; each is a ``jax.named_scope`` of that name, so
#: a profile or the compiled program (``benchmarks/gradient_routes.py``) attributes work to it.
STAGES = ("measure", "references", "sensing", "task_errors", "true_errors", "controls",
          "actuate", "physics", "check_failure", "log_row")


def _cols(R):
    """A rotation (3, 3) array as its three columns (the layout of :mod:`.arm`)."""
    return tuple(split(jnp.asarray(R)[:, i]) for i in range(3))


class Prepared(NamedTuple):
    """Everything constant over a rollout, in the Vec layout (computed once, outside the scan).
    The scenario's models keep their classes: only their array leaves are split."""

    arms: tuple  # per arm K.ArmConstants (``scenarios.arm_pair``: base yaw folded into P_0)
    bases: Vec  # 2 x (3,) m
    p0: Vec  # 2 x (3,) hand start, base frames
    x0: Vec  # 2 x (3,) hand start, world
    R0: tuple  # 2 x rotation (columns)
    R_rel: tuple  # R0_L^T R0_R (columns)
    axis: Vec  # (3,) grasp axis
    dt: object  # control period, s
    controller: object  # Controller
    ball: object  # Ball
    vibration: object  # ObjectDisturbance
    push: object  # ArmDisturbance
    limits: object  # failure.Limits
    trajectory: object  # MinimumJerk
    redundancy: object  # trajectory.Redundancy
    posture: Vec  # 2 x (n,) the start posture q0 (a redundant arm's self-motion target)
    sensors: object  # hardware.Sensors or None
    actuators: object  # hardware.Actuators or None
    substeps: int


def prepare(sc, arms, bases, p0, x0, R0, axis) -> Prepared:
    """Vec-layout constants of scenario ``sc`` and the engine's setup arrays (arms: both arms'
    models stacked on a leading axis 2, ``scenarios.arm_pair``; bases (2, 3), p0 (2, 3),
    x0 (2, 3), R0 (2, 3, 3), axis (3,))."""
    dtype = jnp.result_type(sc.q0)
    # floating leaves take the scenario's dtype; integers (a seed) stay integers
    lay = lambda tree: split_tree(jax.tree_util.tree_map(
        lambda x: jnp.asarray(x).astype(dtype) if jnp.issubdtype(jnp.result_type(x),
                                                                  jnp.floating) else x, tree))
    return Prepared(
        arms=tuple(K.constants(jax.tree_util.tree_map(lambda x, i=i: x[i], arms), dtype)
                   for i in PAIR), bases=split(bases), p0=split(p0), x0=split(x0),
        R0=tuple(_cols(R0[i]) for i in PAIR), R_rel=_cols(jnp.asarray(R0[0]).T @ R0[1]),
        axis=split(axis), dt=jnp.asarray(sc.control_dt).astype(dtype),
        controller=lay(sc.controller), ball=lay(sc.ball), vibration=lay(sc.vibration),
        push=lay(sc.push), limits=lay(sc.limits), trajectory=lay(sc.trajectory),
        redundancy=lay(sc.redundancy), posture=split(jnp.asarray(sc.q0).astype(dtype)),
        sensors=lay(sc.sensors), actuators=lay(sc.actuators), substeps=sc.substeps)


class State(NamedTuple):
    """The engine's SimState in the Vec layout (same fields, same meaning)."""

    q: Vec  # 2 x (n,)
    qd: Vec
    ball: BallState
    control: tuple  # per arm ControllerState
    hardware: tuple  # per arm hardware.HardwareState
    reference: Vec
    alive: object
    failure: object
    failure_time: object
    token: object  # loop-carried predicate of the fusion cuts (kernels.xla.token)


def to_state(s) -> State:
    """Split a ``SimState`` (arrays; arms on the leading axis) into :class:`State`."""
    per_arm = lambda tree: tuple(jax.tree_util.tree_map(lambda x, i=i: split(x[i]), tree)
                                 for i in PAIR)
    return State(split(s.q), split(s.qd), split_tree(s.ball), per_arm(s.control),
                 per_arm(s.hardware), split(s.reference), s.alive, s.failure, s.failure_time,
                 token())


def split_tree(tree):
    """Every array leaf of ``tree`` (a state, an accumulator, a model) split into the Vec
    layout; the tree's classes stay."""
    return jax.tree_util.tree_map(split, tree)


def merge_tree(tree):
    """Inverse of :func:`split_tree`: every Vec of ``tree`` merged back into an array (a log
    row, an accumulator, a state)."""
    return jax.tree_util.tree_map(merge, tree, is_leaf=lambda x: isinstance(x, Vec))


def from_state(st: State, like):
    """Merge :class:`State` back into a ``SimState`` shaped like ``like``."""
    stack = lambda arms: jax.tree_util.tree_map(lambda *a: jnp.stack(a), *map(merge_tree, arms))
    return like.__class__(q=merge(st.q), qd=merge(st.qd), ball=merge_tree(st.ball),
                          control=stack(st.control), reference=merge(st.reference),
                          hardware=stack(st.hardware), alive=st.alive, failure=st.failure,
                          failure_time=st.failure_time)


# --------------------------------------------------------------------------- stage 0


def measure(p: Prepared, state: State, k):
    """Stage 0: what the controllers measure, ``(q_m, qd_m, per-arm sensor memory)``
    (``hardware.sense``); the true state when the scenario has no sensors."""
    if p.sensors is None:
        return state.q, state.qd, (None, None)
    n = len(state.q[0])
    z = split(hardware.noise(p.sensors, k, (2, 2, n), jnp.result_type(state.q[0][0])))
    out = [hardware.sense(p.sensors, state.hardware[i].sensors, state.q[i], state.qd[i],
                          z[i][0], z[i][1], p.dt, k == 0) for i in PAIR]
    return Vec(o[1] for o in out), Vec(o[2] for o in out), tuple(o[0] for o in out)


# --------------------------------------------------------------------------- stage 1


def _rows(J):
    """Jacobian columns (v_j, omega_j) of :mod:`.arm` -> a (6, n) Vec matrix (no arithmetic)."""
    return Vec(Vec(col[r // 3][r % 3] for col in J) for r in range(6))


def _joint_reference(p: Prepared, i, q_pred, path, zero, c):
    """Joint reference step of arm i: ``trajectory.resolved_rates`` with this engine's J^-1
    (equals ``trajectory.joint_reference_step`` for an unrotated base). ``c``: fusion cut."""
    p_ref, v, a = path
    k = p.arms[i]
    ch = K.chain(k, q_pred, c)
    J = _rows(K.ee_jacobian(ch))
    rot_err = vec(K.rotation_error(ch.rotations[-1], p.R0[i]))
    pose_err = concat(p.p0[i] + p_ref - vec(ch.origins[-1]), -rot_err)
    trajectory.check_joints(k.n)
    null = None
    if k.n == 6:
        cols = [[row[j] for row in J] for j in range(k.n)]
        factor = c(cholesky(c(tuple(tuple(dot(u, w) for w in cols) for u in cols))))  # J^T J
        solve = lambda x: Vec(cho_solve(factor, tuple(mtv(J, x)), c))
    else:  # J# and the null-space posture term of trajectory.Redundancy
        def gram_factor(A):
            factor = c(cholesky(c(tuple(map(tuple, A)))))
            return lambda b: Vec(cho_solve(factor, tuple(b), c))

        solve, rates = trajectory.redundant_solvers(J, gram_factor, p.redundancy, mtv, mv,
                                                    lambda rows: Vec(Vec(r) for r in rows))
        null = (rates, p.posture[i])
    jdot = lambda w: vec(K.jacobian_rate_times(ch, tuple(w)))
    return trajectory.resolved_rates(q_pred, solve, jdot, pose_err, concat(v, zero),
                                     concat(a, zero), p.dt, null)


class Reference(NamedTuple):
    x: tuple  # per arm (3,) planned task reference position, world
    xd: tuple  # per arm (6,) twist
    R: tuple  # per arm rotation (columns)
    joint: tuple  # per arm trajectory.JointReference
    q_next: Vec  # 2 x (n,) q* predicted for the next step


def references(p: Prepared, q_pred, t, c=identity) -> Reference:
    """Stage 1: the hands' planned task references, eqs. (9)-(10), and each arm's joint
    reference step, eqs. (11)-(12)."""
    zero = Vec((jnp.zeros_like(t),) * 3)
    path = trajectory.task_reference(p.trajectory, zero, t)
    steps = [_joint_reference(p, i, q_pred[i], path, zero, c) for i in PAIR]
    xd = concat(path[1], zero)
    return Reference(tuple(p.x0[i] + path[0] for i in PAIR), (xd, xd), p.R0,
                     tuple(s[1] for s in steps), Vec(s[0] for s in steps))


# --------------------------------------------------------------------------- stage 2


class Sensed(NamedTuple):
    chain: tuple  # per arm K.Chain
    links: tuple  # per arm K.Links
    J: tuple  # per arm (6, n) Vec matrix, world
    M: tuple  # per arm (n, n) Vec matrix
    G: tuple  # per arm (n,)
    x: tuple  # hand positions, world
    R: tuple  # hand rotations (columns)
    xd: tuple  # hand twists (6,)


def _kinematics(p: Prepared, i, q, c):
    k = p.arms[i]
    ch = K.chain(k, q, c)
    links = K.link_inertias(k, ch, c)
    M, G = K.mass_and_gravity(k, ch, links, c)
    return ch, links, _rows(K.ee_jacobian(ch)), vec(M), vec(G)


def sensing(p: Prepared, q, qd, c=identity) -> Sensed:
    """Stage 2: kinematics and dynamics terms of both arms at the measured state."""
    kin = [_kinematics(p, i, q[i], c) for i in PAIR]
    ch, links, J, M, G = (tuple(k[f] for k in kin) for f in range(5))
    x = tuple(p.bases[i] + vec(ch[i].origins[-1]) for i in PAIR)
    R = tuple(ch[i].rotations[-1] for i in PAIR)
    return Sensed(ch, links, J, M, G, x, R, tuple(mv(J[i], qd[i]) for i in PAIR))


def task_errors(p: Prepared, q, qd, ref: Reference, sensed: Sensed):
    """The hands' references of eq. (13) (``control.hand_references``) and the errors of both
    arms, eqs. (16), (19) (``control.errors``), at the measured (q, qd). Returns (errors,
    x_ref, xd_ref, R_ref) per arm."""
    compose = lambda R, R_rel: tuple(rot(R, col) for col in R_rel)
    x_ref, xd_ref, R_ref = control.hand_references(p.controller, ref.x, ref.xd, ref.R,
                                                   sensed.x, sensed.xd, sensed.R, p.x0,
                                                   p.R_rel, compose)
    rotation_error = lambda R, R_ref: vec(K.rotation_error(R, R_ref))
    err = tuple(control.errors(p.controller.kappa, q[i], qd[i], ref.joint[i].q,
                               ref.joint[i].qd, sensed.x[i], sensed.R[i], sensed.xd[i],
                               x_ref[i], R_ref[i], xd_ref[i], rotation_error) for i in PAIR)
    return err, x_ref, xd_ref, R_ref


def true_errors(p: Prepared, state: State, sensed: Sensed, err, x_ref, R_ref, c=identity):
    """The true hands' task errors (per arm) and distance (``control.pose_error``); the
    controller's without sensors."""
    if p.sensors is None:
        return tuple(e.e_x for e in err), norm(sensed.x[1] - sensed.x[0])
    chains = [K.chain(p.arms[i], state.q[i], c) for i in PAIR]
    x = [p.bases[i] + vec(chains[i].origins[-1]) for i in PAIR]
    rotation_error = lambda R, R_ref: vec(K.rotation_error(R, R_ref))
    return (tuple(control.pose_error(x[i], chains[i].rotations[-1], x_ref[i], R_ref[i],
                                     rotation_error) for i in PAIR), norm(x[1] - x[0]))


# --------------------------------------------------------------------------- stage 3


def controls(p: Prepared, ctrl, sensed: Sensed, err, ref: Reference, qd, c=identity):
    """Stage 3: C qd and C qd* in one bilinear RNEA pass (the reference polarises three
    products), then ``control.step`` per arm; also returns C qd for the physics."""
    new_ctrl, torques, coriolis = [], [], []
    for i in PAIR:
        ch, links, qd_ref = sensed.chain[i], sensed.links[i], ref.joint[i].qd
        h_qd, c_ref = map(vec, K.velocity_products(ch, links, tuple(qd[i]), tuple(qd_ref), c))
        new, tq = control.step(p.controller, ctrl[i], err[i], sensed.M[i], c_ref, sensed.G[i],
                               sensed.J[i], qd_ref, ref.joint[i].qdd, p.dt)
        new_ctrl.append(new)
        torques.append(tq)
        coriolis.append(h_qd)
    return tuple(new_ctrl), tuple(torques), tuple(coriolis)


def actuate(p: Prepared, state: State, tau, k):
    """Stage 3b: the torques the actuators apply this period (per arm) and their memory
    (``hardware.actuate``); ``tau`` itself when the scenario has no actuators."""
    if p.actuators is None:
        return tau, (None, None)
    out = [hardware.actuate(p.actuators, state.hardware[i].actuators, tau[i], p.dt, k == 0)
           for i in PAIR]
    return tuple(o[1] for o in out), tuple(o[0] for o in out)


# --------------------------------------------------------------------------- stage 4


def _physics_step(p: Prepared, q, qd, ball, tau_u, t, h, kin=None, coriolis=None, c=identity):
    """One semi-implicit Euler step of both arms and the ball (``dynamics``). ``kin`` (per
    arm: chain, links, J, M, G) and ``coriolis`` (per arm C qd) when the controller computed
    them at the same state."""
    if kin is None:
        kin = [_kinematics(p, i, q[i], c) for i in PAIR]
    x = [p.bases[i] + vec(kin[i][0].origins[-1]) for i in PAIR]
    v = [mv(kin[i][2][:3], qd[i]) for i in PAIR]
    f_hand, accel = dynamics.hand_wrenches(p.ball, p.vibration, ball, x, v, p.axis, t)
    q_new, qd_new = [], []
    for i in PAIR:
        ch, links, J, M, G = kin[i]
        cq = coriolis[i] if coriolis is not None else vec(
            K.velocity_product(ch, links, tuple(qd[i]), c))

        def solve(rhs, M=M):
            factor, rhs = c((cholesky(M), tuple(rhs)))
            return Vec(cho_solve(factor, rhs, c))

        def jacobian(link, ch=ch, J=J):
            return J if link is None else _rows(K.point_jacobian(ch, ch.origins[link], link))

        qdd = dynamics.joint_acceleration(p.push, t, jacobian, J, f_hand[i], tau_u[i], cq, G,
                                          vec(K.friction(p.arms[i], qd[i])), solve)
        qi, qdi = dynamics.euler(q[i], qd[i], qdd, h)
        q_new.append(qi)
        qd_new.append(qdi)
    return Vec(q_new), Vec(qd_new), dynamics.ball_euler(ball, accel, h), f_hand


def physics(p: Prepared, q, qd, ball, tau_u, t, sensed: Sensed | None, coriolis, c=identity):
    """Stage 4: ``substeps`` physics steps under the held torques; the first reuses the
    controller's kinematics unless ``sensed`` is None (the controller saw another state).
    Returns (q, qd, ball) after the period and the hand forces of the first substep."""
    h = p.dt / p.substeps
    kin = None if sensed is None else [
        (sensed.chain[i], sensed.links[i], sensed.J[i], sensed.M[i], sensed.G[i]) for i in PAIR]
    coriolis = None if sensed is None else coriolis
    q, qd, ball, f_hand = _physics_step(p, q, qd, ball, tau_u, t, h, kin, coriolis, c)
    if p.substeps > 1:
        def sub_step(carry, j):
            return _physics_step(p, *carry, tau_u, t + j * h, h, c=c)[:3], None

        steps = jnp.arange(1, p.substeps, dtype=jnp.result_type(h))
        (q, qd, ball), _ = jax.lax.scan(sub_step, (q, qd, ball), steps)
    return q, qd, ball, f_hand


# --------------------------------------------------------------------------- stage 5


def check_failure(p: Prepared, state: State, candidate, e_x, t, c=identity):
    """Stage 5: ``failure.detect`` after the physics of the period, then freezing.
    ``candidate`` is (q, qd, ball, control, hardware) after the period; the caller sets the new
    state's reference. Returns ``(new_state, margin)``."""
    # the physics' outputs and the verdict are materialised once: the verdict is consumed by
    # every state scalar; the controller's state was materialised by its stage
    q_new, qd_new, ball_new = c(candidate[:3])
    candidate = (q_new, qd_new, ball_new) + tuple(candidate[3:])
    hands = Vec(p.bases[i] + vec(K.chain(p.arms[i], q_new[i], c).origins[-1]) for i in PAIR)
    v = c(failure.detect(p.limits, p.ball.radius, state.alive, (q_new, qd_new, ball_new),
                         qd_new, hands, Vec(e_x)))
    q, qd, ball, ctrl, hw = where(v.accept, candidate, (state.q, state.qd, state.ball,
                                                        state.control, state.hardware))
    return State(q, qd, ball, ctrl, hw, reference=state.reference, alive=v.alive,
                 failure=jnp.where(v.failed_now, v.code, state.failure),
                 failure_time=jnp.where(v.failed_now, t + p.dt, state.failure_time),
                 token=advance(state.token)), v.margin


# --------------------------------------------------------------------------- stage 6


def log_row(p: Prepared, state: State, new: State, ref: Reference, sensed: Sensed, err, x_ref,
            xd_ref, ctrl_new, torques, f_hand, t, margin, applied, q_m, qd_m, truth) -> dict:
    """The log row of the step in the Vec layout (fields of the engine's ``Log``)."""
    arms = lambda f: Vec(f(i) for i in PAIR)
    task = [p.controller.task.terms(ctrl_new[i].task) for i in PAIR]
    joint = [p.controller.joint.terms(ctrl_new[i].joint) for i in PAIR]
    return dict(
        t=t, dt=p.dt, q=state.q, q_ref=arms(lambda i: ref.joint[i].q), qd=state.qd,
        qd_ref=arms(lambda i: ref.joint[i].qd), x=Vec(sensed.x), x_ref=Vec(x_ref),
        xd=Vec(sensed.xd), xd_ref=Vec(xd_ref), e_x=arms(lambda i: err[i].e_x),
        e_true=Vec(truth[0]),
        eps_x=arms(lambda i: err[i].eps_x), eps=arms(lambda i: err[i].eps),
        force=arms(lambda i: task[i].force),
        stiffness_diag=arms(lambda i: diagonal(task[i].stiffness)),
        damping_diag=arms(lambda i: diagonal(task[i].damping)),
        joint_force=arms(lambda i: joint[i].force),
        joint_stiffness_diag=arms(lambda i: diagonal(joint[i].stiffness)),
        joint_damping_diag=arms(lambda i: diagonal(joint[i].damping)),
        tau=arms(lambda i: torques[i].total), tau_applied=Vec(applied), q_sensed=q_m,
        qd_sensed=qd_m, tau_basic=arms(lambda i: torques[i].basic),
        tau_task=arms(lambda i: torques[i].task), tau_joint=arms(lambda i: torques[i].joint),
        hand_force=Vec(f_hand), hand_distance=truth[1],
        ball_position=state.ball.position, alive=state.alive, failure=new.failure,
        margin=margin)


def control_step(p: Prepared, state: State, k, row_cls):
    """Control period k (float): the stages in order. Returns ``(new_state, row)`` with the
    row a ``row_cls`` (the engine's ``Log``) of Vec fields; equals
    ``simulate.reference_step``."""
    t = k * p.dt
    c = lambda values: cut(values, state.token)
    scope = jax.named_scope  # each stage's work is named in the compiled program (STAGES)
    with scope("measure"):
        q_m, qd_m, sensor_memory = measure(p, state, k)
    with scope("references"):
        # cut on its own: the reference stays unbatched when only the disturbances are swept
        ref = c(references(p, state.reference, t, c))
    with scope("sensing"):
        sensed = sensing(p, q_m, qd_m, c)
    with scope("task_errors"):
        err, x_ref, xd_ref, R_ref = task_errors(p, q_m, qd_m, ref, sensed)
    with scope("true_errors"):
        truth = c(true_errors(p, state, sensed, err, x_ref, R_ref, c))
    with scope("sensing"):
        # the chain and the link inertias were materialised in their stage; the rest once here
        J, M, G, x, xd, err = c((sensed.J, sensed.M, sensed.G, sensed.x, sensed.xd, err))
        sensed = sensed._replace(J=J, M=M, G=G, x=x, xd=xd)
    with scope("controls"):
        # the controller's new state has one consumer (the failure stage's select) and is not
        # cut; the torques and C qd feed the physics' solves and are
        ctrl_new, torques, coriolis = controls(p, state.control, sensed, err, ref, qd_m, c)
        torques, coriolis = c((torques, coriolis))
    with scope("actuate"):
        applied, actuator_memory = actuate(p, state, tuple(tq.total for tq in torques), k)
    with scope("physics"):
        q_new, qd_new, ball_new, f_hand = physics(p, state.q, state.qd, state.ball, applied, t,
                                                  sensed if p.sensors is None else None,
                                                  coriolis, c)
    memory = tuple(hardware.HardwareState(sensor_memory[i], actuator_memory[i]) for i in PAIR)
    with scope("check_failure"):
        new, margin = check_failure(p, state, (q_new, qd_new, ball_new, ctrl_new, memory),
                                    truth[0], t, c)
    new = new._replace(reference=ref.q_next)
    with scope("log_row"):
        row = log_row(p, state, new, ref, sensed, err, x_ref, xd_ref, ctrl_new, torques, f_hand,
                      t, margin, applied, q_m, qd_m, truth)
    return new, row_cls(**row)
