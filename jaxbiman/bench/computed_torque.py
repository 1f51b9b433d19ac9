"""The one-arm computed-torque job of bench section 5, built from the engine's own pieces: the
fused kinematics and dynamics pass ``robot.arm_terms`` (M, G, the velocity products C(q, w)w)
and the Cholesky solve ``linalg.spd_solve``, the functions the reference engine's physics step
calls, stepped with the same semi-implicit Euler under ``lax.scan``."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..arms import robot
from ..arms.puma560 import QN, puma560
from ..core.linalg import mv, spd_solve
from ..models import trajectory
from .config import CT_DISPLACEMENT, CT_DT, CT_DURATION, CT_GAINS

__all__ = ["ct_reference", "ct_scan", "ct_scan_jit", "ct_job_jax"]


def ct_reference(q0=QN, displacement=CT_DISPLACEMENT, duration=CT_DURATION, dt=CT_DT,
                 n_steps: int | None = None):
    """Minimum-jerk joint reference q0 -> q0 + displacement over ``duration`` s, sampled at
    t_k = k dt: (q, qd, qdd), each (N, n) float64 numpy."""
    n_steps = int(round(duration / dt)) if n_steps is None else n_steps
    t = np.arange(n_steps) * dt
    s = np.clip(t / duration, 0.0, 1.0)
    G, dG, ddG = (np.asarray(x) for x in trajectory.minimum_jerk(s))
    dq = np.asarray(displacement, np.float64)
    q0 = np.asarray(q0, np.float64)
    return (q0 + G[:, None] * dq, (dG / duration)[:, None] * dq,
            (ddG / duration**2)[:, None] * dq)


def ct_scan(arm, q0, ref, dt, kp, kd):
    def step(carry, r):
        q, qd = carry
        q_ref, qd_ref, qdd_ref = r
        tm = robot.arm_terms(arm, q)
        c_ref = tm.coriolis_times(qd, qd_ref)  # C(q, qd) qd*, Christoffel C
        tau = mv(tm.mass, qdd_ref) + c_ref + tm.gravity - kp * (q - q_ref) - kd * (qd - qd_ref)
        qdd = spd_solve(tm.mass, tau - tm.velocity_product(qd) - tm.gravity)  # as the engine
        qd = qd + dt * qdd  # semi-implicit Euler
        return (q + dt * qd, qd), q

    (q, qd), qs = jax.lax.scan(step, (q0, jnp.zeros_like(q0)), ref)
    return qs, q, qd


ct_scan_jit = jax.jit(ct_scan)


def ct_job_jax(arm=None, ref=None, dt=CT_DT, gains=CT_GAINS):
    """The one-arm computed-torque job with jaxbiman under ``lax.scan``.

    ``tau = M qdd* + C(q, qd) qd* + G - Kp e - Kd ed`` (Christoffel C, ``coriolis_times``), then
    ``qdd = M^-1 (tau - C qd - G)`` (``velocity_product``, Cholesky) and semi-implicit Euler, as
    the simulator's hot path does. Starts at rest on the reference.

    Returns:
        (q (N, n) before each step, q after the last step, qd after the last step), jax arrays.
    """
    arm = puma560() if arm is None else arm
    ref = ct_reference() if ref is None else ref
    ref = tuple(jnp.asarray(r) for r in ref)
    return ct_scan_jit(arm, ref[0][0], ref, jnp.asarray(dt), gains[0], gains[1])
