"""One physics step of the two arms and the ball, eqs. (1)-(6), (24)-(25), (29)-(31), written
once in :mod:`jaxbiman.core.algebra` for both engines.

What depends on the engine's layout (the arm's kinematics, M, C qd, G, friction and the
solve with M) comes in as values and callables; the coupling, the disturbances and the
semi-implicit Euler update are here.
"""

from __future__ import annotations

from ..core.algebra import mtv
from .payload import BallState, hand_forces

__all__ = ["hand_wrenches", "joint_torque", "euler", "ball_euler"]


def hand_wrenches(ball, vibration, state: BallState, x, v, axis, t):
    """Forces (3,) N of the object on the (left, right) hands, springs and dampers plus the
    object's disturbance (``vibration.forces``), and the ball's acceleration (3,) m/s^2.

    x, v: per hand (index 0 left, 1 right) position (3,) m and velocity (3,) m/s, world."""
    f_left, f_right, accel = hand_forces(ball, state, x[0], x[1], v[0], v[1], axis)
    vib_left, vib_right = vibration.forces(t, axis)  # eqs. (24)-(25)
    return (f_left + vib_left, f_right + vib_right), accel


def joint_torque(push, t, jacobian, J, f_hand, tau_u, coriolis, gravity, friction):
    """The net joint torque (n,) N m of one arm that its mass matrix accelerates, eq. (6):
    M qdd = tau_u + J^T F + tau_ext - C qd - G - friction (the engine solves for qdd).

    J (6, n) the world-frame end-effector Jacobian; ``jacobian(link)`` the push's point's
    (see :class:`~jaxbiman.models.disturbance.ArmDisturbance`); f_hand (3,) N the object's force on
    the hand."""
    tau_hand = mtv(J[:3], f_hand)  # J^T F
    tau_ext = push.torque(t, jacobian)  # eq. (30)
    return tau_u + tau_hand + tau_ext - coriolis - gravity - friction  # eq. (6)


def euler(q, qd, qdd, h):
    """Semi-implicit Euler step h s: (q + h qd', qd') with qd' = qd + h qdd."""
    qd_new = qd + h * qdd
    return q + h * qd_new, qd_new


def ball_euler(state: BallState, accel, h) -> BallState:
    """Semi-implicit Euler step h s of the ball's centre."""
    v = state.velocity + h * accel
    return BallState(state.position + h * v, v)
