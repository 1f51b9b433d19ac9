"""When a run fails, and how: the one home of the failure codes, the limits and the checks.

The ball is *dropped* when the hands are 2r apart; a run is *unstable* when its state turns
non-finite or leaves :class:`Limits`. :func:`detect` is written in :mod:`jaxbiman.core.algebra`, so
both engines run it; failures are data (flags and codes), never exceptions.

Each check also gives a *margin*, the step's distance to failure as a fraction of its limit:
``min(1 - d / 2r, 1 - max|qd| / qd_max, 1 - ||x - x*|| / e_max)`` (d: hand distance after the
step). It is positive while the step holds and <= 0 on the step that fails, and, being a hard
minimum of continuous functions of the state, continuous in every parameter across the boundary
(``Summary.failure_margin`` takes its minimum over the live steps;
:mod:`jaxbiman.studies.boundaries` finds its root). A non-finite state has margin -1.
"""

from __future__ import annotations

import dataclasses
from functools import reduce
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..core.algebra import apply, max_all, norm, safe_sqrt, sum_last
from ..core.fields import param

__all__ = ["NONE", "DROPPED", "UNSTABLE", "FAILURE_NAMES", "Limits", "Verdict", "detect"]

NONE, DROPPED, UNSTABLE = 0, 1, 2
#: failure codes in logs and summaries.
FAILURE_NAMES = {NONE: None, DROPPED: "dropped", UNSTABLE: "unstable"}


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Limits:
    """Bounds past which a run is declared unstable (checked every control step).

    Attributes:
        max_joint_speed: () largest |qd| of any joint, rad/s.
        max_position_error: () largest hand position error ||x - x*||, m.
    """

    max_joint_speed: jax.Array = param(20.0, unit="rad/s", low=0.0, low_open=True)
    max_position_error: jax.Array = param(0.5, unit="m", low=0.0, low_open=True)


class Verdict(NamedTuple):
    """Outcome of one control step's checks (scalars)."""

    accept: jax.Array  # bool: keep the new state (alive and within the limits)
    alive: jax.Array  # bool: alive after the step
    failed_now: jax.Array  # bool: this step failed
    code: jax.Array  # int32: DROPPED or UNSTABLE (meaningful where failed_now)
    failure_margin: jax.Array  # float: distance to failure, fraction of the limit (<= 0: fails)


def detect(limits: Limits, radius, alive, state, qd, hands, e_x) -> Verdict:
    """Checks after the physics of a control period.

    Args:
        limits: the bounds; radius: () ball radius r, m; alive: () bool before the step.
        state: the new state's numbers (any pytree: q, qd, ball), checked for finiteness.
        qd: (2, n) new joint rates; hands: (2, 3) new hand positions, world, m.
        e_x: (2, 6) the step's task errors (its position part is checked).
    """
    finite = reduce(lambda a, b: a & b,
                    [jnp.all(jnp.isfinite(x)) for x in jax.tree_util.tree_leaves(state)])
    position_error = max_all(apply(safe_sqrt, sum_last(e_x[..., :3] ** 2)))  # 0 at t = 0
    distance, speed = norm(hands[1] - hands[0]), max_all(abs(qd))
    unstable = (~finite) | (speed > limits.max_joint_speed)
    unstable |= position_error > limits.max_position_error
    dropped = distance >= 2 * radius
    margin = jnp.minimum(jnp.minimum(1 - distance / (2 * radius),
                                     1 - speed / limits.max_joint_speed),
                         1 - position_error / limits.max_position_error)
    margin = jnp.where(finite & jnp.isfinite(margin), margin, -1.0)
    code = jnp.where(unstable, UNSTABLE, DROPPED).astype(jnp.int32)
    # keep the last state within the limits: a blown-up state, even a finite one, would feed
    # inf/nan into the frozen steps' derivatives and so into every gradient
    return Verdict(alive & ~unstable, alive & ~(unstable | dropped), alive & (unstable | dropped),
                   code, margin)
