"""Disturbances: the rectified internal vibration, eqs. (24)-(25), and the external push at the
proximal joints, eqs. (29)-(31)."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from .linalg import mtv

__all__ = ["Vibration", "Push", "internal_forces", "external_wrench", "external_torque"]


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Vibration:
    """High-frequency internal vibration of the object along the grasp axis, eq. (24).

    Attributes:
        amplitude: () A_int, N (paper: 0 < A_int <= 10; Fig. 4 uses 10).
        frequency: () f_int, Hz (paper's text: 100 < f_int <= 1000; Fig. 4 uses 50).
    """

    amplitude: jax.Array = 10.0
    frequency: jax.Array = 50.0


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

    amplitude: jax.Array = 0.0
    frequency: jax.Array = 1.0
    direction: jax.Array = dataclasses.field(
        default_factory=lambda: jnp.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0])
    )
    joint_mask: jax.Array = dataclasses.field(
        default_factory=lambda: jnp.array([1.0, 1.0, 0.0, 0.0, 0.0, 0.0])
    )
    point: str = dataclasses.field(default="end_effector", metadata=dict(static=True))


def internal_forces(vib: Vibration, t, axis):
    """Rectified vibration forces on the (left, right) hands, each (3,) N, at time t s.

    eq. (24): y_int = A_int sin(2 pi f_int t); eq. (25): the left hand gets only the negative
    half, the right hand only the positive half, so the object only ever pushes the hands apart.
    """
    y = vib.amplitude * jnp.sin(2 * jnp.pi * vib.frequency * t)  # eq. (24)
    return jnp.minimum(y, 0.0) * axis, jnp.maximum(y, 0.0) * axis  # eq. (25)


def external_wrench(push: Push, t):
    """External wrench F_ext (6,) [N; N m] in the world frame at time t s, eq. (29)."""
    return push.amplitude * jnp.sin(2 * jnp.pi * push.frequency * t) * push.direction


def external_torque(push: Push, t, jac_world):
    """Joint torque (n,) N m of the push through Jacobian (6, n): Gamma J^T F_ext, eq. (30)."""
    return push.joint_mask * mtv(jac_world, external_wrench(push, t))
