"""Disturbances: the rectified internal vibration, eqs. (24)-(25), and the external push at the
proximal joints, eqs. (29)-(31).

Each is an object with the one method the engine calls (:class:`ObjectDisturbance`,
:class:`ArmDisturbance`); the paper's are :class:`Vibration` and :class:`Push`. The methods are
written in :mod:`jaxbiman.algebra` and run on both engines; a new disturbance is a new class
with the same method, put in ``Scenario.vibration`` or ``Scenario.push`` (docs/EXTENDING.md).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Protocol

import jax
import jax.numpy as jnp

from .algebra import maximum, minimum, mtv
from .fields import choice, param

__all__ = ["ObjectDisturbance", "ArmDisturbance", "Vibration", "Push", "POINTS",
           "internal_forces", "external_wrench", "external_torque"]

#: where the push acts: eq. (30) as written, or the elbow (the end of link 2) as the text says.
POINTS = ("end_effector", "elbow")


class ObjectDisturbance(Protocol):
    """A force the object exerts on the hands (``Scenario.vibration``)."""

    def forces(self, t, axis):
        """Forces (3,) N on the (left, right) hands at time t s; ``axis`` (3,) is the unit
        grasp axis from the left hand to the right."""


class ArmDisturbance(Protocol):
    """A torque from outside on each arm (``Scenario.push``), the same for both arms."""

    def torque(self, t, jacobian: Callable):
        """Joint torque (n,) N m at time t s. ``jacobian(link)`` gives the (6, n) world-frame
        Jacobian of the origin of frame ``link`` (None: the end effector)."""


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Vibration:
    """High-frequency internal vibration of the object along the grasp axis, eq. (24).

    Attributes:
        amplitude: () A_int, N (paper: 0 < A_int <= 10; Fig. 4 uses 10).
        frequency: () f_int, Hz (paper's text: 100 < f_int <= 1000; Fig. 4 uses 50).
    """

    amplitude: jax.Array = param(10.0, unit="N", low=0.0)
    frequency: jax.Array = param(50.0, unit="Hz", low=0.0)

    def forces(self, t, axis):
        """Rectified vibration forces on the (left, right) hands, each (3,) N, at time t s.

        eq. (24): y_int = A_int sin(2 pi f_int t); eq. (25): the left hand gets only the
        negative half, the right hand only the positive half, so the object only ever pushes
        the hands apart.
        """
        y = self.amplitude * jnp.sin(2 * jnp.pi * self.frequency * t)  # eq. (24)
        return minimum(y, 0.0) * axis, maximum(y, 0.0) * axis  # eq. (25)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Push:
    """Low-frequency external push, eqs. (29)-(31), applied equally to both arms.

    Attributes:
        amplitude: () A_ext, N (paper: 10 < A_ext <= 100; Sec. V uses 50). 0 switches it off.
        frequency: () f_ext, Hz (paper: 0.1 < f_ext <= 10; Sec. V uses 1).
        direction: (6,) wrench pattern, world frame; eq. (29) is [1, 1, 1, 0, 0, 0].
        joint_mask: (n,) diagonal of the reduction matrix Gamma, eq. (31): [1, 1, 0, 0, 0, 0].
        point: static, 'end_effector' (eq. (30) as written) or 'elbow' (Jacobian of the elbow
            point, the end of link 2, where the text says the force acts).
    """

    amplitude: jax.Array = param(0.0, unit="N", low=0.0)
    frequency: jax.Array = param(1.0, unit="Hz", low=0.0)
    direction: jax.Array = param(unit="", low=-1e3, high=1e3, shape=(6,),
                                 factory=lambda: jnp.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0]))
    joint_mask: jax.Array = param(unit="per joint", low=0.0, high=1.0, shape=("n",),
                                  factory=lambda: jnp.array([1.0, 1.0, 0.0, 0.0, 0.0, 0.0]))
    point: str = choice("end_effector", POINTS)

    def wrench(self, t):
        """External wrench F_ext (6,) [N; N m] in the world frame at time t s, eq. (29)."""
        return self.amplitude * jnp.sin(2 * jnp.pi * self.frequency * t) * self.direction

    def torque(self, t, jacobian: Callable):
        """Gamma J^T F_ext (n,) N m, eq. (30), J at the end effector or the elbow."""
        J = jacobian(2 if self.point == "elbow" else None)
        return self.joint_mask * mtv(J, self.wrench(t))


def internal_forces(vib: ObjectDisturbance, t, axis):
    """Forces (3,) N of the object's disturbance on the (left, right) hands at time t s."""
    return vib.forces(t, axis)


def external_wrench(push: Push, t):
    """External wrench F_ext (6,) [N; N m] in the world frame at time t s, eq. (29)."""
    return push.wrench(t)


def external_torque(push: ArmDisturbance, t, jac_world):
    """Joint torque (n,) N m of the push through the Jacobian (6, n) of its point, eq. (30)."""
    return push.torque(t, lambda link: jac_world)
