"""The arms shipped with jaxbiman, as data: model, start posture and how the paper's per-joint
numbers map onto their joints. Nothing here computes dynamics (that is :mod:`jaxbiman.arms.robot`).

The paper's per-joint numbers (the margin L of eq. (28), the joint law's gains and its
proximal-joint mask Gamma of eqs. (31)-(32), the push's Gamma) were written for the PUMA 560's
six joints. Another arm takes them by **role**: joint j of the arm gets the PUMA joint
``role[j]``'s value, so the joints between the base and the elbow stay "proximal". The push
acts at the origin of frame ``elbow_frame`` (the elbow joint's axis). The disturbances are
scaled by the arm's rated payload over the PUMA 560's, so they load each arm alike.

=========  ======  ==================================================  ==============  ========
arm        joints  role (0-based PUMA joint per joint)                 elbow frame     payload
=========  ======  ==================================================  ==============  ========
puma560    6       waist, shoulder, elbow, wrist 1-3                   2 (joint 3)     2.5 kg
panda      7       j1 waist, j2-j3 shoulder, j4 elbow, j5-j7 wrist     3 (joint 4)     3 kg
ur5        6       pan, lift (shoulder), elbow, wrist 1-3              2 (joint 3)     5 kg
=========  ======  ==================================================  ==============  ========

Payloads: Unimation's PUMA 560 data (2.5 kg), Franka Emika's Panda datasheet (3 kg), Universal
Robots' UR5 datasheet (5 kg).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from . import urdf
from .puma560 import QN, puma560
from .robot import Arm

__all__ = ["ArmSpec", "ARMS", "get", "panda", "ur5"]


class ArmSpec(NamedTuple):
    """A shipped arm and how the paper's set-up maps onto it.

    Attributes:
        name: registry key.
        description: one line with the model's source.
        build: () -> :class:`~jaxbiman.arms.robot.Arm`.
        posture: (n,) nominal start posture q0 of both arms, rad (non-singular, hand in front).
        role: (n,) for each joint, the 0-based PUMA 560 joint whose paper numbers it takes.
        elbow_frame: frame whose origin is the elbow, where the push acts.
        payload: rated payload, kg; disturbances scale by ``payload / 2.5``.
    """

    name: str
    description: str
    build: Callable[[], Arm]
    posture: np.ndarray
    role: tuple
    elbow_frame: int
    payload: float


def panda() -> Arm:
    """Franka Emika Panda (7 joints), ``panda_link0`` to ``panda_hand``, fingers locked at 0
    as a rigid part of the hand (``jaxbiman/arms/data/panda.urdf``)."""
    return urdf.load_urdf(urdf.DATA / "panda.urdf", "panda_link0", "panda_hand")


def ur5() -> Arm:
    """Universal Robots UR5 (6 joints), ``base_link`` to ``tool0``
    (``jaxbiman/arms/data/ur5.urdf``)."""
    return urdf.load_urdf(urdf.DATA / "ur5.urdf", "base_link", "tool0")


ARMS = {
    "puma560": ArmSpec("puma560", "PUMA 560, Corke's standard-DH model (the paper's arm)",
                       puma560, np.asarray(QN), (0, 1, 2, 3, 4, 5), 2, 2.5),
    "panda": ArmSpec("panda", "Franka Emika Panda, franka_description via example-robot-data",
                     panda, np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2,
                                      np.pi / 4]),
                     (0, 1, 1, 2, 3, 4, 5), 3, 3.0),
    "ur5": ArmSpec("ur5", "Universal Robots UR5, ur_description via example-robot-data", ur5,
                   np.array([0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0]),
                   (0, 1, 2, 3, 4, 5), 2, 5.0),
}

#: the PUMA 560's rated payload, kg: the reference of the disturbance scaling.
REFERENCE_PAYLOAD = 2.5


def get(name: str) -> ArmSpec:
    """The :class:`ArmSpec` called ``name`` (one of :data:`ARMS`)."""
    if name not in ARMS:
        raise ValueError(f"arm must be one of {tuple(ARMS)}, got {name!r}")
    return ARMS[name]
