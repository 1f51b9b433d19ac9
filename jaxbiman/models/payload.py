"""The carried object: a ball modelled as a mass between two spring-dampers, eqs. (1)-(5).

Pure maths, world frame. The paper's eqs. (1), (4) and (5) disagree on signs and geometry
(PAPER_NOTES 2-4); jaxbiman derives the forces once from one physical picture:

* the left hand sits at smaller coordinate along the grasp axis ``u`` (world +y), as in eq. (13);
* each hand is joined to the ball's centre by a linear spring-damper of rest length ``l`` along
  ``u``; compressed springs push the hands apart;
* the ball obeys Newton's second law with the reaction of both, eq. (2); gravity on the ball is
  ignored (Sec. IV-A, "as if the object is moving on top of a table").
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax

from ..core.fields import param

__all__ = ["Ball", "BallState", "hand_forces"]


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Ball:
    """Mass-spring-damper object (the paper leaves m, k, d and l unstated; PAPER_NOTES 5).

    Attributes:
        mass: () ball mass m, kg.
        stiffness: () spring constant k of each hand-ball spring, N/m.
        damping: () damping d of each hand-ball damper, N s/m.
        natural_length: () rest length l of each spring, centre to hand, m.
        radius: () ball radius r, m; the ball is dropped once the hands are 2r apart.
    """

    mass: jax.Array = param(1.0, unit="kg", low=0.0, low_open=True)
    stiffness: jax.Array = param(1000.0, unit="N/m", low=0.0)
    damping: jax.Array = param(10.0, unit="N s/m", low=0.0)
    natural_length: jax.Array = param(0.25, unit="m", low=0.0, low_open=True)
    radius: jax.Array = param(0.25, unit="m", low=0.0, low_open=True)


class BallState(NamedTuple):
    """Position (3,) m and velocity (3,) m/s of the ball's centre, world frame."""

    position: jax.Array
    velocity: jax.Array


def hand_forces(ball: Ball, state: BallState, x_left, x_right, v_left, v_right, axis):
    """Forces of the ball on each hand and the ball's acceleration, eqs. (1)-(3), (5).

    Args:
        ball: object parameters.
        state: ball centre position and velocity, (3,) each.
        x_left, x_right: hand positions (3,), m.
        v_left, v_right: hand velocities (3,), m/s.
        axis: (3,) unit grasp axis from the left hand to the right hand.

    Written in :mod:`jaxbiman.core.algebra` (arrays or ``Vec``): both engines run it.

    Returns:
        ``(f_left, f_right, accel)``: forces (3,) N on the left and right hands and the ball's
        acceleration (3,) m/s^2.
    """
    k, d, l = ball.stiffness, ball.damping, ball.natural_length
    x_m, v_m = state.position, state.velocity
    # eq. (1)/(5) with one consistent sign convention: spring from the hand's rest point.
    f_left = -k * (x_left - (x_m - l * axis)) - d * (v_left - v_m)
    f_right = -k * (x_right - (x_m + l * axis)) - d * (v_right - v_m)
    accel = -(f_left + f_right) / ball.mass  # eq. (2): -m Xdd_m = F_L + F_R
    return f_left, f_right, accel
