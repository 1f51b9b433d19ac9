"""The fast backend of the control step (:mod:`jaxbiman.engine.step`): tuples of scalars.

Every small vector and matrix is a :class:`~jaxbiman.core.algebra.Vec` of scalar ``jnp`` values, the
two arms are unrolled (a per-arm value is a pytree whose first ``Vec`` on every path holds the
two arms), the arm terms are :mod:`.arm`'s O(n) recursions (an independent algorithm, tested
equal to :mod:`jaxbiman.arms.robot`), the solves :mod:`.tuples`' Cholesky, and each stage's values
pass through the fusion cuts of :mod:`.xla`. Equals the
reference backend, :mod:`jaxbiman.engine.arrays`.

The layout's converters at the engine's boundary: :func:`prepare` (the reference's constants
in this layout), :func:`to_state` and :func:`merge_tree` (arrays in and out).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ...core.algebra import Vec, concat, merge, rotation_error, split, vec
from ...models import trajectory
from ..step import Kinematics, Prepared
from . import arm as K
from .tuples import cho_solve, cholesky
from .xla import cut

__all__ = ["PAIR", "Tuples", "prepare", "to_state", "split_tree", "merge_tree"]

PAIR = (0, 1)  # the two arms, by index


def split_tree(tree):
    """Every array leaf of ``tree`` (a state, an accumulator, a model) split into the Vec
    layout; the tree's classes stay."""
    return jax.tree_util.tree_map(split, tree)


def merge_tree(tree):
    """Inverse of :func:`split_tree`, and of :func:`to_state` for per-arm values: every Vec of
    ``tree`` merged into an array (a log row, an accumulator, a state)."""
    return jax.tree_util.tree_map(merge, tree, is_leaf=lambda x: isinstance(x, Vec))


def _per_arm(tree):
    """Arrays with a leading axis 2 -> per-arm values of this layout."""
    return jax.tree_util.tree_map(lambda x: Vec((split(x[0]), split(x[1]))), tree)


def to_state(state):
    """A ``step.SimState`` of arrays (arms on the leading axis) in this layout."""
    return state._replace(q=split(state.q), qd=split(state.qd), ball=split_tree(state.ball),
                          control=_per_arm(state.control), reference=split(state.reference),
                          hardware=_per_arm(state.hardware))


def prepare(a: Prepared) -> Prepared:
    """The reference backend's constants ``a`` (``arrays.prepare``) in this layout; floating
    leaves take the rollout's dtype, integers (a seed) stay integers. The scenario's models
    keep their classes: only their array leaves are split."""
    dtype = a.dtype
    lay = lambda tree: split_tree(jax.tree_util.tree_map(
        lambda x: jnp.asarray(x).astype(dtype) if jnp.issubdtype(jnp.result_type(x),
                                                                  jnp.floating) else x, tree))
    arms = Vec(K.constants(jax.tree_util.tree_map(lambda x, i=i: x[i], a.arms), dtype)
               for i in PAIR)
    return a._replace(
        arms=arms, bases=split(a.bases), p0=split(a.p0), x0=split(a.x0),
        R0=split(a.R0), R_rel=split(a.R_rel), axis=split(a.axis),
        posture=split(a.posture.astype(dtype)), dt=jnp.asarray(a.dt).astype(dtype),
        controller=lay(a.controller), ball=lay(a.ball), vibration=lay(a.vibration),
        push=lay(a.push), limits=lay(a.limits), trajectory=lay(a.trajectory),
        redundancy=lay(a.redundancy), sensors=lay(a.sensors), actuators=lay(a.actuators))


def _rows(J):
    """Jacobian columns (v_j, omega_j) of :mod:`.arm` -> a (6, n) Vec matrix (no arithmetic)."""
    return Vec(Vec(col[r // 3][r % 3] for col in J) for r in range(6))


def _rotation(columns):
    """A rotation of :mod:`.arm` (its three columns) -> a (3, 3) Vec matrix of rows (no
    arithmetic)."""
    return Vec(Vec(col[r] for col in columns) for r in range(3))


class Tuples:
    """The tuple backend (see :class:`jaxbiman.engine.step.Backend`); ``token`` is the scan's
    loop-carried predicate of the fusion cuts (:func:`.xla.token`)."""

    def __init__(self, token):
        self.token = token

    def cut(self, values):
        return cut(values, self.token)

    @staticmethod
    def each(fn, *per_arm):
        def arm(i):
            take = lambda v: v[i] if isinstance(v, Vec) else _not_per_arm(v)
            return fn(*jax.tree_util.tree_map(take, per_arm, is_leaf=lambda x: isinstance(x, Vec)))

        left, right = arm(0), arm(1)
        zip_ = lambda a, b: jax.tree_util.tree_map(lambda x, y: Vec((x, y)), a, b,
                                                   is_leaf=lambda x: isinstance(x, Vec))
        if type(left) is tuple:  # several results: one per-arm value each
            return tuple(zip_(a, b) for a, b in zip(left, right, strict=True))
        return zip_(left, right)

    @staticmethod
    def pair(left, right):
        return Vec((left, right))

    @staticmethod
    def layout(array):
        return split(array)

    def joint_reference(self, p: Prepared, k, p0, R0, posture, q_pred, t, path):
        """``trajectory.resolved_rates`` with this backend's J^-1 (equals
        ``trajectory.joint_reference_step`` for an unrotated base)."""
        c = self.cut
        p_ref, v, a = path
        ch = K.chain(k, q_pred, c)
        J = _rows(K.ee_jacobian(ch))
        rot_err = rotation_error(_rotation(ch.rotations[-1]), R0)
        pose_err = concat(p0 + p_ref - vec(ch.origins[-1]), -rot_err)
        trajectory.check_joints(k.n)
        zero = Vec(jnp.zeros_like(x) for x in v)

        def gram_factor(A):  # the SPD factorisation, with the cuts
            factor = c(cholesky(c(tuple(map(tuple, A)))))
            return lambda b: Vec(cho_solve(factor, tuple(b), c))

        solve, rates = trajectory.jacobian_inverse(J, gram_factor, p.redundancy)
        null = None if rates is None else (rates, posture)
        jdot = lambda w: vec(K.jacobian_rate_times(ch, tuple(w)))
        return trajectory.resolved_rates(q_pred, solve, jdot, pose_err, concat(v, zero),
                                         concat(a, zero), p.dt, null)

    def kinematics(self, k, q) -> Kinematics:
        ch = K.chain(k, q, self.cut)
        links = K.link_inertias(k, ch, self.cut)
        M, G = K.mass_and_gravity(k, ch, links, self.cut)
        return Kinematics(vec(ch.origins[-1]), _rotation(ch.rotations[-1]),
                          _rows(K.ee_jacobian(ch)),
                          vec(M), vec(G), (ch, links))

    def hand(self, k, q):
        ch = K.chain(k, q, self.cut)
        return vec(ch.origins[-1]), _rotation(ch.rotations[-1])

    def velocity_products(self, kin: Kinematics, a, b):
        ch, links = kin.terms
        return tuple(map(vec, K.velocity_products(ch, links, tuple(a), tuple(b), self.cut)))

    def velocity_product(self, kin: Kinematics, w):
        ch, links = kin.terms
        return vec(K.velocity_product(ch, links, tuple(w), self.cut))

    @staticmethod
    def point_jacobian(kin: Kinematics, link):
        ch = kin.terms[0]
        return _rows(K.point_jacobian(ch, ch.origins[link], link))

    @staticmethod
    def friction(k, qd):
        return vec(K.friction(k, qd))

    def solver(self, M):
        def solve(rhs):
            factor, rhs = self.cut((cholesky(M), tuple(rhs)))
            return Vec(cho_solve(factor, rhs, self.cut))

        return solve


def _not_per_arm(v):
    raise TypeError(f"each: an argument holds {type(v).__name__} where a per-arm value (a Vec "
                    "of the two arms) was expected")
