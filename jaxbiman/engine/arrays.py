"""The reference backend of the control step (:mod:`jaxbiman.engine.step`): arrays.

Both arms' values are arrays with a leading axis 2 (left, right) and a per-arm computation is
``jax.vmap`` over it; the arm terms are :mod:`jaxbiman.arms.robot`'s (one fused pass of link sums),
the joint reference :func:`jaxbiman.models.trajectory.joint_reference_step`, the solves
:mod:`jaxbiman.core.linalg`'s Cholesky, and there are no fusion cuts.
The readable formulation, kept as the reference that the fast backend
(:mod:`jaxbiman.engine.fast.backend`) equals.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..arms import robot
from ..core.linalg import spd_solve
from ..models import trajectory
from .scenarios import Scenario, arm_pair
from .step import Kinematics, Prepared

__all__ = ["AXIS", "Arrays", "prepare"]

AXIS = (0.0, 1.0, 0.0)  # grasp axis, world +y (eq. (13))


def prepare(sc: Scenario) -> Prepared:
    """The rollout's constants of scenario ``sc`` in the array layout: both arms' models
    (``scenarios.arm_pair``), their bases, the hands' start poses from forward kinematics at
    q0, the grasp axis."""
    dtype = jnp.result_type(sc.q0)
    axis = jnp.asarray(AXIS, dtype)
    bases = jnp.stack([sc.left_base, sc.left_base + sc.hand_distance * axis
                       + sc.right_base_offset]).astype(dtype)
    arms = arm_pair(sc)
    poses = jax.vmap(robot.fkine)(arms, sc.q0)
    p0, R0 = poses[:, :3, 3], poses[:, :3, :3]
    return Prepared(
        arms=arms, bases=bases, p0=p0, x0=bases + p0, R0=R0, R_rel=R0[0].T @ R0[1], axis=axis,
        posture=jnp.asarray(sc.q0, dtype), dt=sc.control_dt, dtype=dtype, n=sc.arm.n,
        substeps=sc.substeps, controller=sc.controller, ball=sc.ball, vibration=sc.vibration,
        push=sc.push, limits=sc.limits, trajectory=sc.trajectory, redundancy=sc.redundancy,
        sensors=sc.sensors, actuators=sc.actuators)


class Arrays:
    """The array backend (see :class:`jaxbiman.engine.step.Backend`)."""

    @staticmethod
    def each(fn, *per_arm):
        return jax.vmap(fn)(*per_arm)

    @staticmethod
    def pair(left, right):
        return jax.tree_util.tree_map(lambda a, b: jnp.stack([a, b]), left, right)

    @staticmethod
    def layout(array):
        return array

    @staticmethod
    def cut(values):
        return values

    @staticmethod
    def joint_reference(p: Prepared, arm, p0, R0, posture, q_pred, t, path):
        eye = jnp.eye(3, dtype=p.dtype)  # each model's base frame has the world's orientation
        return trajectory.joint_reference_step(arm, eye, (p0, R0), p.trajectory, p.dt, q_pred,
                                               t, p.redundancy, posture)

    @staticmethod
    def kinematics(arm, q) -> Kinematics:
        terms = robot.arm_terms(arm, q)
        return Kinematics(terms.origins[-1], terms.rotations[-1], terms.jacobian, terms.mass,
                          terms.gravity, terms)

    @staticmethod
    def hand(arm, q):
        pose = robot.fkine(arm, q)
        return pose[:3, 3], pose[:3, :3]

    @staticmethod
    def velocity_products(kin: Kinematics, a, b):
        # h(w) = C(q, w) w at w = a + b, a, b: C(q, a) b by polarisation
        h = jax.vmap(kin.terms.velocity_product)(jnp.stack([a + b, a, b]))
        return h[1], 0.5 * (h[0] - h[1] - h[2])

    @staticmethod
    def velocity_product(kin: Kinematics, w):
        return kin.terms.velocity_product(w)

    @staticmethod
    def point_jacobian(kin: Kinematics, link):
        return kin.terms.point_jacobian(link)

    @staticmethod
    def friction(arm, qd):
        return robot.friction_torque(arm, qd)

    @staticmethod
    def solver(M):
        return lambda b: spd_solve(M, b)
