"""Reference trajectories: the minimum-jerk profile, eq. (7), the hands' task references,
eqs. (8)-(10), (13), and joint references integrated from J^-1 Xdot*, eqs. (11)-(12).

Eq. (7) uses s = 2t/T, so the quintic completes its move at t = T/2 and diverges after
(PAPER_NOTES 1). ``profile`` makes the reading explicit:

* ``'out_and_back'`` (default): s rises 0 -> 1 over [0, T/2] and falls back over [T/2, T];
* ``'move_and_hold'``: s rises over [0, T/2] and is held at 1;
* ``'full_period'``: s = t/T, one move over the whole period.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..arms import robot
from ..core.algebra import dot, from_rows, gram, mtv, mv
from ..core.fields import choice, param
from ..core.linalg import cho_solve, cholesky

__all__ = [
    "MinimumJerk",
    "Redundancy",
    "check_joints",
    "redundant_solvers",
    "jacobian_rate",
    "JointReference",
    "PROFILES",
    "minimum_jerk",
    "phase",
    "task_reference",
    "joint_reference",
    "joint_reference_step",
    "resolved_rates",
]

PROFILES = ("out_and_back", "move_and_hold", "full_period")


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class MinimumJerk:
    """The leading hand's path: start pose plus ``displacement * G(s(t))``, eqs. (7)-(9).

    Attributes:
        duration: () period T, s (paper: 4.8).
        displacement: (3,) y*(T) - y*(0) in the world frame, m (paper: -0.2 m along y).
        profile: static, one of :data:`PROFILES`.
    """

    duration: jax.Array = param(4.8, unit="s", low=0.0, low_open=True)
    displacement: jax.Array = param(unit="m per axis", low=-10.0, high=10.0, low_open=True,
                                    high_open=True, shape=(3,),
                                    factory=lambda: jnp.array([0.0, -0.2, 0.0]))
    profile: str = choice("out_and_back", PROFILES)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Redundancy:
    """How an arm with more joints than the task's 6 resolves eqs. (11)-(12); idle for n = 6.

    The rates are the gradient-projection solution (Liegeois 1977; Nakamura, *Advanced
    Robotics: Redundancy and Optimization*, 1991) with a damped pseudo-inverse for the task::

        J# = J^T (J J^T + damping^2 I)^-1,   N = I - J^T (J J^T)^-1 J,
        qd* = J# Xd* + N gain (q0 - q*),     qdd* = d/dt qd*  (q* moving at qd*),

    so the hand follows the path while the self-motion pulls the joints back towards the start
    posture q0 (the minimum of gain |q - q0|^2 / 2). ``N`` is the orthogonal projector onto the
    null space of J (J N = 0 at any damping; it needs J of rank 6), so that pull never moves the
    hand. The damping acts on the task term only: J J# Xd* falls short of Xd*, and the step's
    Newton correction puts fkine(q*) back on the path, so with damping > 0 q* moves faster than
    qd*. ``damping = 0`` is the Moore-Penrose pseudo-inverse. qdd* is the exact time derivative
    of qd*, the rates of J# and N included (:func:`redundant_solvers`). For n = 6 both engines
    use the paper's J^-1 (N = 0), unchanged.

    Attributes:
        gain: () posture gain, 1/s.
        damping: () damping of the pseudo-inverse, in the units of J (m for the linear rows).
    """

    gain: jax.Array = param(1.0, unit="1/s", low=0.0)
    damping: jax.Array = param(0.0, unit="m", low=0.0)


def check_joints(n: int) -> None:
    """Refuse an arm that cannot follow a 6-D hand pose (n < 6), at trace time."""
    if n < 6:
        raise ValueError(f"the joint reference of eqs. (11)-(12) needs an arm with at least 6 "
                         f"joints to follow a 6-D hand pose, got n = {n}")


def jacobian_rate(J, qd):
    """Jdot (6, n), as nested lists of rows, of a revolute chain's geometric Jacobian J (6, n)
    (rows [v; omega], columns (z_i x (p - o_i), z_i)) at joint rates qd (n,) rad/s, from J
    alone, in either engine's algebra. Column i::

        Jdot_i = (W_i x Jv_i + z_i x V_i,  W_i x z_i),
        W_i = sum_{j <= i} qd_j z_j,   V_i = sum_{j > i} qd_j Jv_j,

    W_i the angular velocity of link i and V_i the hand velocity the later joints give."""
    n = len(qd)
    lin = [tuple(J[r][i] for r in range(3)) for i in range(n)]
    axis = [tuple(J[r][i] for r in range(3, 6)) for i in range(n)]
    cross = lambda a, b: (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2],
                          a[0] * b[1] - a[1] * b[0])
    add = lambda a, b: tuple(x + y for x, y in zip(a, b, strict=True))
    scale = lambda s, a: tuple(s * x for x in a)
    later = [None] * n
    later[-1] = (0.0 * qd[0],) * 3
    for i in reversed(range(n - 1)):
        later[i] = add(later[i + 1], scale(qd[i + 1], lin[i + 1]))
    cols, w = [], (0.0 * qd[0],) * 3
    for i in range(n):
        w = add(w, scale(qd[i], axis[i]))
        cols.append(add(cross(w, lin[i]), cross(axis[i], later[i])) + cross(w, axis[i]))
    return [[cols[i][r] for i in range(n)] for r in range(6)]


def jacobian_inverse(J, gram_factor, redundancy: Redundancy):
    """``(solve, rates)`` of the joint reference step, in either engine's algebra: for n = 6,
    ``solve(x) = J^-1 x`` through the normal equations J^T J (SPD; cond(J) ~ 8 on the path)
    and ``rates`` None; for n > 6, :func:`redundant_solvers`' J# and rates. ``J``: (6, n);
    ``gram_factor`` as for :func:`redundant_solvers` (the engine's SPD factorisation)."""
    if len(J[0]) == 6:
        normal = gram_factor(gram(J))  # J^T J
        return (lambda x: normal(mtv(J, x))), None
    return redundant_solvers(J, gram_factor, redundancy)


def redundant_solvers(J, gram_factor, redundancy: Redundancy):
    """``(solve, rates)`` of :class:`Redundancy` for an arm with n > 6, in either engine's
    algebra: ``solve(x) = J# x`` (6,) -> (n,), and ``rates(xd, xdd, e)`` -> ``(qd*, qdd*)``
    (n,) for the task rates xd, xdd (6,) and the posture gap e = q0 - q* (n,) rad.

    With y = (J J^T + lambda^2 I)^-1 xd, w = (J J^T)^-1 J e, J+ = J^T (J J^T)^-1,
    u = qd* + Jdot^T w and Jdot that of :func:`jacobian_rate` at qd*::

        qd*  = J^T y + gain (e - J^T w)                                          eq. (11)
        qdd* = Jdot^T y + J# (xdd - Jdot J^T y - J Jdot^T y)                     eq. (12)
               - gain u + J+ (gain J u - Jdot (qd* - J^T y))

    the time derivatives of J# xd = J^T y and of N gain e, with q* moving at qd*.

    Args:
        J: (6, n) Jacobian at q* (a Vec of rows or a (6, n) array).
        gram_factor: ``A -> (b -> A^-1 b)`` for an SPD matrix ``A`` in J's layout:
            factorises A once, and the returned solver is used for every solve of the step
            (the engine's, with its fusion cuts).
    """
    gram0 = [[dot(J[r], J[c]) for c in range(6)] for r in range(6)]
    lam2 = redundancy.damping**2
    task_inv = gram_factor(from_rows([[g + lam2 if r == c else g for c, g in enumerate(row)]
                                      for r, row in enumerate(gram0)], J))  # (J J^T + l^2 I)^-1
    null_inv = gram_factor(from_rows(gram0, J))  # (J J^T)^-1, for the exact projector N
    solve = lambda x: mtv(J, task_inv(x))  # J# x
    k = redundancy.gain

    def rates(xd, xdd, e):
        y = task_inv(xd)
        task = mtv(J, y)
        w = null_inv(mv(J, e))
        null = k * (e - mtv(J, w))  # N gain e
        qd = task + null
        Jdot = from_rows(jacobian_rate(J, qd), J)
        u = qd + mtv(Jdot, w)
        Jdot_y = mtv(Jdot, y)
        task_rate = Jdot_y + solve(xdd - mv(Jdot, task) - mv(J, Jdot_y))
        null_rate = mtv(J, null_inv(k * mv(J, u) - mv(Jdot, null))) - k * u
        return qd, task_rate + null_rate

    return solve, rates


def minimum_jerk(s):
    """Quintic G(s) = 10 s^3 - 15 s^4 + 6 s^5 and its first two derivatives in s, eq. (7)."""
    G = s**3 * (10 - 15 * s + 6 * s**2)
    dG = 30 * s**2 * (1 - s) ** 2
    ddG = 60 * s * (1 - s) * (1 - 2 * s)
    return G, dG, ddG


def phase(traj: MinimumJerk, t):
    """Phase s(t) and its time derivatives (s, ds/dt 1/s, d2s/dt2 1/s^2) for the profile."""
    T = traj.duration
    zero = jnp.zeros_like(t * T)
    if traj.profile == "full_period":
        inside = (t >= 0) & (t <= T)
        return jnp.clip(t / T, 0.0, 1.0), jnp.where(inside, 1.0 / T, zero), zero
    rate = 2.0 / T
    if traj.profile == "move_and_hold":
        inside = (t >= 0) & (t <= T / 2)
        return jnp.clip(rate * t, 0.0, 1.0), jnp.where(inside, rate, zero), zero
    if traj.profile == "out_and_back":
        s = jnp.where(t <= T / 2, rate * t, 2.0 - rate * t)
        ds = jnp.where(t <= T / 2, rate, -rate)
        inside = (t >= 0) & (t <= T)
        return jnp.clip(s, 0.0, 1.0), jnp.where(inside, ds, zero), zero
    raise ValueError(f"MinimumJerk.profile must be one of {PROFILES}, got {traj.profile!r}")


def task_reference(traj: MinimumJerk, start, t):
    """Reference position (3,) m, velocity (3,) m/s and acceleration (3,) m/s^2 at time t s.

    ``start`` is the hand's initial position, eqs. (8)-(10) (orientation is held at its
    initial value, so the angular reference velocity is zero).
    """
    s, ds, dds = phase(traj, t)
    G, dG, ddG = minimum_jerk(s)  # eq. (7)
    p = start + traj.displacement * G
    v = traj.displacement * dG * ds  # eq. (10)
    a = traj.displacement * (ddG * ds**2 + dG * dds)
    return p, v, a


class JointReference(NamedTuple):
    """Joint reference q* rad, qd* rad/s, qdd* rad/s^2: (n,) rows from
    :func:`joint_reference_step`, (N, n) series from :func:`joint_reference`."""

    q: jax.Array
    qd: jax.Array
    qdd: jax.Array


def joint_reference_step(arm, base_rotation, start, traj: MinimumJerk, dt, q_pred, t,
                         redundancy: Redundancy | None = None, posture=None):
    """One step of the joint reference at time t s, eqs. (11)-(12).

    Args:
        arm: the arm; base_rotation: (3, 3) base-to-world rotation.
        start: ``(p0 (3,), R0 (3, 3))``, the hand's initial pose in the base frame.
        traj: the task path; dt: control period, s.
        q_pred: (n,) q* predicted for time t by the previous step (q0 at t = 0).
        redundancy, posture: for n > 6, the :class:`Redundancy` gains (default ones) and the
            (n,) posture its self-motion holds (default ``q_pred``), rad.

    Returns:
        ``(q_pred_next, JointReference(q, qd, qdd))`` with (n,) rows at time t.

    q* integrates qd* = J^-1(q*) Xdot* with a second-order Taylor step qd* dt + qdd* dt^2 / 2,
    and each step removes the integration drift with one Newton step on the pose error (closed-loop
    inverse kinematics), so fkine(q*) follows X* to round-off. qdd* = J^-1 (Xddot* - Jdot qd*).
    Built from the reference alone (J at q*, PAPER_NOTES 9): one kinematic pass and one Cholesky
    factorisation per step (two for n > 6). For n > 6, J^-1 is :class:`Redundancy`'s J# plus its
    null-space posture term, and qdd* their exact time derivative.
    """
    dtype = q_pred.dtype
    p0, R0 = start
    Rb = jnp.asarray(base_rotation, dtype)
    zeros = jnp.zeros(3, dtype)
    p_ref, v, a = task_reference(traj, zeros, t)  # world-frame displacement from the start
    frames = robot.link_frames(arm, q_pred)
    p_ee = frames[-1, :3, 3]
    J = robot.point_jacobian(frames, p_ee, arm.n)
    pose_err = jnp.concatenate([p0 + Rb.T @ p_ref - p_ee,
                                -robot.rotation_error(frames[-1, :3, :3], R0)])
    check_joints(arm.n)

    def gram_factor(A):
        factor = cholesky(A)
        return lambda b: cho_solve(factor, b)

    solve, rates = jacobian_inverse(J, gram_factor,
                                    Redundancy() if redundancy is None else redundancy)
    null = None if rates is None else (rates, q_pred if posture is None else posture)
    return resolved_rates(q_pred, solve, lambda w: robot.jacobian_rate_times(frames, w),
                          pose_err, jnp.concatenate([Rb.T @ v, zeros]),
                          jnp.concatenate([Rb.T @ a, zeros]), dt, null)


def resolved_rates(q_pred, solve, jdot_times, pose_err, xd, xdd, dt, null=None):
    """The joint reference step of eqs. (11)-(12) given the engine's J^-1 (``solve``, (6,) ->
    (n,)) and Jdot w (``jdot_times``, (n,) -> (6,)) at q_pred; pose_err, xd, xdd (6,).
    ``null``: for a redundant arm, ``(rates, q0)`` with ``rates`` of :func:`redundant_solvers`
    (which then give qd* and qdd*, the self-motion towards q0 included).

    Returns ``(q_pred_next, JointReference(q, qd, qdd))``; both engines run it."""
    q = q_pred + solve(pose_err)  # Newton correction of the drift
    if null is None:
        qd = solve(xd)  # eq. (11)
        qdd = solve(xdd - jdot_times(qd))  # eq. (12)
    else:
        rates, posture = null
        qd, qdd = rates(xd, xdd, posture - q)  # eqs. (11)-(12) with the self-motion
    return q + dt * qd + 0.5 * dt**2 * qdd, JointReference(q, qd, qdd)


def joint_reference(arm, base_rotation, q0, traj: MinimumJerk, dt, n_steps: int,
                    redundancy: Redundancy | None = None) -> JointReference:
    """Joint reference from qd* = J^-1(q*) Xdot*(t), q* = integral of qd*, eqs. (11)-(12),
    by :func:`joint_reference_step` inside ``lax.scan`` (a redundant arm's posture is q0).

    Returns:
        :class:`JointReference` of (n_steps, n) arrays sampled at t_k = k dt.
    """
    dtype = q0.dtype
    terms0 = robot.arm_terms(arm, q0)
    start = (terms0.origins[-1], terms0.rotations[-1])

    def step(q_pred, k):
        return joint_reference_step(arm, base_rotation, start, traj, dt, q_pred, k * dt,
                                    redundancy, q0)

    return jax.lax.scan(step, jnp.asarray(q0, dtype), jnp.arange(n_steps, dtype=dtype))[1]
