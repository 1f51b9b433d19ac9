"""Disturbances: the rectified internal vibration, eqs. (24)-(25), and the external push at the
proximal joints, eqs. (29)-(31), and their random counterparts (:class:`RandomVibration`,
:class:`RandomPush`: one fixed realisation per integer ``seed`` leaf, so a seed axis of a sweep
is a Monte-Carlo study and gradients are those of fixed realisations).

Each is an object with the one method the engine calls (:class:`ObjectDisturbance`,
:class:`ArmDisturbance`); the paper's are :class:`Vibration` and :class:`Push`. The methods are
written in :mod:`jaxbiman.core.algebra` and run on both engines; a new disturbance is a new class
with the same method, put in ``Scenario.vibration`` or ``Scenario.push`` (docs/EXTENDING.md).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Protocol

import jax
import jax.numpy as jnp

from ..core.algebra import maximum, minimum, mtv
from ..core.fields import choice, param
from ..core.randomness import stream

__all__ = ["ObjectDisturbance", "ArmDisturbance", "Vibration", "Push", "RandomVibration",
           "RandomPush", "POINTS",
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
    frequency: jax.Array = param(50.0, unit="Hz", low=0.0, resolved=True)

    def forces(self, t, axis):
        """Rectified vibration forces on the (left, right) hands, each (3,) N, at time t s.

        eq. (24): y_int = A_int sin(2 pi f_int t); eq. (25): the left hand gets only the
        negative half, the right hand only the positive half, so the object only ever pushes
        the hands apart.
        """
        y = self.amplitude * jnp.sin(2 * jnp.pi * self.frequency * t)  # eq. (24)
        return minimum(y, 0.0) * axis, maximum(y, 0.0) * axis  # eq. (25)


def _direction_field():
    """The push's wrench pattern (6,), world frame: eq. (29)'s [1, 1, 1, 0, 0, 0]."""
    return param(unit="", low=-1e3, high=1e3, shape=(6,),
                 factory=lambda: jnp.array([1.0, 1.0, 1.0, 0.0, 0.0, 0.0]))


def _joint_mask_field():
    """The diagonal of Gamma (n,), eq. (31): the proximal joints [1, 1, 0, 0, 0, 0]."""
    return param(unit="per joint", low=0.0, high=1.0, shape=("n",),
                 factory=lambda: jnp.array([1.0, 1.0, 0.0, 0.0, 0.0, 0.0]))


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
        elbow_frame: static, the frame whose origin is the elbow (2 on the PUMA 560; the
            shipped arms' in :mod:`jaxbiman.arms`).
    """

    amplitude: jax.Array = param(0.0, unit="N", low=0.0)
    frequency: jax.Array = param(1.0, unit="Hz", low=0.0, resolved=True)
    direction: jax.Array = _direction_field()
    joint_mask: jax.Array = _joint_mask_field()
    point: str = choice("end_effector", POINTS)
    elbow_frame: int = dataclasses.field(default=2, metadata=dict(static=True))

    def wrench(self, t):
        """External wrench F_ext (6,) [N; N m] in the world frame at time t s, eq. (29)."""
        return self.amplitude * jnp.sin(2 * jnp.pi * self.frequency * t) * self.direction

    def torque(self, t, jacobian: Callable):
        """Gamma J^T F_ext (n,) N m, eq. (30), J at the end effector or the elbow."""
        return _reduced_torque(self, self.wrench(t), jacobian)


def _reduced_torque(push, wrench, jacobian: Callable):
    """Gamma J^T F (n,) N m, eqs. (30)-(31), with J at ``push.point``."""
    J = jacobian(push.elbow_frame if push.point == "elbow" else None)
    return push.joint_mask * mtv(J, wrench)


def _seed_field():
    return param(unit="", low=0, high=2**31 - 1, factory=lambda: jnp.asarray(0, jnp.int32))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class RandomVibration:
    """Band-limited random internal vibration, rectified as eq. (25).

    y(t) = A_rms sqrt(2 / K) sum_k sin(2 pi f_k t + phi_k): K components, f_k drawn uniformly
    in the k-th of K equal sub-bands of [f_low, f_high], phases phi_k uniform in [0, 2 pi).
    This is the spectral representation of Gaussian noise with a flat spectrum on the band
    (Shinozuka and Deodatis, Appl. Mech. Rev. 44(4), 1991): the RMS of y is A_rms, and y tends
    to a Gaussian process as K grows. The left hand gets the negative half, the right hand the
    positive half, as eq. (25).

    Attributes:
        rms: () A_rms, N; 0 switches it off.
        f_low, f_high: () band edges, Hz (f_low <= f_high).
        seed: () int, the realisation.
        components: static K.
    """

    rms: jax.Array = param(10.0, unit="N", low=0.0)
    f_low: jax.Array = param(20.0, unit="Hz", low=0.0, at_most="f_high")
    f_high: jax.Array = param(100.0, unit="Hz", low=0.0, resolved=True)
    seed: jax.Array = _seed_field()
    components: int = dataclasses.field(default=32, metadata=dict(static=True))

    def draw(self, dtype=float):
        """The realisation of this seed: ``(f_k Hz, phi_k / (2 pi))``, each (K,)."""
        K = self.components
        jitter, phase = jax.random.uniform(stream(self.seed, "RandomVibration"), (2, K),
                                           dtype=dtype)
        return self.f_low + (self.f_high - self.f_low) * (jnp.arange(K) + jitter) / K, phase

    def signal(self, t):
        """y(t), N, at time t s (scalar)."""
        f, phase = self.draw(jnp.result_type(t))
        return (self.rms * jnp.sqrt(2.0 / self.components)
                * jnp.sum(jnp.sin(2 * jnp.pi * (f * t + phase))))

    def forces(self, t, axis):
        """Rectified forces on the (left, right) hands, each (3,) N, at time t s (eq. (25))."""
        y = self.signal(t)
        return minimum(y, 0.0) * axis, maximum(y, 0.0) * axis


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class RandomPush:
    """A push of random amplitude and onset: F(t) = A sin(2 pi f (t - t0)) [t >= t0] times the
    wrench pattern, through the Jacobian and Gamma as eqs. (29)-(31). A is drawn uniformly in
    [amplitude_low, amplitude_high] and t0 in [onset_low, onset_high], once per seed; the
    force starts at zero, so it is continuous in t0.

    Attributes:
        amplitude_low, amplitude_high: () N.
        onset_low, onset_high: () s.
        frequency: () f, Hz.
        direction, joint_mask, point, elbow_frame: as :class:`Push`.
        seed: () int, the realisation.
    """

    amplitude_low: jax.Array = param(0.0, unit="N", low=0.0, at_most="amplitude_high")
    amplitude_high: jax.Array = param(100.0, unit="N", low=0.0)
    onset_low: jax.Array = param(0.0, unit="s", low=0.0, at_most="onset_high")
    onset_high: jax.Array = param(2.0, unit="s", low=0.0)
    frequency: jax.Array = param(1.0, unit="Hz", low=0.0, resolved=True)
    direction: jax.Array = _direction_field()
    joint_mask: jax.Array = _joint_mask_field()
    seed: jax.Array = _seed_field()
    point: str = choice("end_effector", POINTS)
    elbow_frame: int = dataclasses.field(default=2, metadata=dict(static=True))

    def draw(self, dtype=float):
        """The realisation ``(A N, t0 s)`` of this seed."""
        u = jax.random.uniform(stream(self.seed, "RandomPush"), (2,), dtype=dtype)
        return (self.amplitude_low + (self.amplitude_high - self.amplitude_low) * u[0],
                self.onset_low + (self.onset_high - self.onset_low) * u[1])

    def wrench(self, t):
        """F (6,) [N; N m] in the world frame at time t s."""
        amplitude, onset = self.draw(jnp.result_type(t))
        on = jnp.maximum(t - onset, 0.0)
        return amplitude * jnp.sin(2 * jnp.pi * self.frequency * on) * self.direction

    def torque(self, t, jacobian: Callable):
        """Gamma J^T F (n,) N m, eq. (30) with this push's F."""
        return _reduced_torque(self, self.wrench(t), jacobian)


def internal_forces(vib: ObjectDisturbance, t, axis):
    """Forces (3,) N of the object's disturbance on the (left, right) hands at time t s."""
    return vib.forces(t, axis)


def external_wrench(push: Push, t):
    """External wrench F_ext (6,) [N; N m] in the world frame at time t s, eq. (29)."""
    return push.wrench(t)


def external_torque(push: ArmDisturbance, t, jac_world):
    """Joint torque (n,) N m of the push through the Jacobian (6, n) of its point, eq. (30)."""
    return push.torque(t, lambda link: jac_world)
