"""Corke's classic PUMA 560 model (standard DH), as in the Python Robotics Toolbox.

Source: ``roboticstoolbox.models.DH.Puma560`` (P. Corke and B. Armstrong-Helouvry, "A search for
consensus among model parameters reported for the PUMA 560 robot", ICRA 1994), with the base
height d1 = 0.6718 m (the toolbox's 26.45 in = 0.67183 m, rounded as this project specifies).
Data only: the dynamics live in :mod:`jaxbiman.arms.robot`.
"""

from __future__ import annotations

import numpy as np

from .robot import Arm, make_arm

__all__ = ["puma560", "QZ", "QR", "QS", "QN"]

_DEG = np.pi / 180

#: zero joint angles, the 'L'-shaped pose, rad.
QZ = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
#: ready pose, arm straight up, rad.
QR = np.array([0.0, np.pi / 2, -np.pi / 2, 0.0, 0.0, 0.0])
#: arm stretched out horizontally along x, rad.
QS = np.array([0.0, 0.0, -np.pi / 2, 0.0, 0.0, 0.0])
#: nominal, non-singular table-top pose, rad.
QN = np.array([0.0, np.pi / 4, np.pi, 0.0, np.pi / 4, 0.0])

# Rows: d (m), a (m), alpha (rad); masses kg; COM m (link frame); inertia about COM
# [Ixx, Iyy, Izz] kg m^2 (products of inertia are zero in this model).
_D = [0.6718, 0.0, 0.15005, 0.4318, 0.0, 0.0]
_A = [0.0, 0.4318, 0.0203, 0.0, 0.0, 0.0]
_ALPHA = [np.pi / 2, 0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, 0.0]
_MASS = [0.0, 17.4, 4.8, 0.82, 0.34, 0.09]
_COM = [
    [0.0, 0.0, 0.0],
    [-0.3638, 0.006, 0.2275],
    [-0.0203, -0.0141, 0.070],
    [0.0, 0.019, 0.0],
    [0.0, 0.0, 0.0],
    [0.0, 0.0, 0.032],
]
_INERTIA_DIAG = [
    [0.0, 0.35, 0.0],
    [0.13, 0.524, 0.539],
    [0.066, 0.086, 0.0125],
    [1.8e-3, 1.3e-3, 1.8e-3],
    [0.3e-3, 0.4e-3, 0.3e-3],
    [0.15e-3, 0.15e-3, 0.04e-3],
]
_JM = [200e-6, 200e-6, 200e-6, 33e-6, 33e-6, 33e-6]
_GEAR = [-62.6111, 107.815, -53.7063, 76.0364, 71.923, 76.686]
_B = [1.48e-3, 0.817e-3, 1.38e-3, 71.2e-6, 82.6e-6, 36.7e-6]
_TC = [
    [0.395, -0.435],
    [0.126, -0.071],
    [0.132, -0.105],
    [11.2e-3, -16.9e-3],
    [9.26e-3, -14.5e-3],
    [3.96e-3, -10.5e-3],
]
_QLIM = [[-160, 160], [-45, 225], [-225, 45], [-110, 170], [-100, 100], [-266, 266]]


def puma560(armature: bool = True, friction: bool = False) -> Arm:
    """The PUMA 560 as an :class:`~jaxbiman.arms.robot.Arm` (6 revolute joints, float64).

    Args:
        armature: include the reflected motor inertia Jm G^2 (kg m^2) in the mass matrix.
        friction: include the toolbox's viscous and Coulomb joint friction (off by default,
            as the paper leaves friction to future work).
    """
    return make_arm(
        d=_D,
        a=_A,
        alpha=_ALPHA,
        mass=_MASS,
        com=_COM,
        inertia=[np.diag(v) for v in _INERTIA_DIAG],
        motor_inertia=_JM if armature else np.zeros(6),
        gear_ratio=_GEAR,
        viscous=_B if friction else np.zeros(6),
        coulomb=_TC if friction else np.zeros((6, 2)),
        qlim=np.asarray(_QLIM, dtype=float) * _DEG,
        gravity=(0.0, 0.0, -9.81),
    )
