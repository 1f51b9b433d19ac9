"""The biomimetic adaptation law, written once for task space and joint space.

Feedforward F, stiffness K and damping D are driven by a sliding error eps = ed + kappa e and
decay with the forgetting factor gamma, eqs. (17), (18), (20), (32):

    dF = Gamma (Q_F eps        - gamma F)
    dK = Gamma (Q_K eps e^T    - gamma K)
    dD = Gamma (Q_D eps ed^T   - gamma D),     gamma = a / (1 + b ||eps||^2)

``Gamma`` is a row mask (eq. (32)); all ones gives eqs. (17)/(20). As printed, the law is a
per-step difference whose forgetting term uses the *new* value (PAPER_NOTES 6). jaxbiman solves
that implicit update exactly. With ``h`` the step scale:

    X(t) = (X(t - dt) + h Gamma Q (.)) / (1 + h gamma Gamma)

``form='per_step'`` (h = 1, the paper as written: Q per control step) or ``form='continuous'``
(h = dt: the rate law dX/dt = Q (.) - gamma X, Q per second, backward Euler).
Eq. (20) omits the transpose on eps_x e_x; jaxbiman uses the outer product as in eq. (17)
(PAPER_NOTES 7), so off-diagonal and negative diagonal entries of K and D can appear;
``product='diagonal'`` reads it element-wise instead (K and D stay diagonal, entry i driven by
eps_i e_i).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from .linalg import mv

__all__ = ["AdaptiveLaw", "AdaptiveState", "FORMS", "PRODUCTS", "init", "forgetting", "update",
           "feedback"]

FORMS = ("per_step", "continuous")
#: eq. (20)'s eps_x e_x: the outer product eps e^T (as eq. (17)) or element-wise (diagonal K, D).
PRODUCTS = ("outer", "diagonal")


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class AdaptiveLaw:
    """Gains of one adaptive law (task space or joint space); diagonal gains as vectors.

    Attributes:
        q_force: (n,) Q_F or Q_tau, feedforward gain (per step, or per second when continuous).
        q_stiffness: (n,) Q_K (or Q_Kx), stiffness gain.
        q_damping: (n,) Q_D (or Q_Dx), damping gain.
        a: () forgetting factor numerator, eq. (18) (per step, or 1/s when continuous).
        b: () forgetting factor shape, eq. (18), 1/|eps|^2.
        mask: (n,) row mask Gamma, eq. (32); ones for the full law.
        form: static, ``'per_step'`` or ``'continuous'``.
        product: static, ``'outer'`` (eps e^T, K and D full) or ``'diagonal'`` (eps_i e_i).
    """

    q_force: jax.Array
    q_stiffness: jax.Array
    q_damping: jax.Array
    a: jax.Array = 0.2
    b: jax.Array = 3.0
    mask: jax.Array = dataclasses.field(default_factory=lambda: jnp.ones(6))
    form: str = dataclasses.field(default="per_step", metadata=dict(static=True))
    product: str = dataclasses.field(default="outer", metadata=dict(static=True))


class AdaptiveState(NamedTuple):
    """Adapted terms: feedforward (n,), stiffness (n, n), damping (n, n), in the law's units."""

    force: jax.Array
    stiffness: jax.Array
    damping: jax.Array


def init(n: int, dtype=float) -> AdaptiveState:
    """Zero initial state, K(0) = D(0) = 0 (Sec. III-B)."""
    return AdaptiveState(jnp.zeros(n, dtype), jnp.zeros((n, n), dtype), jnp.zeros((n, n), dtype))


def forgetting(eps, a, b):
    """Forgetting factor gamma = a / (1 + b ||eps||^2), eq. (18)."""
    return a / (1.0 + b * jnp.sum(eps**2))


def update(law: AdaptiveLaw, state: AdaptiveState, e, ed, eps, dt) -> AdaptiveState:
    """One step of eqs. (17)/(20)/(32): the new F, K, D from errors e, ed, eps (n,) each.

    ``dt`` is the control period in s (used only by ``form='continuous'``).
    """
    if law.form == "per_step":
        h = 1.0
    elif law.form == "continuous":
        h = dt
    else:
        raise ValueError(f"AdaptiveLaw.form must be one of {FORMS}, got {law.form!r}")
    gamma = forgetting(eps, law.a, law.b)  # eq. (18)
    g = law.mask
    denom = 1.0 + h * gamma * g
    force = (state.force + h * g * law.q_force * eps) / denom  # eq. (17)/(20) feedforward
    if law.product == "outer":
        drive_k = (g * law.q_stiffness)[:, None] * jnp.outer(eps, e)
        drive_d = (g * law.q_damping)[:, None] * jnp.outer(eps, ed)
    elif law.product == "diagonal":
        drive_k = jnp.diag(g * law.q_stiffness * eps * e)
        drive_d = jnp.diag(g * law.q_damping * eps * ed)
    else:
        raise ValueError(f"AdaptiveLaw.product must be one of {PRODUCTS}, got {law.product!r}")
    stiffness = (state.stiffness + h * drive_k) / denom[:, None]  # eq. (17)/(20) stiffness
    damping = (state.damping + h * drive_d) / denom[:, None]  # eq. (17)/(20) damping
    return AdaptiveState(force, stiffness, damping)


def feedback(state: AdaptiveState, e, ed):
    """The adapted force/torque -F - K e - D ed, eqs. (15), (21), (33)."""
    return -state.force - mv(state.stiffness, e) - mv(state.damping, ed)
