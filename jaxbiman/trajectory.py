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

from . import robot

__all__ = [
    "MinimumJerk",
    "JointReference",
    "PROFILES",
    "minimum_jerk",
    "phase",
    "task_reference",
    "joint_reference",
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

    duration: jax.Array = 4.8
    displacement: jax.Array = dataclasses.field(
        default_factory=lambda: jnp.array([0.0, -0.2, 0.0])
    )
    profile: str = dataclasses.field(default="out_and_back", metadata=dict(static=True))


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
    """Joint reference per control step: q* (N, n) rad, qd* (N, n) rad/s, qdd* (N, n) rad/s^2."""

    q: jax.Array
    qd: jax.Array
    qdd: jax.Array


def _joint_rates(arm, base_rotation, q, v_world, a_world):
    """qd* = J^-1 Xdot*, eq. (11), and qdd* = J^-1 (Xddot* - Jdot qd*), eq. (12)."""
    R = base_rotation
    zeros = jnp.zeros(3, dtype=q.dtype)
    xd = jnp.concatenate([R.T @ v_world, zeros])
    xdd = jnp.concatenate([R.T @ a_world, zeros])
    jac = lambda q: robot.jacobian(arm, q)
    J = jac(q)
    qd = jnp.linalg.solve(J, xd)
    _, jdot_qd = jax.jvp(jac, (q,), (qd,))
    qdd = jnp.linalg.solve(J, xdd - jdot_qd @ qd)
    return qd, qdd


def joint_reference(arm, base_rotation, q0, traj: MinimumJerk, dt, n_steps: int) -> JointReference:
    """Integrate qd* = J^-1(q*) Xdot*(t) from q*(0) = q0 with RK4 at step dt, eqs. (11)-(12).

    The reference is built from the reference alone (J at q*, PAPER_NOTES 9), inside
    ``lax.scan``. ``base_rotation`` (3, 3) maps the arm's base frame to the world frame.

    Returns:
        :class:`JointReference` sampled at t_k = k dt, k = 0..n_steps-1.
    """
    start = jnp.zeros(3, dtype=q0.dtype)  # displacement only: the start drops out of rates

    def rates(q, t):
        _, v, a = task_reference(traj, start, t)
        return _joint_rates(arm, base_rotation, q, v, a)

    def step(q, k):
        t = k * dt
        qd, qdd = rates(q, t)
        k1 = qd
        k2 = rates(q + 0.5 * dt * k1, t + 0.5 * dt)[0]
        k3 = rates(q + 0.5 * dt * k2, t + 0.5 * dt)[0]
        k4 = rates(q + dt * k3, t + dt)[0]
        q_next = q + dt / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        return q_next, (q, qd, qdd)

    _, (q, qd, qdd) = jax.lax.scan(step, q0, jnp.arange(n_steps, dtype=q0.dtype))
    return JointReference(q, qd, qdd)
