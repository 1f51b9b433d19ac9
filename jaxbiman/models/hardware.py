"""What a real robot adds between the controller and the arm: joint sensors (encoder
quantisation, noise, velocity by filtered differences) and actuators (loop delay, actuator lag,
torque-rate limit, torque saturation). The paper's simulation leaves all of it ideal.

Both are optional parts of a scenario: ``Scenario.sensors`` and ``Scenario.actuators`` are None
(ideal: the controller reads the true q, qd and its torque is applied at once, exactly as
before) until set, e.g. ``scenario.replace(actuators__delay=0.005)`` (which puts in
``Actuators()`` with that one field changed). Every field of a present part is a leaf that
``vmap`` sweeps and ``grad`` differentiates; the defaults of each field are the ideal value.

The functions act on one arm and are written in :mod:`jaxbiman.core.algebra`, so both engines run
them (``(n,)`` arrays or ``Vec`` s). Per control period k (t = k dt):

* :func:`sense`: q_m = Q(q) + sigma_q z_q, with Q the encoder's rounding to 2 pi / counts;
  qd_m = qd + sigma_qd z_qd (``velocity='measured'``) or the first-order low-pass filter of the
  finite differences (q_m[k] - q_m[k-1]) / dt (``velocity='difference'``, cut-off f_c), plus
  sigma_qd z_qd. z are standard normal draws of :func:`noise`: a fixed function of
  (``seed``, k), so gradients are those of one fixed realisation (reparameterised).
* :func:`actuate`: the commanded torques of the last ``buffer`` periods are kept (a shift
  register in the state); the torque applied over period k is the one commanded at k - d,
  d = delay / dt periods, linearly interpolated between the two neighbouring periods when d is
  fractional (so the delay sweeps under ``vmap`` and has a derivative: at a whole period, 0
  included, the forward difference); then a first-order lag
  (time constant T, exact discretisation y += (1 - e^{-dt/T}) (u - y)), a rate limit |dy| <=
  r dt and the saturation of what is applied, |tau_applied| <= tau_max (hard clipping, or
  ``'smooth'``: tau_max tanh(y / tau_max), whose gradient is nowhere zero). The saturation
  acts on the output only: the lag's memory is the unsaturated y, so a constant command u
  settles at tau_max tanh(u / tau_max) (or the clipped u) at any lag, rate limit and period.

Before the first period there is no history: the first commanded torque stands for every
earlier one (the arm was held at rest by it), and the lag starts settled on it. The quantiser's
gradient is the straight-through one (that of the identity): its true derivative is zero
almost everywhere, which would cut the controller's feedback out of every gradient.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core.algebra import apply, where
from ..core.fields import choice, param
from ..core.randomness import stream

__all__ = ["Sensors", "Actuators", "VELOCITY", "SATURATION", "SensorState", "ActuatorState",
           "HardwareState", "init", "noise", "sense", "actuate"]

#: where the controller's joint velocity comes from.
VELOCITY = ("measured", "difference")
#: how the torque limit is applied.
SATURATION = ("hard", "smooth")


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Sensors:
    """The joint sensors of both arms (each field the same for every joint).

    Attributes:
        counts_per_rev: () encoder resolution, counts per revolution; 0: not quantised.
        noise_q: () standard deviation of the additive Gaussian noise on q, rad.
        noise_qd: () standard deviation of the additive Gaussian noise on qd, rad/s.
        velocity_cutoff: () cut-off of the velocity filter, Hz (``velocity='difference'``
            only; inf: the raw finite difference).
        seed: () int, the noise realisation (a leaf: sweep it for a Monte-Carlo study).
        velocity: static, ``'measured'`` (a velocity sensor: the true qd plus noise) or
            ``'difference'`` (filtered finite differences of the measured q).
    """

    counts_per_rev: jax.Array = param(0.0, unit="counts/rev", low=0.0)
    noise_q: jax.Array = param(0.0, unit="rad", low=0.0)
    noise_qd: jax.Array = param(0.0, unit="rad/s", low=0.0)
    velocity_cutoff: jax.Array = param(np.inf, unit="Hz", low=0.0, low_open=True,
                                       infinite=True)
    seed: jax.Array = param(unit="", low=0, high=2**31 - 1,
                            factory=lambda: jnp.asarray(0, jnp.int32))
    velocity: str = choice("measured", VELOCITY)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Actuators:
    """The joint actuators of both arms and the loop delay.

    Attributes:
        delay: () time from computing a torque to applying it, s (fractional periods are
            interpolated); at most (buffer - 1) control periods.
        lag: (n,) first-order actuator time constant per joint, s; 0: none.
        rate_limit: (n,) largest torque change per joint, N m/s; inf: none.
        torque_limit: (n,) largest |torque| per joint, N m; inf: none.
        saturation: static, ``'hard'`` (clipping) or ``'smooth'`` (tau_max tanh(tau /
            tau_max), for gradients that do not vanish in saturation).
        buffer: static, periods of torque history kept (the longest delay + 1).
    """

    delay: jax.Array = param(0.0, unit="s", low=0.0)
    lag: jax.Array = param(unit="s", low=0.0, shape=("n",), factory=lambda: jnp.zeros(6))
    rate_limit: jax.Array = param(unit="N m/s", low=0.0, low_open=True, shape=("n",),
                                  infinite=True, factory=lambda: jnp.full(6, jnp.inf))
    torque_limit: jax.Array = param(unit="N m", low=0.0, low_open=True, shape=("n",),
                                    infinite=True, factory=lambda: jnp.full(6, jnp.inf))
    saturation: str = choice("hard", SATURATION)
    buffer: int = dataclasses.field(default=21, metadata=dict(static=True))


class SensorState(NamedTuple):
    """One arm's sensor memory."""

    q: object  # (n,) measured q of the last period, rad
    velocity: object  # (n,) filtered velocity of the last period, rad/s


class ActuatorState(NamedTuple):
    """One arm's actuator memory."""

    history: tuple  # ``buffer`` x (n,) commanded torques, newest first, N m
    unsaturated: object  # (n,) lag and rate-limit output of the last period, before the
    # saturation, N m (the saturation acts on what is applied, not on this memory)


class HardwareState(NamedTuple):
    """The sensors' and actuators' memory (None where the part is absent)."""

    sensors: SensorState | None
    actuators: ActuatorState | None


def init(sensors: Sensors | None, actuators: Actuators | None, q0) -> HardwareState:
    """Memory of one arm at rest at ``q0`` (n,) rad (overwritten in the first period)."""
    zero = apply(jnp.zeros_like, q0)
    return HardwareState(
        None if sensors is None else SensorState(q0, zero),
        None if actuators is None else ActuatorState((zero,) * actuators.buffer, zero))


def noise(sensors: Sensors, k, shape, dtype):
    """Standard normal draws of period k (an array of ``shape``), a fixed function of
    (``sensors.seed``, k): the same for both engines and on every call. The sensors' stream is
    their own (the seed's key folded with the CRC-32 of ``'Sensors'``), independent of the
    random disturbances' at the same seed."""
    key = jax.random.fold_in(stream(sensors.seed, "Sensors"), jnp.asarray(k).astype(jnp.uint32))
    return jax.random.normal(key, shape, dtype)


def sense(sensors: Sensors, memory: SensorState, q, qd, z_q, z_qd, dt, first):
    """What one arm's controller measures in a period: ``(memory, q_m, qd_m)``.

    q, qd (n,): the true state, rad, rad/s; z_q, z_qd (n,): standard normal draws; dt: the
    control period, s; first: () bool, the first period.
    """
    counts = sensors.counts_per_rev
    quantum = 2 * jnp.pi / jnp.where(counts > 0, counts, 1.0)
    rounded = apply(jnp.round, q / quantum) * quantum
    # straight-through: the value of the quantiser, the gradient of the identity
    encoder = where(counts > 0, q + apply(jax.lax.stop_gradient, rounded - q), q)
    q_m = encoder + sensors.noise_q * z_q
    if sensors.velocity == "difference":
        previous = where(first, q_m, memory.q)
        alpha = 1 - jnp.exp(-2 * jnp.pi * sensors.velocity_cutoff * dt)
        velocity = memory.velocity + alpha * ((q_m - previous) / dt - memory.velocity)
    else:
        velocity = qd
    return SensorState(q_m, velocity), q_m, velocity + sensors.noise_qd * z_qd


def _clip(x, lo, hi):
    return apply(lambda a, b, c: jnp.minimum(jnp.maximum(a, b), c), x, lo, hi)


def _saturate(kind: str, y, limit):
    if kind == "hard":
        return _clip(y, -limit, limit)

    def smooth(a, lim):
        finite = jnp.isfinite(lim)
        safe = jnp.where(finite, lim, 1.0)
        return jnp.where(finite, safe * jnp.tanh(a / safe), a)

    return apply(smooth, y, limit)


def _delayed(history, d):
    """The commanded torque d periods ago (history newest first), linear in d between whole
    periods and exact at them: (1 - f) u[k - i] + f u[k - i - 1], i = floor(d), f = d - i.

    The floor carries no gradient, so d/dd is u[k - i - 1] - u[k - i] per period: the forward
    difference at whole periods (0 included), where abs and maximum would take one-sided and
    split derivatives. A d within rounding of a whole period (0.0006 s / 0.0002 s is
    2.9999999999999996) counts as it, f then a rounding error below 0; beyond the buffer the
    oldest torque stands (the forward difference at the longest delay is 0).
    """
    tol = 64 * jnp.finfo(jnp.result_type(d, float)).eps * (1 + jnp.abs(d))
    i = jnp.floor(d + tol)
    f = d - i
    last = len(history) - 1
    return sum(jnp.where(j == i, 1 - f, 0.0) * past
               + jnp.where(j == jnp.minimum(i + 1, last), f, 0.0) * past
               for j, past in enumerate(history))


def actuate(actuators: Actuators, memory: ActuatorState, tau, dt, first):
    """The torque one arm's actuators apply over a period: ``(memory, tau_applied)``.

    tau (n,): the torque commanded in this period, N m; dt: the control period, s; first: ()
    bool, the first period.
    """
    history = where(first, (tau,) * actuators.buffer, (tau,) + memory.history[:-1])
    delayed = _delayed(history, actuators.delay / dt)
    previous = where(first, delayed, memory.unsaturated)
    T = actuators.lag
    alpha = apply(lambda T: jnp.where(T > 0, -jnp.expm1(-dt / jnp.where(T > 0, T, 1.0)), 1.0),
                  T)
    lagged = delayed - (1 - alpha) * (delayed - previous)  # exactly ``delayed`` without lag
    step = lagged - previous
    most = actuators.rate_limit * dt
    limited = _clip(step, -most, most)
    y = apply(lambda a, s, lim, p: jnp.where(lim == s, a, p + lim), lagged, step, limited,
              previous)  # exactly ``lagged`` within the rate limit
    # the saturation is a static map on the output: a constant command u settles at
    # tau_max tanh(u / tau_max) (or the clipped u), whatever the lag, rate limit and period
    out = _saturate(actuators.saturation, y, actuators.torque_limit)
    return ActuatorState(history, y), out
