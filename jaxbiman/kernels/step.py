"""One control step of both arms and the ball on tuples of scalars: the fast counterpart of the
reference step in :mod:`jaxbiman.simulate` (``reference_step``), operation for operation.

Stages (each passes named tuples, arms on the outer index 0 = left, 1 = right):

1. :func:`references` -- task reference, eqs. (9), (13), and the joint reference step,
   eqs. (11)-(12) (equals ``trajectory.task_reference`` and ``trajectory.joint_reference_step``);
2. :func:`sensing` -- kinematics, Jacobian, M, G at the measured q and the errors, eqs. (16),
   (19) (equals ``robot.arm_terms`` and ``control.errors``);
3. :func:`controls` -- C qd* by polarisation, adaptation, torques, eqs. (14)-(35) (equals
   ``adaptation.update`` and ``control.step``);
4. :func:`physics` -- held torques over ``substeps`` semi-implicit Euler steps of the arms and
   the ball, eqs. (1)-(6), (24)-(25), (29)-(31) (equals the engine's physics step);
5. :func:`failure` -- drop and instability checks and freezing;
6. :func:`log_row` / :func:`metrics_update` -- the log row, or its fold into the streaming
   metrics (equals ``metrics.update``).

The state is :class:`State`: the engine's ``SimState`` with every array split into tuples
(``to_state``/``from_state`` convert at the scan's boundary).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from .. import metrics, trajectory
from . import arm as K
from .tuples import (
    add,
    cho_solve,
    cholesky,
    dot,
    identity,
    matvec,
    merge,
    rot,
    scale,
    split,
    sub,
    where,
)
from .xla import advance, cut, token

__all__ = ["Prepared", "State", "prepare", "to_state", "from_state", "references", "sensing",
           "controls", "physics", "failure", "control_step", "metrics_update"]

ARMS = (0, 1)


class Prepared(NamedTuple):
    """Everything constant over a rollout, in tuple form (computed once, outside the scan)."""

    arm: K.ArmConstants
    bases: tuple  # 2 x (3,) m
    p0: tuple  # 2 x (3,) hand start, base frames
    x0: tuple  # 2 x (3,) hand start, world
    R0: tuple  # 2 x rotation (columns)
    axis: tuple  # (3,) grasp axis
    dt: object  # control period, s
    kappa: object
    margin: tuple  # (n,)
    task: object  # AdaptiveLaw with tuple leaves (static form kept)
    joint: object
    margin_space: str
    right_reference: str  # Controller.right_reference
    R_rel: tuple  # R0_L^T R0_R (columns): the right hand's start orientation seen from the left
    ball: object  # Ball with scalar leaves
    vib: object
    push: object  # Push with tuple leaves
    max_joint_speed: object
    max_position_error: object
    traj: object  # MinimumJerk (scalars; profile static)
    substeps: int


def _law(law):
    return law.__class__(q_force=split(law.q_force), q_stiffness=split(law.q_stiffness),
                         q_damping=split(law.q_damping), a=law.a, b=law.b,
                         mask=split(law.mask), form=law.form, product=law.product)


def prepare(sc, bases, p0, x0, R0, axis) -> Prepared:
    """Tuple-form constants of scenario ``sc`` and the engine's setup arrays (bases (2, 3),
    p0 (2, 3), x0 (2, 3), R0 (2, 3, 3), axis (3,))."""
    dtype = jnp.result_type(sc.q0)
    cast = lambda tree: jax.tree_util.tree_map(lambda x: jnp.asarray(x).astype(dtype), tree)
    c = sc.controller
    cols = lambda R: tuple(split(jnp.asarray(R)[:, i]) for i in range(3))
    push = cast(sc.push)
    return Prepared(
        arm=K.constants(sc.arm, dtype), bases=split(bases), p0=split(p0), x0=split(x0),
        R0=tuple(cols(R0[i]) for i in ARMS), axis=split(axis),
        dt=jnp.asarray(sc.control_dt).astype(dtype), kappa=jnp.asarray(c.kappa).astype(dtype),
        margin=split(jnp.asarray(c.margin).astype(dtype)), task=_law(cast(c.task)),
        joint=_law(cast(c.joint)), margin_space=c.margin_space,
        right_reference=c.right_reference, R_rel=cols(jnp.asarray(R0[0]).T @ R0[1]),
        ball=cast(sc.ball),
        vib=cast(sc.vibration),
        push=push.__class__(amplitude=push.amplitude, frequency=push.frequency,
                            direction=split(push.direction), joint_mask=split(push.joint_mask),
                            point=push.point),
        max_joint_speed=jnp.asarray(sc.limits.max_joint_speed).astype(dtype),
        max_position_error=jnp.asarray(sc.limits.max_position_error).astype(dtype),
        traj=cast(sc.trajectory), substeps=sc.substeps)


class State(NamedTuple):
    """The engine's SimState with arrays split into tuples (same fields, same meaning)."""

    q: tuple
    qd: tuple
    ball: tuple  # (position (3,), velocity (3,))
    control: tuple  # per arm ((F, K, D) task, (F, K, D) joint)
    reference: tuple
    alive: object
    failure: object
    failure_time: object
    token: object  # loop-carried predicate of the fusion cuts (kernels.xla.token)


def to_state(s) -> State:
    """Split a ``SimState`` (arrays) into :class:`State`."""
    ctrl = tuple(
        tuple((split(law.force[i]), split(law.stiffness[i]), split(law.damping[i]))
              for law in (s.control.task, s.control.joint))
        for i in ARMS)
    return State(split(s.q), split(s.qd), (split(s.ball.position), split(s.ball.velocity)),
                 ctrl, split(s.reference), s.alive, s.failure, s.failure_time, token())


def from_state(st: State, like):
    """Merge :class:`State` back into a ``SimState`` shaped like ``like``."""
    ctrl = like.control

    def law(j, old):
        return old.__class__(*(merge(tuple(st.control[i][j][f] for i in ARMS))
                               for f in range(3)))

    control_state = ctrl.__class__(law(0, ctrl.task), law(1, ctrl.joint))
    ball = like.ball.__class__(merge(st.ball[0]), merge(st.ball[1]))
    return like.__class__(merge(st.q), merge(st.qd), ball, control_state, merge(st.reference),
                          st.alive, st.failure, st.failure_time)


# --------------------------------------------------------------------------- stage 1


class Reference(NamedTuple):
    x: tuple  # 2 x (3,) task reference position, world
    xd: tuple  # 2 x (6,) task reference twist
    q: tuple  # 2 x (n,) joint reference
    qd: tuple
    qdd: tuple
    q_next: tuple  # 2 x (n,) q* predicted for the next step


def _task_path(traj, t):
    """Displacement (3,), velocity, acceleration of the path at t; equals
    ``trajectory.task_reference`` with a zero start."""
    s, ds, dds = trajectory.phase(traj, t)
    G, dG, ddG = trajectory.minimum_jerk(s)  # eq. (7)
    disp = split(traj.displacement)
    p = tuple(d * G for d in disp)
    v = tuple(d * dG * ds for d in disp)  # eq. (10)
    a = tuple(d * (ddG * ds**2 + dG * dds) for d in disp)
    return p, v, a


def _jt(J, wrench):
    """J^T w for J given as columns (v_j, omega_j) and w = (force (3,), moment (3,))."""
    return tuple(dot(v, wrench[:3]) + dot(w, wrench[3:]) for v, w in J)


def _jv(J, qd):
    """J qd (6,) for J given as columns."""
    lin = scale(qd[0], J[0][0])
    ang = scale(qd[0], J[0][1])
    for j in range(1, len(J)):
        lin, ang = add(lin, scale(qd[j], J[j][0])), add(ang, scale(qd[j], J[j][1]))
    return lin + ang


def _joint_reference(p: Prepared, i, q_pred, path, t, c):
    """Joint reference of arm i; equals ``trajectory.joint_reference_step`` (identity base
    rotation). ``c`` is the fusion cut."""
    p_ref, v, a = path
    ch = K.chain(p.arm, q_pred, c)
    J = K.ee_jacobian(ch)
    p_ee, R_ee = ch.origins[-1], ch.rotations[-1]
    zeros = (jnp.zeros_like(t),) * 3
    pose_err = sub(add(p.p0[i], p_ref), p_ee) + tuple(-e for e in K.rotation_error(R_ee,
                                                                                  p.R0[i]))
    n = p.arm.n
    JtJ = tuple(tuple(dot(J[r][0], J[c][0]) + dot(J[r][1], J[c][1]) for c in range(n))
                for r in range(n))
    factor = c(cholesky(c(JtJ)))
    solve = lambda x: cho_solve(factor, _jt(J, x), c)
    q = add(q_pred, solve(pose_err))  # Newton correction of the drift
    qd = solve(v + zeros)  # eq. (11)
    qdd = solve(sub(a + zeros, K.jacobian_rate_times(ch, qd)))  # eq. (12)
    q_next = add(q, add(scale(p.dt, qd), scale(0.5 * p.dt**2, qdd)))
    return q, qd, qdd, q_next


def references(p: Prepared, reference, t, c=identity) -> Reference:
    """Stage 1: the hands' task references and each arm's joint reference step at time t."""
    path = _task_path(p.traj, t)
    zero3 = (jnp.zeros_like(t),) * 3
    x = tuple(add(p.x0[i], path[0]) for i in ARMS)
    xd = tuple(path[1] + zero3 for _ in ARMS)
    joint = [_joint_reference(p, i, reference[i], path, t, c) for i in ARMS]
    return Reference(x, xd, *(tuple(j[f] for j in joint) for f in range(4)))


# --------------------------------------------------------------------------- stage 2


class Sensed(NamedTuple):
    chain: tuple  # per arm K.Chain
    links: tuple  # per arm K.Links
    J: tuple  # per arm n columns
    M: tuple  # per arm rows
    G: tuple
    x: tuple  # hand positions, world
    R: tuple  # hand rotations (columns)
    xd: tuple  # hand twists (6,)


def _kinematics(p: Prepared, i, q, c):
    ch = K.chain(p.arm, q, c)
    links = K.link_inertias(p.arm, ch, c)
    M, G = K.mass_and_gravity(p.arm, ch, links, c)
    return ch, links, K.ee_jacobian(ch), M, G


def sensing(p: Prepared, q, qd, c=identity) -> Sensed:
    """Stage 2: kinematics and dynamics terms of both arms at the measured state."""
    kin = [_kinematics(p, i, q[i], c) for i in ARMS]
    ch, links, J, M, G = (tuple(k[f] for k in kin) for f in range(5))
    x = tuple(add(p.bases[i], ch[i].origins[-1]) for i in ARMS)
    R = tuple(ch[i].rotations[-1] for i in ARMS)
    xd = tuple(_jv(J[i], qd[i]) for i in ARMS)
    return Sensed(ch, links, J, M, G, x, R, xd)


class Errors(NamedTuple):
    e: tuple
    ed: tuple
    eps: tuple
    e_x: tuple
    ed_x: tuple
    eps_x: tuple


def errors(kappa, q, qd, q_ref, qd_ref, x, R, xd, x_ref, R_ref, xd_ref) -> Errors:
    """Eqs. (16), (19) for one arm; equals ``control.errors``."""
    e = sub(q, q_ref)  # eq. (16)
    ed = sub(qd, qd_ref)
    e_x = sub(x, x_ref) + K.rotation_error(R, R_ref)  # eq. (19)
    ed_x = sub(xd, xd_ref)
    return Errors(e, ed, add(ed, scale(kappa, e)), e_x, ed_x, add(ed_x, scale(kappa, e_x)))


# --------------------------------------------------------------------------- stage 3


def adapt(law, state, e, ed, eps, dt):
    """Eqs. (17)/(20)/(32) on tuples; equals ``adaptation.update``. state = (F, K, D)."""
    if law.form == "per_step":
        h = 1.0
    elif law.form == "continuous":
        h = dt
    else:
        raise ValueError(f"AdaptiveLaw.form must be 'per_step' or 'continuous', got {law.form!r}")
    F, Ks, Ds = state
    gamma = law.a / (1.0 + law.b * dot(eps, eps))  # eq. (18)
    n = len(eps)
    force, stiff, damp = [], [], []
    for r in range(n):
        g = law.mask[r]
        denom = 1.0 + h * gamma * g
        force.append((F[r] + h * g * law.q_force[r] * eps[r]) / denom)
        gk, gd = g * law.q_stiffness[r], g * law.q_damping[r]
        drives = range(n) if law.product == "outer" else (r,)  # 'diagonal': K, D stay diagonal
        stiff.append(tuple((Ks[r][c] + h * (gk * (eps[r] * e[c]))) / denom if c in drives
                           else Ks[r][c] / denom for c in range(n)))
        damp.append(tuple((Ds[r][c] + h * (gd * (eps[r] * ed[c]))) / denom if c in drives
                          else Ds[r][c] / denom for c in range(n)))
    return tuple(force), tuple(stiff), tuple(damp)


def feedback(state, e, ed):
    """-F - K e - D ed; equals ``adaptation.feedback``."""
    F, Ks, Ds = state
    return tuple(-F[r] - dot(Ks[r], e) - dot(Ds[r], ed) for r in range(len(F)))


class Torques(NamedTuple):
    total: tuple
    basic: tuple
    task: tuple
    joint: tuple


def controls(p: Prepared, ctrl, sensed: Sensed, err, ref: Reference, qd, c=identity):
    """Stage 3: C qd* by polarisation, both laws and the torques of both arms; also returns
    h(qd) = C qd for the physics. Equals ``control.step`` per arm."""
    new_ctrl, torques, coriolis = [], [], []
    for i in ARMS:
        ch, links = sensed.chain[i], sensed.links[i]
        h_sum = K.velocity_product(ch, links, add(qd[i], ref.qd[i]), c)
        h_qd = K.velocity_product(ch, links, qd[i], c)
        h_ref = K.velocity_product(ch, links, ref.qd[i], c)
        coriolis_ref = tuple(0.5 * (a - b - c) for a, b, c in zip(h_sum, h_qd, h_ref,
                                                                  strict=True))
        E = err[i]
        task = adapt(p.task, ctrl[i][0], E.e_x, E.ed_x, E.eps_x, p.dt)  # eq. (20)
        joint = adapt(p.joint, ctrl[i][1], E.e, E.ed, E.eps, p.dt)  # eq. (32)
        J = sensed.J[i]
        if p.margin_space == "joint":
            margin = tuple(m * e for m, e in zip(p.margin, E.eps, strict=True))
        elif p.margin_space == "task":
            margin = _jt(J, tuple(m * e for m, e in zip(p.margin, E.eps_x, strict=True)))
        else:
            raise ValueError(f"Controller.margin_space must be 'joint' or 'task', got "
                             f"{p.margin_space!r}")
        Mq = matvec(sensed.M[i], ref.qdd[i])
        basic = tuple(a + b + c - d for a, b, c, d in zip(Mq, coriolis_ref, sensed.G[i], margin,
                                                          strict=True))  # eq. (14)
        tau_x = _jt(J, feedback(task, E.e_x, E.ed_x))  # eqs. (21)-(22)
        tau_j = tuple(m * f for m, f in zip(p.joint.mask, feedback(joint, E.e, E.ed),
                                            strict=True))  # eqs. (15), (33)
        total = tuple(a + b + c for a, b, c in zip(basic, tau_x, tau_j, strict=True))
        new_ctrl.append((task, joint))
        torques.append(Torques(total, basic, tau_x, tau_j))
        coriolis.append(h_qd)
    return tuple(new_ctrl), tuple(torques), tuple(coriolis)


# --------------------------------------------------------------------------- stage 4


def _physics_step(p: Prepared, q, qd, ball, tau_u, t, h, kin=None, coriolis=None, c=identity):
    """One semi-implicit Euler step of both arms and the ball; equals the engine's reference
    physics step. ``kin`` (per arm: chain, links, J, M, G) and ``coriolis`` (per arm C qd)
    when the controller computed them at the same state."""
    if kin is None:
        kin = [_kinematics(p, i, q[i], c) for i in ARMS]
    pos, vel = ball
    x = [add(p.bases[i], kin[i][0].origins[-1]) for i in ARMS]
    v = [_jv(kin[i][2], qd[i])[:3] for i in ARMS]
    b = p.ball
    # eqs. (1)-(3), (5) (payload.hand_forces)
    f_left = sub(scale(-b.stiffness, sub(x[0], sub(pos, scale(b.natural_length, p.axis)))),
                 scale(b.damping, sub(v[0], vel)))
    f_right = sub(scale(-b.stiffness, sub(x[1], add(pos, scale(b.natural_length, p.axis)))),
                  scale(b.damping, sub(v[1], vel)))
    acc = tuple(-(fl + fr) / b.mass for fl, fr in zip(f_left, f_right, strict=True))
    y = p.vib.amplitude * jnp.sin(2 * jnp.pi * p.vib.frequency * t)  # eq. (24)
    vib = (scale(jnp.minimum(y, 0.0), p.axis), scale(jnp.maximum(y, 0.0), p.axis))  # eq. (25)
    f_hand = (add(f_left, vib[0]), add(f_right, vib[1]))
    wrench = scale(p.push.amplitude * jnp.sin(2 * jnp.pi * p.push.frequency * t),
                   p.push.direction)  # eq. (29)
    q_new, qd_new = [], []
    for i in ARMS:
        ch, _, J, M, G = kin[i]
        tau_hand = tuple(dot(col[0], f_hand[i]) for col in J)  # J^T F
        j_push = K.point_jacobian(ch, ch.origins[2], 2) if p.push.point == "elbow" else J
        tau_ext = tuple(m * t_ for m, t_ in zip(p.push.joint_mask, _jt(j_push, wrench),
                                                strict=True))  # eq. (30)
        if coriolis is not None:
            cq = coriolis[i]
        else:
            cq = K.velocity_product(ch, kin[i][1], qd[i], c)
        fr = K.friction(p.arm, qd[i])
        rhs = tuple(a + b_ + e - f - g - r for a, b_, e, f, g, r in
                    zip(tau_u[i], tau_hand, tau_ext, cq, G, fr, strict=True))  # eq. (6)
        factor, rhs = c((cholesky(M), rhs))
        qdd = cho_solve(factor, rhs, c)
        qd_i = add(qd[i], scale(h, qdd))
        qd_new.append(qd_i)
        q_new.append(add(q[i], scale(h, qd_i)))
    bv = add(vel, scale(h, acc))
    return tuple(q_new), tuple(qd_new), (add(pos, scale(h, bv)), bv), f_hand


def physics(p: Prepared, q, qd, ball, tau_u, t, sensed: Sensed, coriolis, c=identity):
    """Stage 4: ``substeps`` physics steps under the held torques; the first reuses the
    controller's kinematics. Returns (q, qd, ball) after the period and the hand forces of
    the first substep."""
    h = p.dt / p.substeps
    kin = [(sensed.chain[i], sensed.links[i], sensed.J[i], sensed.M[i], sensed.G[i])
           for i in ARMS]
    q, qd, ball, f_hand = _physics_step(p, q, qd, ball, tau_u, t, h, kin, coriolis, c)
    if p.substeps > 1:
        def sub_step(carry, j):
            return _physics_step(p, *carry, tau_u, t + j * h, h, c=c)[:3], None

        steps = jnp.arange(1, p.substeps, dtype=jnp.result_type(h))
        (q, qd, ball), _ = jax.lax.scan(sub_step, (q, qd, ball), steps)
    return q, qd, ball, f_hand


# --------------------------------------------------------------------------- stage 5

DROPPED, UNSTABLE = 1, 2  # codes of metrics.FAILURE_NAMES


def _norm(v):
    return jnp.sqrt(dot(v, v))


def _all_finite(values):
    out = None
    for x in values:
        f = jnp.isfinite(x)
        out = f if out is None else out & f
    return out


def _flat(t):
    if isinstance(t, (tuple, list)):
        return [x for e in t for x in _flat(e)]
    return [t]


def failure(p: Prepared, state: State, candidate, err, t, c=identity):
    """Stage 5: checks after the physics of the period, then freezing. ``candidate`` is
    (q, qd, ball, control) after the period. Returns the new :class:`State` (its reference
    set by the caller)."""
    q_new, qd_new, ball_new, _ = candidate
    x_new = [add(p.bases[i], K.chain(p.arm, q_new[i], c).origins[-1]) for i in ARMS]
    distance_new = _norm(sub(x_new[1], x_new[0]))
    finite = _all_finite(_flat((q_new, qd_new, ball_new)))
    speed = jnp.max(jnp.stack([jnp.abs(x) for x in _flat(qd_new)]))
    pos_err = jnp.maximum(_norm(err[0].e_x[:3]), _norm(err[1].e_x[:3]))
    unstable = (~finite) | (speed > p.max_joint_speed)
    unstable |= pos_err > p.max_position_error
    dropped = distance_new >= 2 * p.ball.radius
    failed_now = state.alive & (unstable | dropped)
    code = jnp.where(unstable, UNSTABLE, DROPPED).astype(jnp.int32)
    accept = state.alive & ~unstable  # the last state within the limits (as the reference)
    old = (state.q, state.qd, state.ball, state.control)
    alive = state.alive & ~(unstable | dropped)
    # materialise the flags and the candidate once: each is consumed by every state scalar
    accept, alive, failed_now, code, candidate = c(
        (accept, alive, failed_now, code, candidate))
    kept = where(accept, candidate, old)
    return State(*kept, reference=None, alive=alive,
                 failure=jnp.where(failed_now, code, state.failure),
                 failure_time=jnp.where(failed_now, t + p.dt, state.failure_time),
                 token=advance(state.token))


# --------------------------------------------------------------------------- the step


class Row(NamedTuple):
    """One log row in tuple form (fields of the engine's ``Log``)."""

    t: object
    dt: object
    q: tuple
    q_ref: tuple
    qd: tuple
    qd_ref: tuple
    x: tuple
    x_ref: tuple
    xd: tuple
    xd_ref: tuple
    e_x: tuple
    eps_x: tuple
    eps: tuple
    force: tuple
    stiffness_diag: tuple
    damping_diag: tuple
    joint_force: tuple
    joint_stiffness_diag: tuple
    joint_damping_diag: tuple
    tau: tuple
    tau_basic: tuple
    tau_task: tuple
    tau_joint: tuple
    hand_force: tuple
    hand_distance: object
    ball_position: tuple
    alive: object
    failure: object


def control_step(p: Prepared, state: State, k):
    """Control period k (float): references, sensing, control, physics, failure, log row.
    Returns ``(new_state, row)``; equals ``simulate.reference_step``."""
    t = k * p.dt
    c = lambda values: cut(values, state.token)
    # the reference is cut on its own: it stays unbatched when only the disturbances are swept
    ref = c(references(p, state.reference, t, c))
    sensed = sensing(p, state.q, state.qd, c)
    R_ref = p.R0
    if p.right_reference == "measured":  # eq. (13) from the measured left hand
        offset = sub(p.x0[1], p.x0[0])
        ref = ref._replace(x=(ref.x[0], add(sensed.x[0], offset)), xd=(ref.xd[0], sensed.xd[0]))
        R_ref = (R_ref[0], tuple(rot(sensed.R[0], col) for col in p.R_rel))
    err = tuple(errors(p.kappa, state.q[i], state.qd[i], ref.q[i], ref.qd[i], sensed.x[i],
                       sensed.R[i], sensed.xd[i], ref.x[i], R_ref[i], ref.xd[i]) for i in ARMS)
    sensed, err = c((sensed, err))
    ctrl_new, torques, coriolis = c(controls(p, state.control, sensed, err, ref, state.qd, c))
    tau_u = tuple(tq.total for tq in torques)
    q_new, qd_new, ball_new, f_hand = physics(p, state.q, state.qd, state.ball, tau_u, t,
                                              sensed, coriolis, c)
    new = failure(p, state, (q_new, qd_new, ball_new, ctrl_new), err, t, c)
    new = new._replace(reference=ref.q_next)
    diag = lambda A: tuple(A[r][r] for r in range(len(A)))
    row = Row(
        t=t, dt=p.dt, q=state.q, q_ref=ref.q, qd=state.qd, qd_ref=ref.qd, x=sensed.x,
        x_ref=ref.x, xd=sensed.xd, xd_ref=ref.xd,
        e_x=tuple(e.e_x for e in err), eps_x=tuple(e.eps_x for e in err),
        eps=tuple(e.eps for e in err),
        force=tuple(c[0][0] for c in ctrl_new),
        stiffness_diag=tuple(diag(c[0][1]) for c in ctrl_new),
        damping_diag=tuple(diag(c[0][2]) for c in ctrl_new),
        joint_force=tuple(c[1][0] for c in ctrl_new),
        joint_stiffness_diag=tuple(diag(c[1][1]) for c in ctrl_new),
        joint_damping_diag=tuple(diag(c[1][2]) for c in ctrl_new),
        tau=tau_u, tau_basic=tuple(tq.basic for tq in torques),
        tau_task=tuple(tq.task for tq in torques), tau_joint=tuple(tq.joint for tq in torques),
        hand_force=f_hand, hand_distance=_norm(sub(sensed.x[1], sensed.x[0])),
        ball_position=state.ball[0], alive=state.alive, failure=new.failure)
    return new, row


# --------------------------------------------------------------------------- metrics


def metrics_init(acc):
    """Split a ``metrics.Accumulator`` (arrays) into tuples."""
    return acc.__class__(*(split(x) for x in acc))


def metrics_final(acc_t, like):
    """Merge a tuple accumulator back into ``like``'s array form."""
    return like.__class__(*(merge(x) for x in acc_t))


def _max_abs(values):
    out = None
    for x in values:
        out = jnp.abs(x) if out is None else jnp.maximum(out, jnp.abs(x))
    return out


def metrics_update(acc, row: Row):
    """Fold one row into a tuple-form ``metrics.Accumulator``; equals ``metrics.update``."""
    live = row.alive
    w = live.astype(jnp.result_type(row.dt))
    eps2 = tuple(dot(e, e) for e in row.eps_x)
    pos2 = tuple(dot(e[:3], e[:3]) for e in row.e_x)
    rot2 = tuple(dot(e[3:], e[3:]) for e in row.e_x)
    eps, pos = (tuple(metrics.safe_sqrt(x) for x in t) for t in (eps2, pos2))
    absd = lambda t: tuple(tuple(jnp.abs(x) for x in arm) for arm in t)
    k, d, f = absd(row.stiffness_diag), absd(row.damping_diag), absd(row.force)

    def keep_max(old, new):
        if isinstance(old, tuple):
            return tuple(keep_max(o, n) for o, n in zip(old, new, strict=True))
        return jnp.where(live, jnp.maximum(old, new), old)

    def acc_sum(old, new):
        if isinstance(old, tuple):
            return tuple(acc_sum(o, n) for o, n in zip(old, new, strict=True))
        return old + w * new

    sq = lambda v: dot(v, v)
    tau2 = tuple(sq(t) for t in row.tau)
    tau_a2 = tuple(sq(add(a, b)) for a, b in zip(row.tau_task, row.tau_joint, strict=True))
    first_failure = (acc.failure == 0) & (row.failure != 0)
    return acc.__class__(
        count=acc.count + w,
        time=acc.time + w * row.dt,
        sum_eps2=acc_sum(acc.sum_eps2, eps2),
        max_eps=keep_max(acc.max_eps, eps),
        sum_pos2=acc_sum(acc.sum_pos2, pos2),
        max_pos=keep_max(acc.max_pos, pos),
        sum_rot2=acc_sum(acc.sum_rot2, rot2),
        peak_k=keep_max(acc.peak_k, k),
        sum_k=acc_sum(acc.sum_k, k),
        peak_d=keep_max(acc.peak_d, d),
        sum_d=acc_sum(acc.sum_d, d),
        peak_f=keep_max(acc.peak_f, f),
        sum_f=acc_sum(acc.sum_f, f),
        peak_kj=keep_max(acc.peak_kj, absd(row.joint_stiffness_diag)),
        peak_dj=keep_max(acc.peak_dj, absd(row.joint_damping_diag)),
        effort=tuple(e + w * row.dt * t2 for e, t2 in zip(acc.effort, tau2, strict=True)),
        adaptive_effort=tuple(e + w * row.dt * t2 for e, t2 in zip(acc.adaptive_effort, tau_a2,
                                                                   strict=True)),
        max_distance=keep_max(acc.max_distance, row.hand_distance),
        max_speed=keep_max(acc.max_speed, _max_abs(x for arm in row.qd for x in arm)),
        failure=jnp.where(first_failure, row.failure, acc.failure),
        failure_time=jnp.where(first_failure, row.t + row.dt, acc.failure_time),
    )


def row_to_log(row: Row, log_cls):
    """Merge a tuple row into the engine's ``Log`` row (arrays)."""
    return log_cls(*(merge(x) for x in row))
