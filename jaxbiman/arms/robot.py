"""Rigid-body dynamics of a serial chain of revolute joints.

Pure maths: nothing here knows of Pumas, balls or controllers. Every function takes an
:class:`Arm` (an immutable pytree) and one configuration; batch with ``jax.vmap``. An arm is
built from a standard or modified (Craig) Denavit-Hartenberg table (:func:`make_arm`), from
fixed placements (:func:`make_chain`), or from a URDF file (:func:`jaxbiman.arms.urdf.load_urdf`).

Conventions (SI units throughout):

* frame ``i`` (``i = 0..n``): ``T_0 = P_0`` and ``T_i = T_{i-1} Rz(q_i + offset_i) P_i``, with
  fixed placements ``P_i``; joint ``i`` turns about the z axis of frame ``i - 1`` (through its
  origin), and frame ``n`` is the end-effector (tool) frame. Standard DH is
  ``P_0 = I, P_i = Tz(d_i) Tx(a_i) Rx(alpha_i)``, so frame ``i`` is DH frame ``i``;
* link ``i``'s centre of mass and inertia tensor (about the centre of mass) are expressed in
  frame ``i`` (as in Corke's Robotics Toolbox for DH arms);
* the geometric Jacobian has rows ``[v; omega]`` in the base frame, for the origin of the last
  frame;
* gravity is the vector ``arm.gravity`` (default 9.81 m/s^2 along -z of the base);
* motor (armature) inertia adds ``Jm G^2`` to the diagonal of the mass matrix; friction is the
  toolbox's model ``G^2 B qd + |G| Tc(sign qd)`` with a smooth ``tanh`` sign.

The mass matrix is assembled from link Jacobians, ``M = sum_i m_i Jv_i^T Jv_i +
Jw_i^T R_i I_i R_i^T Jw_i``; the Coriolis matrix is built from the Christoffel symbols of ``M``,
whose derivative comes from forward-mode autodiff of the same pass (so ``Mdot - 2C`` is skew).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core.algebra import rotation_error
from ..core.linalg import dot as _dot
from ..core.linalg import mtv as _mtv
from ..core.linalg import mv as _mv
from ..core.linalg import spd_solve as _spd_solve

__all__ = [
    "Arm",
    "ArmTerms",
    "make_arm",
    "make_chain",
    "fkine",
    "jacobian",
    "mass_matrix",
    "coriolis_matrix",
    "gravity_torque",
    "friction_torque",
    "inverse_dynamics",
    "forward_dynamics",
    "arm_terms",
    "link_frames",
    "jacobian_rate_times",
    "rotation_error",
    "point_jacobian",
    "inverse_kinematics",
]


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Arm:
    """A serial chain of n revolute joints. Every field is a pytree leaf (vmap/grad-able).

    Attributes:
        placement_rotation: (n+1, 3, 3) rotations of the fixed placements P_0..P_n: P_0 from
            the base to joint 1's frame, P_i from link i's turned frame to frame i (joint i+1's
            frame, the end-effector frame for i = n).
        placement_translation: (n+1, 3) translations of P_0..P_n, m.
        offset: (n,) joint angle offsets added to q, rad.
        mass: (n,) link masses, kg.
        com: (n, 3) centre of mass of each link in its own frame, m.
        inertia: (n, 3, 3) inertia tensor about the centre of mass, link frame, kg m^2.
        motor_inertia: (n,) rotor inertia Jm seen at the motor, kg m^2.
        gear_ratio: (n,) gear ratio G (motor speed / joint speed), dimensionless.
        viscous: (n,) viscous friction B at the motor, N m s/rad.
        coulomb: (n, 2) Coulomb friction at the motor, [for qd > 0, for qd < 0], N m.
        coulomb_velocity: () joint speed over which the smooth Coulomb sign saturates, rad/s.
        qlim: (n, 2) joint limits [min, max], rad (+-inf: a continuous joint; informational,
            not enforced by the dynamics).
        velocity_limit: (n,) joint speed limits, rad/s (inf: none given; informational).
        effort_limit: (n,) joint torque limits, N m (inf: none given; informational, e.g. for
            :class:`~jaxbiman.models.hardware.Actuators`' ``torque_limit``).
        gravity: (3,) gravitational acceleration in the base frame, m/s^2.
    """

    placement_rotation: jax.Array
    placement_translation: jax.Array
    offset: jax.Array
    mass: jax.Array
    com: jax.Array
    inertia: jax.Array
    motor_inertia: jax.Array
    gear_ratio: jax.Array
    viscous: jax.Array
    coulomb: jax.Array
    coulomb_velocity: jax.Array
    qlim: jax.Array
    velocity_limit: jax.Array
    effort_limit: jax.Array
    gravity: jax.Array

    @property
    def n(self) -> int:
        """Number of joints."""
        return self.mass.shape[-1]

    @property
    def armature(self) -> jax.Array:
        """(n,) reflected motor inertia Jm G^2 at the joint, kg m^2."""
        return self.motor_inertia * self.gear_ratio**2


def _rot_x(alpha):
    c, s = np.cos(alpha), np.sin(alpha)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def make_arm(
    *,
    d,
    a,
    alpha,
    mass,
    com,
    inertia,
    convention: str = "standard",
    tool=None,
    **kwargs,
) -> Arm:
    """Build an :class:`Arm` from a Denavit-Hartenberg table (n rows).

    Args:
        d, a, alpha: (n,) link offsets (m), lengths (m) and twists (rad). ``convention``
            ``"standard"``: row i is frame i's ``Rz(theta_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``;
            ``"modified"`` (Craig): row i is ``Rx(alpha_{i-1}) Tx(a_{i-1}) Rz(theta_i) Tz(d_i)``.
        mass, com, inertia: link masses (n,) kg, centres of mass (n, 3) m and inertias about
            the centre of mass (n, 3, 3) kg m^2, each in its link's DH frame.
        tool: optional (4, 4) fixed pose of the end-effector in the last DH frame.
        **kwargs: the other fields of :func:`make_chain` (offset, motor_inertia, ...).

    The result is the chain of :func:`make_chain`: in the standard convention its frames are
    the DH frames, so every link's numbers are kept as given.
    """
    d = np.asarray(d, dtype=np.float64)
    if d.ndim != 1 or d.shape[0] == 0:
        raise ValueError(f"Arm.d must be a non-empty 1-D array of link offsets, got {d.shape}")
    n = d.shape[0]
    a, alpha = np.asarray(a, np.float64), np.asarray(alpha, np.float64)
    for name, x in (("a", a), ("alpha", alpha)):
        if x.shape != (n,):
            raise ValueError(f"Arm.{name} must have shape ({n},), got {x.shape}")
    tool = np.eye(4) if tool is None else np.asarray(tool, np.float64)
    if tool.shape != (4, 4):
        raise ValueError(f"Arm tool must be a (4, 4) pose, got shape {tool.shape}")
    com, inertia = np.asarray(com, np.float64), np.asarray(inertia, np.float64)
    if com.shape != (n, 3) or inertia.shape != (n, 3, 3):
        raise ValueError(f"Arm.com and Arm.inertia must have shapes ({n}, 3) and ({n}, 3, 3), "
                         f"got {com.shape} and {inertia.shape}")
    if convention == "standard":
        rot = [np.eye(3)] + [_rot_x(x) for x in alpha]
        trans = [np.zeros(3)] + [np.array([a[i], 0.0, d[i]]) for i in range(n)]
        if not np.array_equal(tool, np.eye(4)):  # frame n is the tool: link n's numbers move
            Rt, pt = tool[:3, :3], tool[:3, 3]
            trans[-1] = rot[-1] @ pt + trans[-1]
            rot[-1] = rot[-1] @ Rt
            com, inertia = com.copy(), inertia.copy()
            com[-1] = Rt.T @ (com[-1] - pt)
            inertia[-1] = Rt.T @ inertia[-1] @ Rt
        return make_chain(placement_rotation=rot, placement_translation=trans, mass=mass,
                          com=com, inertia=inertia, **kwargs)
    if convention == "modified":
        # T_i = T_{i-1} Rx(alpha_{i-1}) Tx(a_{i-1}) Rz(theta_i) Tz(d_i): frame i of the chain is
        # joint i+1's frame Rx(alpha_i) Tx(a_i) Tz(d_{i+1}) after DH frame i, so each link's
        # numbers move from DH frame i into it.
        rot = [_rot_x(alpha[0])] + [_rot_x(alpha[i + 1]) for i in range(n - 1)] + [tool[:3, :3]]
        trans = [np.array([a[i], 0.0, 0.0]) + _rot_x(alpha[i]) @ [0.0, 0.0, d[i]]
                 for i in range(n)]
        trans += [tool[:3, 3]]
        com = np.stack([rot[i + 1].T @ (com[i] - trans[i + 1]) for i in range(n)])
        inertia = np.stack([rot[i + 1].T @ inertia[i] @ rot[i + 1] for i in range(n)])
        return make_chain(placement_rotation=rot, placement_translation=trans, mass=mass,
                          com=com, inertia=inertia, **kwargs)
    raise ValueError(f"Arm convention must be 'standard' or 'modified', got {convention!r}")


def make_chain(
    *,
    placement_rotation,
    placement_translation,
    mass,
    com,
    inertia,
    offset=None,
    motor_inertia=None,
    gear_ratio=None,
    viscous=None,
    coulomb=None,
    coulomb_velocity=0.01,
    qlim=None,
    velocity_limit=None,
    effort_limit=None,
    gravity=(0.0, 0.0, -9.81),
) -> Arm:
    """Build and validate an :class:`Arm` from its fixed placements (float64, array-likes).

    Args:
        placement_rotation: (n+1, 3, 3) rotations of P_0..P_n (see :class:`Arm`).
        placement_translation: (n+1, 3) translations of P_0..P_n, m.
        mass, com, inertia: (n,) kg, (n, 3) m and (n, 3, 3) kg m^2, link i's in frame i.
        the rest: the :class:`Arm` fields of the same names (defaults: no offset, armature,
            friction or limits; gear ratio 1).

    Raises:
        ValueError: naming the link and the field when a shape is wrong, a placement is not a
            rotation, a mass is negative or an inertia tensor is not symmetric positive
            semi-definite.
    """
    mass_ = np.asarray(mass, dtype=np.float64)
    if mass_.ndim != 1 or mass_.shape[0] == 0:
        raise ValueError(f"Arm.mass must be a non-empty 1-D array of link masses, got "
                         f"{mass_.shape}")
    n = mass_.shape[0]

    def vec(name, x, shape, default=0.0, finite=True):
        x = np.full(shape, default, dtype=np.float64) if x is None else np.asarray(x, np.float64)
        if x.shape != shape:
            raise ValueError(f"Arm.{name} must have shape {shape}, got {x.shape}")
        if (not np.all(np.isfinite(x))) if finite else np.any(np.isnan(x)):
            raise ValueError(f"Arm.{name} must be {'finite' if finite else 'a number'}, got {x}")
        return x

    fields = dict(
        placement_rotation=vec("placement_rotation", placement_rotation, (n + 1, 3, 3)),
        placement_translation=vec("placement_translation", placement_translation, (n + 1, 3)),
        offset=vec("offset", offset, (n,)),
        mass=vec("mass", mass_, (n,)),
        com=vec("com", com, (n, 3)),
        inertia=vec("inertia", inertia, (n, 3, 3)),
        motor_inertia=vec("motor_inertia", motor_inertia, (n,)),
        gear_ratio=vec("gear_ratio", gear_ratio, (n,), default=1.0),
        viscous=vec("viscous", viscous, (n,)),
        coulomb=vec("coulomb", coulomb, (n, 2)),
        coulomb_velocity=vec("coulomb_velocity", coulomb_velocity, ()),
        qlim=vec("qlim", np.tile([-np.pi, np.pi], (n, 1)) if qlim is None else qlim, (n, 2),
                 finite=False),
        velocity_limit=vec("velocity_limit", velocity_limit, (n,), np.inf, finite=False),
        effort_limit=vec("effort_limit", effort_limit, (n,), np.inf, finite=False),
        gravity=vec("gravity", gravity, (3,)),
    )
    for i, R in enumerate(fields["placement_rotation"]):
        if not (np.allclose(R.T @ R, np.eye(3), atol=1e-9) and np.linalg.det(R) > 0):
            raise ValueError(f"Arm.placement_rotation {i} (P_{i}) must be a rotation matrix "
                             f"(R^T R = I, det R = +1), got {R.tolist()}")
    for i in range(n):
        link = f"link {i + 1}"
        if fields["mass"][i] < 0:
            raise ValueError(f"Arm.mass of {link} must be >= 0 kg, got {fields['mass'][i]}")
        inertia_i = fields["inertia"][i]
        if not np.allclose(inertia_i, inertia_i.T, atol=1e-12):
            raise ValueError(f"Arm.inertia of {link} must be symmetric, got {inertia_i.tolist()}")
        eig = np.linalg.eigvalsh(inertia_i)
        if eig.min() < -1e-12:
            raise ValueError(
                f"Arm.inertia of {link} must be positive semi-definite (eigenvalues >= 0 kg m^2), "
                f"got eigenvalues {eig.tolist()}"
            )
        if fields["motor_inertia"][i] < 0:
            raise ValueError(
                f"Arm.motor_inertia of {link} must be >= 0 kg m^2, got {fields['motor_inertia'][i]}"
            )
        if fields["viscous"][i] < 0:
            raise ValueError(f"Arm.viscous of {link} must be >= 0, got {fields['viscous'][i]}")
        if fields["qlim"][i, 0] >= fields["qlim"][i, 1]:
            raise ValueError(f"Arm.qlim of {link} must have min < max, got {fields['qlim'][i]}")
        for name in ("velocity_limit", "effort_limit"):
            if fields[name][i] <= 0:
                raise ValueError(f"Arm.{name} of {link} must be > 0 (inf: none), got "
                                 f"{fields[name][i]}")
    if fields["coulomb_velocity"] <= 0:
        raise ValueError(
            f"Arm.coulomb_velocity must be > 0 rad/s, got {fields['coulomb_velocity']}"
        )
    return Arm(**{k: jnp.asarray(v) for k, v in fields.items()})


# --------------------------------------------------------------------------- input checks


def _as_vector(name: str, fn: str, x, n: int) -> jax.Array:
    """Check at trace time that ``x`` is a real (n,) vector; integers are promoted to float."""
    x = jnp.asarray(x)
    if x.shape != (n,):
        raise ValueError(
            f"{fn}: argument '{name}' must have shape ({n},) (vmap for batches), got {x.shape}"
        )
    if jnp.issubdtype(x.dtype, jnp.complexfloating) or x.dtype == jnp.bool_:
        raise TypeError(f"{fn}: argument '{name}' must be a real floating array, got {x.dtype}")
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(jnp.result_type(float))
    return x


def _check_arm(arm, fn: str) -> None:
    if not isinstance(arm, Arm):
        raise TypeError(f"{fn}: argument 'arm' must be a jaxbiman.Arm, got {type(arm).__name__}")
    if arm.mass.ndim != 1:
        raise ValueError(
            f"{fn}: argument 'arm' holds a batch of arms (mass has shape {arm.mass.shape}); "
            "use jax.vmap over it"
        )


def _masked_sum(mask, x):
    """sum_k mask[i, k] x[k] for mask (n, n) and x (n, 3) -> (n, 3)."""
    return jnp.sum(mask[:, :, None] * x[None, :, :], axis=1)


def _lower(n, dtype, strict=False):
    """(n, n) mask of k <= i (or k < i): the joints that move frame/link i."""
    i, k = jnp.arange(n)[:, None], jnp.arange(n)[None, :]
    return ((k < i) if strict else (k <= i)).astype(dtype)


def _homogeneous(R, p):
    """(..., 4, 4) pose from rotation (..., 3, 3) and translation (..., 3)."""
    top = jnp.concatenate([R, p[..., :, None]], axis=-1)
    bottom = jnp.broadcast_to(jnp.asarray([0, 0, 0, 1], R.dtype), top.shape[:-2] + (1, 4))
    return jnp.concatenate([top, bottom], axis=-2)


# --------------------------------------------------------------------------- kinematics


def _chain(arm: Arm, q):
    """Rotations (n+1, 3, 3) and origins (n+1, 3) of frames 0..n in the base frame.

    T_0 = P_0, T_i = T_{i-1} Rz(q_i + offset_i) P_i.
    """
    dt = q.dtype
    F, t = arm.placement_rotation.astype(dt), arm.placement_translation.astype(dt)
    R, p = F[0], t[0]
    rotations, origins = [R], [p]
    for i in range(arm.n):  # static loop over links, unrolled at trace time
        theta = q[i] + arm.offset[i].astype(dt)
        ct, st = jnp.cos(theta), jnp.sin(theta)
        Fi, ti = F[i + 1], t[i + 1]
        A = jnp.stack([ct * Fi[0] - st * Fi[1], st * Fi[0] + ct * Fi[1], Fi[2]])  # Rz(theta) F_i
        b = jnp.stack([ct * ti[0] - st * ti[1], st * ti[0] + ct * ti[1], ti[2]])  # Rz(theta) t_i
        # Matrix products, so that each frame is computed once: written as sums of R's
        # columns, XLA:CPU fuses the whole chain into each consumer and recomputes every
        # earlier frame per element of a later one, a cost exponential in the link count
        # (and worse under forward mode; docs/PERFORMANCE.md).
        p = p + R @ b
        R = R @ A
        rotations.append(R)
        origins.append(p)
    return jnp.stack(rotations), jnp.stack(origins)


def _frames(arm: Arm, q):
    return _homogeneous(*_chain(arm, q))


def link_frames(arm: Arm, q) -> jax.Array:
    """Poses of frames 0..n in the base frame, shape (n+1, 4, 4); frame 0 is joint 1's frame
    (the base for a standard-DH arm) and frame n the end-effector."""
    _check_arm(arm, "link_frames")
    q = _as_vector("q", "link_frames", q, arm.n)
    return _frames(arm, q)


def _point_jacobian(z, o, p, upto: int):
    n = z.shape[0]
    mask = (jnp.arange(n) < upto).astype(z.dtype)[:, None]
    jv = jnp.cross(z, p[None, :] - o) * mask
    return jnp.concatenate([jv.T, (z * mask).T], axis=0)


def point_jacobian(frames, p, upto: int) -> jax.Array:
    """Geometric Jacobian (6, n) of a point ``p`` (3,) rigidly attached to link ``upto``.

    ``frames`` is the (n+1, 4, 4) output of :func:`link_frames`; columns of joints beyond
    ``upto`` are zero.
    """
    return _point_jacobian(frames[:-1, :3, 2], frames[:-1, :3, 3], p, upto)


class _Links(NamedTuple):
    """Per-link geometry at one configuration, base frame (n links, n joints)."""

    z: jax.Array  # (n, 3) joint axes z_j (axis of joint j)
    o: jax.Array  # (n, 3) joint origins o_j
    com: jax.Array  # (n, 3) link centres of mass
    jv: jax.Array  # (n_links, n_joints, 3) linear Jacobian rows of each centre of mass
    jw: jax.Array  # (n_links, n_joints, 3) angular Jacobian rows of each link
    inertia: jax.Array  # (n, 3, 3) R I R^T about the centre of mass
    mass: jax.Array  # (n,) link masses


def _links(arm: Arm, rotations, origins) -> _Links:
    dt = rotations.dtype
    R = rotations[1:]
    pc = _mv(R, arm.com.astype(dt)) + origins[1:]  # (n, 3)
    z, o = rotations[:-1, :, 2], origins[:-1]
    mask = _lower(arm.n, dt)[..., None]  # [l, j]: joint j moves link l
    jv = jnp.cross(z[None, :, :], pc[:, None, :] - o[None, :, :]) * mask
    jw = z[None, :, :] * mask
    RI = jnp.sum(R[:, :, :, None] * arm.inertia.astype(dt)[:, None, :, :], axis=-2)
    inertia = jnp.sum(RI[:, :, None, :] * R[:, None, :, :], axis=-1)  # R I R^T
    return _Links(z, o, pc, jv, jw, inertia, arm.mass.astype(dt))


def _mass_and_gravity(arm: Arm, links: _Links):
    dt = links.jv.dtype
    m, jv, jw = links.mass, links.jv, links.jw
    M = jnp.sum(m[:, None, None] * _dot(jv[:, :, None, :], jv[:, None, :, :]), axis=0)
    Iw = _mv(links.inertia[:, None, :, :], jw)  # (l, j, 3): I_l Jw_lj
    M = M + jnp.sum(_dot(Iw[:, :, None, :], jw[:, None, :, :]), axis=0)
    M = M + jnp.diag(arm.armature.astype(dt))
    G = -jnp.sum(m[:, None] * _dot(jv, arm.gravity.astype(dt)), axis=0)
    return M, G


def _axis_rates(z, o, w):
    """Rates of the joint axes and origins at joint speeds w: (z_j w_j, dz_j/dt, do_j/dt)."""
    strict = _lower(z.shape[0], w.dtype, strict=True)  # [j, k]: joint k moves frame j
    zw = z * w[:, None]
    zdot = jnp.cross(_masked_sum(strict, zw), z)  # the frame carrying z_j turns with k < j
    odot = jnp.sum(strict[:, :, None] * jnp.cross(zw[None, :, :], o[:, None, :] - o[None]), 1)
    return zw, zdot, odot


def _velocity_product(links: _Links, w):
    """h(w) = C(q, w) w (n,): the velocity-product torque at joint rates w, analytically.

    Newton-Euler projected on the link Jacobians: h = sum_l Jv_l^T m_l Jvdot_l w
    + Jw_l^T (I_l Jwdot_l w + omega_l x I_l omega_l), with the Jacobian rates written in closed
    form from the joint axes (no autodiff, no recursion).
    """
    z, o, pc = links.z, links.o, links.com
    incl = _lower(z.shape[0], w.dtype)  # [l, j]: joint j moves link l
    zw, zdot, odot = _axis_rates(z, o, w)
    omega = _masked_sum(incl, zw)  # angular velocity of each link
    r = pc[:, None, :] - o[None, :, :]  # (l, j, 3)
    pdot = jnp.sum(incl[:, :, None] * jnp.cross(zw[None, :, :], r), axis=1)
    jvdot = jnp.cross(zdot[None], r) + jnp.cross(z[None], pdot[:, None, :] - odot[None])
    acc = jnp.sum((incl * w[None, :])[:, :, None] * jvdot, axis=1)  # Jvdot_l w
    alpha = _masked_sum(incl, zdot * w[:, None])  # Jwdot_l w
    force = links.mass[:, None] * acc
    moment = _mv(links.inertia, alpha) + jnp.cross(omega, _mv(links.inertia, omega))
    return jnp.sum(_dot(links.jv, force[:, None, :]) + _dot(links.jw, moment[:, None, :]), 0)


def _jacobian_rate_times(z, o, p, w):
    zw, zdot, odot = _axis_rates(z, o, w)
    pdot = jnp.sum(jnp.cross(zw, p[None, :] - o), axis=0)
    jvdot = jnp.cross(zdot, p[None, :] - o) + jnp.cross(z, pdot[None, :] - odot)
    return jnp.concatenate([_mtv(jvdot, w), _mtv(zdot, w)])


def jacobian_rate_times(frames, w) -> jax.Array:
    """Jdot(q, w) w (6,) of the end-effector Jacobian: the bias acceleration [m/s^2; rad/s^2]
    at joint speeds w, from the (n+1, 4, 4) frames of :func:`link_frames`."""
    return _jacobian_rate_times(frames[:-1, :3, 2], frames[:-1, :3, 3], frames[-1, :3, 3], w)


def _coriolis_times(links: _Links, qd, v):
    """C(q, qd) v for the Christoffel C, by polarisation of h: (h(qd+v) - h(qd) - h(v)) / 2.

    Exact because the Christoffel symbols are symmetric in their last two indices.
    """
    h = jax.vmap(lambda w: _velocity_product(links, w))(jnp.stack([qd + v, qd, v]))
    return 0.5 * (h[0] - h[1] - h[2])


def _ee_jacobian(rotations, origins):
    return _point_jacobian(rotations[:-1, :, 2], origins[:-1], origins[-1], rotations.shape[0] - 1)


# --------------------------------------------------------------------------- public API


def fkine(arm: Arm, q) -> jax.Array:
    """Pose (4, 4) of the end-effector (last DH) frame in the base frame; q in rad, shape (n,)."""
    _check_arm(arm, "fkine")
    q = _as_vector("q", "fkine", q, arm.n)
    R, p = _chain(arm, q)
    return _homogeneous(R[-1], p[-1])


def jacobian(arm: Arm, q) -> jax.Array:
    """Geometric Jacobian (6, n) in the base frame, rows [v (m/s); omega (rad/s)] per rad/s."""
    _check_arm(arm, "jacobian")
    q = _as_vector("q", "jacobian", q, arm.n)
    return _ee_jacobian(*_chain(arm, q))


def mass_matrix(arm: Arm, q) -> jax.Array:
    """Joint-space inertia matrix M(q), (n, n), kg m^2, including armature Jm G^2."""
    _check_arm(arm, "mass_matrix")
    q = _as_vector("q", "mass_matrix", q, arm.n)
    return _mass_and_gravity(arm, _links(arm, *_chain(arm, q)))[0]


def gravity_torque(arm: Arm, q) -> jax.Array:
    """Joint torque (n,), N m, that holds the arm still against ``arm.gravity``."""
    _check_arm(arm, "gravity_torque")
    q = _as_vector("q", "gravity_torque", q, arm.n)
    return _mass_and_gravity(arm, _links(arm, *_chain(arm, q)))[1]


def _christoffel(dM, qd):
    """C(q, qd) (n, n) from dM[i, j, k] = dM_ij/dq_k (Christoffel symbols of the first kind)."""
    return 0.5 * (
        jnp.einsum("ijk,k->ij", dM, qd)
        + jnp.einsum("ikj,k->ij", dM, qd)
        - jnp.einsum("jki,k->ij", dM, qd)
    )


def _mass_jacobian(arm: Arm, q):
    """dM (n, n, n) with dM[i, j, k] = dM_ij/dq_k, by forward-mode autodiff."""
    return jax.jacfwd(lambda q: _mass_and_gravity(arm, _links(arm, *_chain(arm, q)))[0])(q)


def coriolis_matrix(arm: Arm, q, qd) -> jax.Array:
    """Coriolis/centrifugal matrix C(q, qd) (n, n) in Christoffel form: Mdot - 2C is skew.

    Built from the Christoffel symbols of dM/dq (forward-mode autodiff), independently of the
    analytic velocity product used by the dynamics and the simulator's hot path.
    """
    _check_arm(arm, "coriolis_matrix")
    q = _as_vector("q", "coriolis_matrix", q, arm.n)
    qd = _as_vector("qd", "coriolis_matrix", qd, arm.n)
    return _christoffel(_mass_jacobian(arm, q), qd)


def friction_torque(arm: Arm, qd) -> jax.Array:
    """Joint friction torque (n,), N m, opposing motion: G^2 B qd + |G| Tc(qd), smooth sign."""
    _check_arm(arm, "friction_torque")
    qd = _as_vector("qd", "friction_torque", qd, arm.n)
    return _friction(arm, qd)


def _friction(arm: Arm, qd):
    dt = qd.dtype
    G = arm.gear_ratio.astype(dt)
    s = jnp.tanh(qd / arm.coulomb_velocity.astype(dt))
    tc_pos, tc_neg = arm.coulomb[:, 0].astype(dt), arm.coulomb[:, 1].astype(dt)
    coulomb = s * (0.5 * (tc_pos - tc_neg) + 0.5 * (tc_pos + tc_neg) * s)
    return G**2 * arm.viscous.astype(dt) * qd + jnp.abs(G) * coulomb


def inverse_dynamics(arm: Arm, q, qd, qdd) -> jax.Array:
    """Joint torque (n,), N m: M(q) qdd + C(q, qd) qd + G(q) + friction(qd)."""
    _check_arm(arm, "inverse_dynamics")
    q = _as_vector("q", "inverse_dynamics", q, arm.n)
    qd = _as_vector("qd", "inverse_dynamics", qd, arm.n)
    qdd = _as_vector("qdd", "inverse_dynamics", qdd, arm.n)
    links = _links(arm, *_chain(arm, q))
    M, G = _mass_and_gravity(arm, links)
    return M @ qdd + _velocity_product(links, qd) + G + _friction(arm, qd)


def forward_dynamics(arm: Arm, q, qd, tau) -> jax.Array:
    """Joint acceleration (n,), rad/s^2, from torque tau (n,), N m (Cholesky solve with M)."""
    _check_arm(arm, "forward_dynamics")
    q = _as_vector("q", "forward_dynamics", q, arm.n)
    qd = _as_vector("qd", "forward_dynamics", qd, arm.n)
    tau = _as_vector("tau", "forward_dynamics", tau, arm.n)
    links = _links(arm, *_chain(arm, q))
    M, G = _mass_and_gravity(arm, links)
    bias = _velocity_product(links, qd) + G + _friction(arm, qd)
    return _spd_solve(M, tau - bias)


class ArmTerms(NamedTuple):
    """Everything one control/physics step needs at a configuration q, from one kinematic pass.

    Attributes:
        rotations: (n+1, 3, 3) orientations of frames 0..n in the base frame.
        origins: (n+1, 3) origins of frames 0..n, m (origins[-1] is the end-effector position).
        jacobian: (6, n) end-effector geometric Jacobian, base frame.
        mass: (n, n) mass matrix M(q), kg m^2.
        gravity: (n,) gravity-holding torque G(q), N m.
        links: per-link geometry (axes, centres of mass, link Jacobians, inertias).
    """

    rotations: jax.Array
    origins: jax.Array
    jacobian: jax.Array
    mass: jax.Array
    gravity: jax.Array
    links: _Links

    @property
    def frames(self) -> jax.Array:
        """(n+1, 4, 4) homogeneous poses of frames 0..n."""
        return _homogeneous(self.rotations, self.origins)

    @property
    def pose(self) -> jax.Array:
        """(4, 4) end-effector pose in the base frame."""
        return _homogeneous(self.rotations[..., -1, :, :], self.origins[..., -1, :])

    def velocity_product(self, qd) -> jax.Array:
        """C(q, qd) qd (n,), N m."""
        return _velocity_product(self.links, qd)

    def coriolis_times(self, qd, v) -> jax.Array:
        """C(q, qd) v (n,) for the Christoffel C, without forming C."""
        return _coriolis_times(self.links, qd, v)

    def coriolis(self, qd) -> jax.Array:
        """C(q, qd) (n, n), Christoffel form, column by column from :meth:`coriolis_times`."""
        n = qd.shape[0]
        eye = jnp.eye(n, dtype=qd.dtype)
        return jax.vmap(lambda e: self.coriolis_times(qd, e), out_axes=1)(eye)

    def point_jacobian(self, link: int) -> jax.Array:
        """(6, n) geometric Jacobian of the origin of frame ``link`` (e.g. 2: the elbow)."""
        return _point_jacobian(self.links.z, self.links.o, self.origins[link], link)


def arm_terms(arm: Arm, q) -> ArmTerms:
    """Pose, Jacobian, M and G at q (n,) from one fused forward-kinematics pass.

    The hot path of the simulator: ``terms.velocity_product(qd)`` and
    ``terms.coriolis_times(qd, v)`` give C(q, qd) qd and C(q, qd) v without recomputing
    kinematics or differentiating M.
    """
    _check_arm(arm, "arm_terms")
    q = _as_vector("q", "arm_terms", q, arm.n)
    R, p = _chain(arm, q)
    links = _links(arm, R, p)
    M, G = _mass_and_gravity(arm, links)
    return ArmTerms(rotations=R, origins=p, jacobian=_ee_jacobian(R, p), mass=M, gravity=G,
                    links=links)


def inverse_kinematics(arm: Arm, pose, q_nominal, iterations: int = 60, damping: float = 1e-6):
    """Joint angles (n,) that put the end effector at ``pose`` (4, 4), near ``q_nominal`` (n,).

    The rule: damped Newton steps from ``q_nominal``,
    ``q += J# e + (I - J# J)(q_nominal - q)`` with ``J# = J^T (J J^T + damping^2 I)^-1`` and
    ``e`` the pose error [position (m); rotation vector (rad)], so the solution is the branch
    reached from the nominal posture and, for n > 6, the self-motion stays at the nominal posture
    where the task allows (the null-space step of the least-distance solution). A fixed number of
    iterations (jit- and vmap-able); check the residual ``fkine(q) - pose`` for unreachable poses.
    """
    _check_arm(arm, "inverse_kinematics")
    q_nominal = _as_vector("q_nominal", "inverse_kinematics", q_nominal, arm.n)
    pose = jnp.asarray(pose, q_nominal.dtype)
    eye6, eye_n = jnp.eye(6, dtype=q_nominal.dtype), jnp.eye(arm.n, dtype=q_nominal.dtype)

    def step(_, q):
        R, p = _chain(arm, q)
        J = _ee_jacobian(R, p)
        e = jnp.concatenate([pose[:3, 3] - p[-1], -rotation_error(R[-1], pose[:3, :3])])
        pinv = J.T @ jnp.linalg.solve(J @ J.T + damping**2 * eye6, eye6)
        return q + pinv @ e + (eye_n - pinv @ J) @ (q_nominal - q)

    return jax.lax.fori_loop(0, iterations, step, q_nominal)
