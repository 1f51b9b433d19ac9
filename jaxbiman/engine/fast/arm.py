"""One serial arm on tuples of scalars: the fast counterparts of :mod:`jaxbiman.arms.robot`.

Same conventions as the reference (a chain of fixed placements and z-axis joints, base frame,
Jacobian rows [v; omega]), for any number of joints. The mass
matrix comes from the composite-rigid-body algorithm and the velocity product from the recursive
Newton-Euler algorithm with zero acceleration and no gravity (as in Pinocchio's ``crba`` and
``rnea``), both in the base frame with spatial vectors about the base origin: O(n) and
O(n^2) work instead of the reference's link-Jacobian sums.

=========================  ==================================================================
kernel                     equals (reference in :mod:`jaxbiman.arms.robot`)
=========================  ==================================================================
:func:`constants`          the placements and link parameters of :class:`~jaxbiman.arms.robot.Arm`
:func:`chain`              ``link_frames`` (rotations and origins of frames 0..n)
:func:`ee_jacobian`        ``jacobian``
:func:`point_jacobian`     ``ArmTerms.point_jacobian``
:func:`link_inertias`      ``ArmTerms.links`` (centres of mass, R I R^T)
:func:`mass_and_gravity`   ``mass_matrix``, ``gravity_torque``
:func:`velocity_product`   ``ArmTerms.velocity_product``: C(q, w) w
:func:`velocity_products`  ``velocity_product`` and ``coriolis_times``: C(q, a) a, C(q, a) b
:func:`jacobian_rate_times`  ``jacobian_rate_times``: Jdot(q, w) w
:func:`friction`           ``friction_torque``
=========================  ==================================================================
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp

from .tuples import add, cross, dot, identity, rot, scale, split, sub

__all__ = ["ArmConstants", "Chain", "Links", "constants", "chain", "ee_jacobian",
           "point_jacobian", "link_inertias", "mass_and_gravity", "velocity_product",
           "velocity_products",
           "jacobian_rate_times", "friction"]


class ArmConstants(NamedTuple):
    """Configuration-independent numbers of an arm, as tuples (n entries each)."""

    n: int
    placement_rotation: tuple  # n+1 x rows (3 x 3)
    placement_translation: tuple  # n+1 x (3,)
    offset: tuple
    mass: tuple
    com: tuple  # n x (3,) link frame
    inertia: tuple  # n x rows (3 x 3) link frame, about the centre of mass
    armature: tuple  # Jm G^2
    gear: tuple
    viscous: tuple
    coulomb: tuple  # n x (2,)
    coulomb_velocity: object
    gravity: tuple  # (3,)


def constants(arm, dtype) -> ArmConstants:
    """Unstack a :class:`~jaxbiman.arms.robot.Arm` (cast to ``dtype``) into
    :class:`ArmConstants`."""
    c = lambda x: split(jnp.asarray(x).astype(dtype))
    return ArmConstants(
        n=arm.n, placement_rotation=c(arm.placement_rotation),
        placement_translation=c(arm.placement_translation), offset=c(arm.offset),
        mass=c(arm.mass), com=c(arm.com),
        inertia=c(arm.inertia), armature=c(arm.armature), gear=c(arm.gear_ratio),
        viscous=c(arm.viscous), coulomb=c(arm.coulomb),
        coulomb_velocity=jnp.asarray(arm.coulomb_velocity).astype(dtype),
        gravity=c(arm.gravity))


class Chain(NamedTuple):
    """Frames 0..n: rotations (columns x, y, z) and origins, base frame."""

    rotations: tuple  # n+1 rotations
    origins: tuple  # n+1 (3,) origins, m

    @property
    def axes(self):
        """Joint axes z_j, j = 0..n-1."""
        return tuple(R[2] for R in self.rotations[:-1])


def chain(k: ArmConstants, q, cut=identity) -> Chain:
    """The chain T_0 = P_0, T_i = T_{i-1} Rz(q_i + offset_i) P_i; q a tuple of n angles (rad).
    The chain of ``robot.link_frames``, equal to it to round-off (``tests/test_kernels.py``).

    ``cut`` (identity by default) is applied to the joint sines and cosines and to each frame:
    the engine passes a fusion barrier (:func:`jaxbiman.engine.fast.xla.cut`)."""
    theta = tuple(q[i] + k.offset[i] for i in range(k.n))
    trig = cut((tuple(jnp.cos(x) for x in theta), tuple(jnp.sin(x) for x in theta)))
    F, t = k.placement_rotation, k.placement_translation
    R = tuple(tuple(F[0][r][c] for r in range(3)) for c in range(3))  # columns of P_0
    p = t[0]
    rotations, origins = [R], [p]
    for i in range(k.n):
        ct, st = trig[0][i], trig[1][i]
        x = add(scale(ct, R[0]), scale(st, R[1]))  # R Rz(theta)
        y = sub(scale(ct, R[1]), scale(st, R[0]))
        z = R[2]
        Fi, ti = F[i + 1], t[i + 1]
        p = add(p, add(add(scale(ti[0], x), scale(ti[1], y)), scale(ti[2], z)))  # then P_i
        R = tuple(add(add(scale(Fi[0][c], x), scale(Fi[1][c], y)), scale(Fi[2][c], z))
                  for c in range(3))
        R, p = cut((R, p))  # per link: each frame is computed once, not once per consumer
        rotations.append(R)
        origins.append(p)
    return Chain(tuple(rotations), tuple(origins))


def point_jacobian(ch: Chain, p, upto: int):
    """Columns (v (3,), omega (3,)) of the Jacobian of point p attached to link ``upto``;
    columns of joints >= upto are zero. Returns a tuple of n columns."""
    cols = []
    zero = (jnp.zeros_like(p[0]),) * 3
    for j, (z, o) in enumerate(zip(ch.axes, ch.origins[:-1], strict=True)):
        cols.append((cross(z, sub(p, o)), z) if j < upto else (zero, zero))
    return tuple(cols)


def ee_jacobian(ch: Chain):
    """End-effector Jacobian as n columns (v_j, omega_j) = (z_j x (p_n - o_j), z_j)."""
    return point_jacobian(ch, ch.origins[-1], len(ch.origins) - 1)


class Links(NamedTuple):
    """Per-link mass, centre of mass (base frame) and inertia R I R^T (rows, symmetric)."""

    mass: tuple
    com: tuple
    inertia: tuple


def link_inertias(k: ArmConstants, ch: Chain, cut=identity) -> Links:
    """Centres of mass and R I R^T of every link (``cut`` applied to the result)."""
    coms, inertias = [], []
    for i in range(k.n):
        R, o = ch.rotations[i + 1], ch.origins[i + 1]
        coms.append(add(rot(R, k.com[i]), o))
        Ii = k.inertia[i]
        # columns of I R^T are I (R^T e_c) = I (row c of R); then R (.) gives R I R^T column c
        rows_R = tuple(tuple(R[col][r] for col in range(3)) for r in range(3))  # row r of R
        IRt = [tuple(dot(Ii[a], rows_R[c]) for a in range(3)) for c in range(3)]  # column c
        cols = [rot(R, IRt[c]) for c in range(3)]
        inertias.append(tuple(tuple(cols[c][r] for c in range(3)) for r in range(3)))
    return Links(k.mass, *cut((tuple(coms), tuple(inertias))))


def _inertia_times(links: Links, i: int, omega, v):
    """Spatial momentum (angular about the base origin, linear) of link i moving with spatial
    velocity (omega, v_O); also for spatial accelerations."""
    m, c, I = links.mass[i], links.com[i], links.inertia[i]
    linear = scale(m, add(v, cross(omega, c)))  # m (v_O + omega x c)
    angular = add(tuple(dot(row, omega) for row in I), cross(c, linear))
    return angular, linear


def mass_and_gravity(k: ArmConstants, ch: Chain, links: Links, cut=identity):
    """M(q) (rows, n x n, armature on the diagonal) by the composite-rigid-body algorithm and
    G(q) (n,) from the composite centres of mass. Equals ``robot.mass_matrix`` and
    ``robot.gravity_torque``. ``cut`` is applied to each composite inertia."""
    n = k.n
    z, o = ch.axes, ch.origins[:-1]
    # composite mass, first moment and rotational inertia about the base origin of links j..n-1
    comp = [None] * n
    acc = None
    for i in reversed(range(n)):
        m, c, I = links.mass[i], links.com[i], links.inertia[i]
        mc = scale(m, c)
        cc = dot(c, c)
        IO = tuple(tuple(I[r][s] + m * ((cc if r == s else 0.0) - c[r] * c[s]) for s in range(3))
                   for r in range(3))  # I_c - m [c]x^2
        if acc is not None:
            m = m + acc[0]
            mc = add(mc, acc[1])
            IO = tuple(add(IO[r], acc[2][r]) for r in range(3))
        acc = comp[i] = cut((m, mc, IO))
    M = [[None] * n for _ in range(n)]
    G = []
    for j in range(n):
        mj, mcj, IOj = comp[j]
        w, v = z[j], cross(o[j], z[j])  # motion subspace S_j about the base origin
        f_lin = add(scale(mj, v), cross(w, mcj))  # composite inertia times S_j
        f_ang = add(tuple(dot(row, w) for row in IOj), cross(mcj, v))
        for i in range(j + 1):
            Mij = dot(z[i], f_ang) + dot(cross(o[i], z[i]), f_lin)
            M[i][j] = M[j][i] = Mij
        M[j][j] = M[j][j] + k.armature[j]
        G.append(-dot(z[j], cross(sub(mcj, scale(mj, o[j])), k.gravity)))
    return tuple(tuple(r) for r in M), tuple(G)


def velocity_product(ch: Chain, links: Links, w, cut=identity):
    """h(w) = C(q, w) w (n,) by RNEA with zero acceleration and no gravity; equals
    ``robot.ArmTerms.velocity_product``. ``cut`` is applied to each link's velocity and
    acceleration and to the link forces."""
    n = len(w)
    z, o = ch.axes, ch.origins[:-1]
    zero = (jnp.zeros_like(w[0]),) * 3
    omega, v, alpha, a = zero, zero, zero, zero
    forces = []
    for i in range(n):
        sw = scale(w[i], z[i])
        sv = cross(o[i], sw)
        omega, v = add(omega, sw), add(v, sv)  # V_i = V_{i-1} + S_i w_i
        alpha = add(alpha, cross(omega, sw))  # A_i = A_{i-1} + V_i x S_i w_i
        a = add(a, add(cross(omega, sv), cross(v, sw)))
        omega, v, alpha, a = cut((omega, v, alpha, a))
        n_a, f_a = _inertia_times(links, i, alpha, a)
        n_v, f_v = _inertia_times(links, i, omega, v)
        # f_i = I A + V x* (I V)
        forces.append((add(n_a, add(cross(omega, n_v), cross(v, f_v))),
                       add(f_a, cross(omega, f_v))))
    return _joint_torques(z, o, cut(forces))


def velocity_products(ch: Chain, links: Links, a, b, cut=identity):
    """``(C(q, a) a, C(q, a) b)`` (n,) each, C the Christoffel form, in one RNEA pass: the
    quadratic h(w) = C(q, w) w at ``a`` and its symmetric bilinear form
    h(a, b) = (h(a + b) - h(a) - h(b)) / 2 (which equals C(q, a) b because the Christoffel
    symbols are symmetric), every product of two velocity terms X(w) Y(w) taken as
    (X(a) Y(b) + X(b) Y(a)) / 2. Equals ``robot.ArmTerms.velocity_product`` and
    ``coriolis_times``, and costs about two passes of :func:`velocity_product` where the
    polarisation costs three. ``cut`` is applied per link and to the link forces."""
    n = len(a)
    z, o = ch.axes, ch.origins[:-1]
    zero = (jnp.zeros_like(a[0]),) * 3
    half = lambda x, y: scale(0.5, add(x, y))
    om_a, v_a, om_b, v_b = zero, zero, zero, zero
    al_a, ac_a, al_ab, ac_ab = zero, zero, zero, zero
    forces_a, forces_ab = [], []
    for i in range(n):
        sw_a, sw_b = scale(a[i], z[i]), scale(b[i], z[i])
        sv_a, sv_b = cross(o[i], sw_a), cross(o[i], sw_b)
        om_a, v_a = add(om_a, sw_a), add(v_a, sv_a)  # V_i = V_{i-1} + S_i w_i
        om_b, v_b = add(om_b, sw_b), add(v_b, sv_b)
        al_a = add(al_a, cross(om_a, sw_a))  # A_i = A_{i-1} + V_i x S_i w_i
        ac_a = add(ac_a, add(cross(om_a, sv_a), cross(v_a, sw_a)))
        al_ab = add(al_ab, half(cross(om_a, sw_b), cross(om_b, sw_a)))
        ac_ab = add(ac_ab, half(add(cross(om_a, sv_b), cross(v_a, sw_b)),
                                add(cross(om_b, sv_a), cross(v_b, sw_a))))
        om_a, v_a, om_b, v_b, al_a, ac_a, al_ab, ac_ab = cut(
            (om_a, v_a, om_b, v_b, al_a, ac_a, al_ab, ac_ab))
        n_a, f_a = _inertia_times(links, i, al_a, ac_a)
        n_ab, f_ab = _inertia_times(links, i, al_ab, ac_ab)
        nv_a, fv_a = _inertia_times(links, i, om_a, v_a)
        nv_b, fv_b = _inertia_times(links, i, om_b, v_b)
        # f_i = I A + V x* (I V)
        forces_a.append((add(n_a, add(cross(om_a, nv_a), cross(v_a, fv_a))),
                         add(f_a, cross(om_a, fv_a))))
        forces_ab.append((add(n_ab, half(add(cross(om_a, nv_b), cross(v_a, fv_b)),
                                         add(cross(om_b, nv_a), cross(v_b, fv_a)))),
                          add(f_ab, half(cross(om_a, fv_b), cross(om_b, fv_a)))))
    forces_a, forces_ab = cut((forces_a, forces_ab))
    return _joint_torques(z, o, forces_a), _joint_torques(z, o, forces_ab)


def _joint_torques(z, o, forces):
    """tau_i = S_i . F_i with F_i the sum of the link forces from i to the tip."""
    tau = [None] * len(forces)
    acc = None
    for i in reversed(range(len(forces))):
        acc = forces[i] if acc is None else (add(acc[0], forces[i][0]), add(acc[1], forces[i][1]))
        tau[i] = dot(z[i], sub(acc[0], cross(o[i], acc[1])))  # S_i . F_i
    return tuple(tau)


def jacobian_rate_times(ch: Chain, w):
    """Jdot(q, w) w (6,) of the end-effector Jacobian; equals ``robot.jacobian_rate_times``."""
    z, o, p = ch.axes, ch.origins[:-1], ch.origins[-1]
    n = len(w)
    zero = (jnp.zeros_like(w[0]),) * 3
    omega = zero  # angular velocity of frame j (carried by joints k < j)
    o_dot = zero  # velocity of origin j
    zdots, odots = [], []
    for j in range(n):
        if j > 0:
            o_dot = add(o_dot, cross(omega, sub(o[j], o[j - 1])))
        zdots.append(cross(omega, z[j]))
        odots.append(o_dot)
        omega = add(omega, scale(w[j], z[j]))
    p_dot = add(o_dot, cross(omega, sub(p, o[-1])))
    lin, ang = zero, zero
    for j in range(n):
        jv = add(cross(zdots[j], sub(p, o[j])), cross(z[j], sub(p_dot, odots[j])))
        lin = add(lin, scale(w[j], jv))
        ang = add(ang, scale(w[j], zdots[j]))
    return lin + ang


def friction(k: ArmConstants, qd):
    """Joint friction (n,) G^2 B qd + |G| Tc(qd) with the smooth sign; equals
    ``robot.friction_torque``."""
    out = []
    for i in range(k.n):
        s = jnp.tanh(qd[i] / k.coulomb_velocity)
        tp, tn = k.coulomb[i]
        coulomb = s * (0.5 * (tp - tn) + 0.5 * (tp + tn) * s)
        out.append(k.gear[i] ** 2 * k.viscous[i] * qd[i] + jnp.abs(k.gear[i]) * coulomb)
    return tuple(out)

