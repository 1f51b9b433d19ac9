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

Any adaptive law is an object with the methods the controller calls (:class:`Law`); the paper's
is :class:`AdaptiveLaw`. A law is written once, with the operators and the functions of
:mod:`jaxbiman.core.algebra`, and runs on both engines (docs/EXTENDING.md).
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple, Protocol

import jax
import jax.numpy as jnp

from ..core.algebra import column, diag, dot, mv, outer
from ..core.fields import choice, param

__all__ = ["Law", "AdaptiveLaw", "AdaptiveState", "FORMS", "PRODUCTS", "init", "forgetting",
           "update", "feedback"]

FORMS = ("per_step", "continuous")
#: eq. (20)'s eps_x e_x: the outer product eps e^T (as eq. (17)) or element-wise (diagonal K, D).
PRODUCTS = ("outer", "diagonal")


class AdaptiveState(NamedTuple):
    """Adapted terms: feedforward (n,), stiffness (n, n), damping (n, n), in the law's units."""

    force: jax.Array
    stiffness: jax.Array
    damping: jax.Array


class Law(Protocol):
    """What the controller calls on an adaptive law (task space: n = 6; joint space: the arm's
    joints). A law is a frozen dataclass registered as a pytree: its numbers are leaves (so
    they can be swept and differentiated), its choices static fields. Vectors and matrices
    arrive as arrays or as :class:`jaxbiman.core.algebra.Vec`; write the maths with operators and
    :mod:`jaxbiman.core.algebra` and it runs on both engines."""

    def init(self, n: int, dtype) -> Any:
        """The law's state at t = 0 (any pytree of arrays)."""

    def update(self, state, e, ed, eps, dt) -> Any:
        """The state at t from the state at t - dt and the errors e, ed, eps (n,) at t; dt s."""

    def force(self, state, e, ed):
        """The adaptive force/torque (n,) the law applies at t, e.g. -F - K e - D ed."""

    def terms(self, state) -> AdaptiveState:
        """Feedforward (n,), stiffness (n, n) and damping (n, n) now in force, for the logs."""


def init(n: int, dtype=float) -> AdaptiveState:
    """Zero initial state, K(0) = D(0) = 0 (Sec. III-B)."""
    return AdaptiveState(jnp.zeros(n, dtype), jnp.zeros((n, n), dtype), jnp.zeros((n, n), dtype))


def forgetting(eps, a, b):
    """Forgetting factor gamma = a / (1 + b ||eps||^2), eq. (18)."""
    return a / (1.0 + b * dot(eps, eps))


def feedback(state: AdaptiveState, e, ed):
    """The adapted force/torque -F - K e - D ed, eqs. (15), (21), (33)."""
    return -state.force - mv(state.stiffness, e) - mv(state.damping, ed)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class AdaptiveLaw:
    """The biomimetic law of the paper, eqs. (17)/(18)/(20)/(32); diagonal gains as vectors.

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

    q_force: jax.Array = param(unit="per entry", low=0.0, shape=("dim",))
    q_stiffness: jax.Array = param(unit="per entry", low=0.0, shape=("dim",))
    q_damping: jax.Array = param(unit="per entry", low=0.0, shape=("dim",))
    a: jax.Array = param(0.2, unit="", low=0.0)
    b: jax.Array = param(3.0, unit="", low=0.0)
    mask: jax.Array = param(unit="per entry", low=0.0, shape=("dim",),
                            factory=lambda: jnp.ones(6))
    form: str = choice("per_step", FORMS)
    product: str = choice("outer", PRODUCTS)

    def init(self, n: int, dtype=float) -> AdaptiveState:
        """Zero initial state, K(0) = D(0) = 0 (Sec. III-B)."""
        return init(n, dtype)

    def update(self, state: AdaptiveState, e, ed, eps, dt) -> AdaptiveState:
        """One step of eqs. (17)/(20)/(32): the new F, K, D from errors e, ed, eps (n,) each.

        ``dt`` is the control period in s (used only by ``form='continuous'``).
        """
        h = {"per_step": 1.0, "continuous": dt}[self.form]
        gamma = forgetting(eps, self.a, self.b)  # eq. (18)
        g = self.mask
        denom = 1.0 + h * gamma * g
        force = (state.force + h * g * self.q_force * eps) / denom  # eq. (17)/(20) feedforward
        if self.product == "outer":
            drive_k = column(g * self.q_stiffness) * outer(eps, e)
            drive_d = column(g * self.q_damping) * outer(eps, ed)
        else:  # 'diagonal': K and D stay diagonal, entry i driven by eps_i e_i
            drive_k = diag(g * self.q_stiffness * eps * e)
            drive_d = diag(g * self.q_damping * eps * ed)
        stiffness = (state.stiffness + h * drive_k) / column(denom)  # eq. (17)/(20) stiffness
        damping = (state.damping + h * drive_d) / column(denom)  # eq. (17)/(20) damping
        return AdaptiveState(force, stiffness, damping)

    def force(self, state: AdaptiveState, e, ed):
        """Gamma (-F - K e - D ed), eqs. (15), (21), (33)."""
        return self.mask * feedback(state, e, ed)

    def terms(self, state: AdaptiveState) -> AdaptiveState:
        """The state itself: F, K and D."""
        return state


def update(law: Law, state, e, ed, eps, dt):
    """One step of ``law`` (see :meth:`AdaptiveLaw.update`); e, ed, eps (n,), dt s."""
    return law.update(state, e, ed, eps, dt)
