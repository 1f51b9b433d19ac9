"""Torque composition for one arm: eqs. (14)-(16), (19), (21)-(23), (26), (33)-(34).

One controller covers every scenario of the paper; which terms act is configuration: a law
whose gains are zero keeps its adapted terms at exactly zero (they start at zero, eq. (17)).

    tau_u = tau_r + tau_x + tau_j                                   eq. (23) / (26) / (34)
    tau_r = M qdd* + C(q, qd) qd* + G - L eps                        eq. (14)
    tau_x = J^T (-F_x - K_x e_x - D_x ed_x)                          eqs. (21)-(22)
    tau_j = -tau - K e - D ed   (rows masked by Gamma in eq. (32))   eqs. (15), (33)
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..core.algebra import concat, matmul, mtv, mv, rotation_error
from ..core.fields import choice, param, part
from .adaptation import AdaptiveLaw, Law

__all__ = [
    "Controller",
    "ControllerState",
    "Errors",
    "Torques",
    "MARGIN_SPACES",
    "RIGHT_REFERENCES",
    "paper_task_law",
    "paper_joint_law",
    "init",
    "errors",
    "hand_references",
    "step",
]

MARGIN_SPACES = ("joint", "task")
#: eq. (13): the right hand's task reference from the left hand's planned path, or from the
#: measured left hand (leader-follower).
RIGHT_REFERENCES = ("planned", "measured")


def paper_task_law(form: str = "per_step") -> AdaptiveLaw:
    """Task-space gains of eq. (27): Q_F, Q_Kx, Q_Dx, a = 0.2, b = 3."""
    return AdaptiveLaw(
        q_force=jnp.array([10.0, 10.0, 10.0, 1.0, 1.0, 1.0]),
        q_stiffness=jnp.array([5.0, 20.0, 1.0, 10.0, 0.1, 0.1]) * 1e3,
        q_damping=jnp.array([1.0, 1.0, 1.0, 1.0, 1.0, 5.0]),
        a=0.2,
        b=3.0,
        mask=jnp.ones(6),
        form=form,
    )


def paper_joint_law(form: str = "per_step") -> AdaptiveLaw:
    """Joint-space gains of eq. (35) (Q_tau = Q_F, Q_K = Q_Kx, Q_D = Q_Dx) on the proximal
    joints, Gamma = diag(1, 1, 0, 0, 0, 0), eqs. (31)-(32)."""
    task = paper_task_law(form)
    return dataclasses.replace(task, mask=jnp.array([1.0, 1.0, 0.0, 0.0, 0.0, 0.0]))


def _zero_gains(law: AdaptiveLaw) -> AdaptiveLaw:
    z = jnp.zeros_like(jnp.asarray(law.q_force, float))
    return dataclasses.replace(law, q_force=z, q_stiffness=z, q_damping=z)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Controller:
    """Gains of the hybrid controller, shared by both arms.

    Attributes:
        kappa: () sliding-error weight kappa in eps = ed + kappa e, 1/s (eq. (27): 20).
        margin: (n,) diagonal of the stability margin L, eq. (28): [5, 10, 20, 1, 1, 1] (the
            gain L, the paper's name; a run's distance to failure is ``Summary.failure_margin``).
        task: task-space law, eq. (20) (zero gains switch it off); any
            :class:`~jaxbiman.models.adaptation.Law`.
        joint: joint-space law, eqs. (17)/(32) (zero gains switch it off); any ``Law``.
        margin_space: static; ``'joint'`` (L eps with joint eps, as the text says) or
            ``'task'`` (J^T L eps_x), PAPER_NOTES 10.
        right_reference: static; eq. (13) builds the right hand's task reference X*_R from
            x_L(t): ``'planned'`` (the left hand's reference path, as x_L* everywhere else) or
            ``'measured'`` (the measured left hand pose and twist, leader-follower). The
            joint reference q*_R (eq. (11)) is integrated from the planned path in both.
    """

    kappa: jax.Array = param(20.0, unit="1/s", low=0.0, low_open=True)
    margin: jax.Array = param(unit="per entry", low=0.0, shape=("n",),
                              factory=lambda: jnp.array([5.0, 10.0, 20.0, 1.0, 1.0, 1.0]))
    task: Law = part(paper_task_law, dim=6)
    joint: Law = part(lambda: _zero_gains(paper_joint_law()), dim="n")
    margin_space: str = choice("joint", MARGIN_SPACES)
    right_reference: str = choice("planned", RIGHT_REFERENCES)

    def without_task(self) -> Controller:
        """A copy with the task-space law switched off (zero gains)."""
        return dataclasses.replace(self, task=_zero_gains(self.task))

    def without_joint(self) -> Controller:
        """A copy with the joint-space law switched off (zero gains)."""
        return dataclasses.replace(self, joint=_zero_gains(self.joint))


class ControllerState(NamedTuple):
    """Adapted terms of one arm: the task-space law's state (for the paper's law F_x, K_x,
    D_x) and the joint-space law's (tau, K, D)."""

    task: object
    joint: object


class Errors(NamedTuple):
    """Tracking errors of one arm (eqs. (16), (19)); world frame for task space.

    e, ed, eps: (n,) joint error rad, rate rad/s, sliding error rad/s.
    e_x, ed_x, eps_x: (6,) task error [m; rad], rate [m/s; rad/s], sliding error.
    """

    e: jax.Array
    ed: jax.Array
    eps: jax.Array
    e_x: jax.Array
    ed_x: jax.Array
    eps_x: jax.Array


class Torques(NamedTuple):
    """Joint torques (n,) N m of one arm: total and its parts (eqs. (14), (22), (15)/(33))."""

    total: jax.Array
    basic: jax.Array
    task: jax.Array
    joint: jax.Array


def init(ctrl: Controller, n: int, dtype=float) -> ControllerState:
    """The laws' initial states (for the paper's law: all adapted terms zero)."""
    return ControllerState(ctrl.task.init(6, dtype), ctrl.joint.init(n, dtype))


def errors(kappa, q, qd, q_ref, qd_ref, x, R, xd, x_ref, R_ref, xd_ref) -> Errors:
    """Joint errors, eq. (16), and task errors, eq. (19).

    x, x_ref (3,) m; R, R_ref (3, 3); xd, xd_ref (6,) [m/s; rad/s]: actual and reference.
    """
    e = q - q_ref  # eq. (16)
    ed = qd - qd_ref
    e_x = pose_error(x, R, x_ref, R_ref)
    ed_x = xd - xd_ref
    return Errors(e, ed, ed + kappa * e, e_x, ed_x, ed_x + kappa * e_x)


def pose_error(x, R, x_ref, R_ref):
    """The task error e_x (6,) [m; rad] of eq. (19) of a hand at (x, R) against (x*, R*):
    orientation as the rotation error, consistent with the geometric Jacobian (PAPER_NOTES 8)
    rather than roll-pitch-yaw differences."""
    return concat(x - x_ref, rotation_error(R, R_ref))  # eq. (19)


def hand_references(ctrl: Controller, x_ref, xd_ref, R_ref, x, xd, R, x0, R_rel):
    """Task references (x*, xd*, R*) of the (left, right) hands, eq. (13).

    x_ref, xd_ref, R_ref: the planned references per hand (index 0 left, 1 right); x, xd, R:
    the measured hands; x0: the hands' start positions; R_rel = R0_L^T R0_R. ``'planned'``:
    the planned references; ``'measured'`` (leader-follower): the right hand keeps its start
    offset and relative orientation to the measured left hand and takes its twist. Returns
    three pairs.
    """
    if ctrl.right_reference == "planned":
        return (x_ref[0], x_ref[1]), (xd_ref[0], xd_ref[1]), (R_ref[0], R_ref[1])
    return ((x_ref[0], x[0] + (x0[1] - x0[0])), (xd_ref[0], xd[0]),
            (R_ref[0], matmul(R[0], R_rel)))


def step(ctrl: Controller, state: ControllerState, err: Errors, mass, coriolis_ref, gravity,
         jac_world, qd_ref, qdd_ref, dt):
    """Adapt, then compose the control torque of one arm.

    Written in :mod:`jaxbiman.core.algebra`: both engines run it (arrays or ``Vec`` layouts).

    Args:
        ctrl: gains; state: adapted terms at t - dt; err: errors at t.
        mass (n, n), coriolis_ref (n,) = C(q, qd) qd*, gravity (n,): dynamics at the measured
            state.
        jac_world: (6, n) geometric Jacobian in the world frame.
        qd_ref, qdd_ref: (n,) joint reference rate and acceleration.
        dt: control period, s.

    Returns:
        ``(new_state, torques)``: adapted terms at t and :class:`Torques`.
    """
    task = ctrl.task.update(state.task, err.e_x, err.ed_x, err.eps_x, dt)  # eq. (20)
    joint = ctrl.joint.update(state.joint, err.e, err.ed, err.eps, dt)  # eq. (32)
    # the stability margin L of eq. (28) (``Controller.margin``, the paper's name) times eps
    if ctrl.margin_space == "joint":
        l_eps = ctrl.margin * err.eps
    else:  # 'task': J^T L eps_x (PAPER_NOTES 10)
        l_eps = mtv(jac_world, ctrl.margin * err.eps_x)
    basic = mv(mass, qdd_ref) + coriolis_ref + gravity - l_eps  # eq. (14)
    tau_x = mtv(jac_world, ctrl.task.force(task, err.e_x, err.ed_x))  # eqs. (21)-(22)
    tau_j = ctrl.joint.force(joint, err.e, err.ed)  # eqs. (15), (33)
    total = basic + tau_x + tau_j  # eq. (23) / (26) / (34)
    return ControllerState(task, joint), Torques(total, basic, tau_x, tau_j)
