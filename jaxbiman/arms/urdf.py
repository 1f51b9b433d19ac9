"""Serial chains from URDF files: the path between a root link and a tip link as an Arm.

Parsed with the standard library's XML parser: a URDF is a small, flat XML format and the
subset a serial arm needs (links with ``<inertial>``, joints with ``<origin>``, ``<axis>`` and
``<limit>``) does not justify a dependency (urdfpy and yourdfpy pull in trimesh and networkx to
load meshes this module never reads).

Rules (each a ``ValueError`` naming the file, and the joint or link, when broken):

* the file is well-formed XML (the parser's line and column are given);
* every number is finite (origins, axes, inertias, limits; leave a limit out for none), a
  link's mass is in [0, inf) kg and its inertia symmetric positive semi-definite; principal
  moments that break the triangle inequality A + B >= C, which no rigid body has, are
  warned of (a ``UserWarning`` naming the link);
* joints on the path from ``root`` to ``tip`` must be ``revolute``, ``continuous`` or ``fixed``
  and must not ``mimic`` another joint; prismatic, floating and planar joints on the path are
  refused;
* fixed joints are folded: the links they join become one rigid body;
* every link hanging off the path (a gripper's fingers, a sensor) is locked at zero joint
  position, whatever its joint type, and its mass joins the body it hangs from;
* the root body is fixed to the base: its own inertia does not enter the dynamics;
* joint limits (position, velocity, effort) are kept on the arm; ``continuous`` joints have
  infinite position limits. URDF ``<dynamics>`` damping and friction are not read (the arm's
  friction is off, as in the paper).

The arm's base frame is the root link's frame, and its end-effector frame the tip link's frame.
"""

from __future__ import annotations

import os
import warnings
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import NamedTuple

import numpy as np

from .robot import Arm, make_chain

__all__ = ["load_urdf", "urdf_chain", "UrdfChain", "DATA"]

#: folder of the URDF files shipped with jaxbiman (``panda.urdf``, ``ur5.urdf``).
DATA = Path(__file__).parent / "data"


class _Joint(NamedTuple):
    name: str
    type: str
    parent: str
    child: str
    origin: np.ndarray  # (4, 4) child joint frame in the parent link frame
    axis: np.ndarray  # (3,) unit, joint frame
    limit: tuple  # (lower, upper, velocity, effort)
    mimic: bool


class _Inertial(NamedTuple):
    mass: float
    com: np.ndarray  # (3,) in the link frame
    inertia: np.ndarray  # (3, 3) about the centre of mass, link frame axes


class UrdfChain(NamedTuple):
    """The chain read from a URDF: the arm and the names along it."""

    arm: Arm
    joints: tuple  # names of the n moving joints, base to tip
    links: tuple  # names of the link each moving joint turns (its child), base to tip


def _floats(text, n, what, finite=True):
    """n numbers of an attribute; ``what`` names it (file, element, attribute)."""
    try:
        vals = [float(x) for x in (text or "").split()]
    except ValueError:
        raise ValueError(f"{what}: expected {n} numbers, got {text!r}") from None
    if len(vals) != n:
        raise ValueError(f"{what}: expected {n} numbers, got {text!r}")
    if finite and not np.all(np.isfinite(vals)):
        raise ValueError(f"{what}: must be finite numbers, got {text!r}")
    return np.array(vals)


def _rpy(r, p, y):
    """URDF's fixed-axis roll-pitch-yaw: Rz(y) Ry(p) Rx(r)."""
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def _pose(element, what):
    T = np.eye(4)
    if element is not None:
        T[:3, :3] = _rpy(*_floats(element.get("rpy", "0 0 0"), 3, f"{what} origin rpy"))
        T[:3, 3] = _floats(element.get("xyz", "0 0 0"), 3, f"{what} origin xyz")
    return T


def _z_to(axis):
    """A rotation taking e_z to the unit vector ``axis`` (exact for the principal axes)."""
    c = axis[2]
    if c > 1 - 1e-12:
        return np.eye(3)
    if c < -1 + 1e-12:
        return np.diag([1.0, -1.0, -1.0])  # Rx(pi)
    v = np.cross([0.0, 0.0, 1.0], axis)
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + K + K @ K * ((1 - c) / (v @ v))


def _check_inertial(src, name, mass, inertia):
    """Refuse a mass outside [0, inf) or an inertia that is not symmetric positive
    semi-definite; warn of principal moments that break A + B >= C (every rigid body has
    them: each moment is the integral of a sum of two squared distances, and
    A + B - C = 2 integral of dm times the squared distance along C's axis)."""
    if not (np.isfinite(mass) and mass >= 0):
        raise ValueError(f"{src}, link {name!r}: mass = {mass:g} kg is out of range [0, inf)")
    eig = np.linalg.eigvalsh(inertia)
    if not np.allclose(inertia, inertia.T, atol=1e-12) or eig.min() < -1e-12:
        raise ValueError(f"{src}, link {name!r}: inertia must be symmetric positive "
                         f"semi-definite (eigenvalues >= 0 kg m^2), got eigenvalues "
                         f"{eig.tolist()}")
    gap = eig[2] - eig[0] - eig[1]  # eigvalsh sorts: the smallest two against the largest
    if gap > 1e-6 * eig.sum():  # beyond the rounding of a printed tensor
        warnings.warn(f"{src}, link {name!r}: principal moments {eig.tolist()} kg m^2 break "
                      f"the triangle inequality A + B >= C by {gap:.3g} kg m^2, which no "
                      f"rigid body can have; check its <inertia>", stacklevel=4)


def _parse(source) -> tuple[dict, dict, str]:
    """(links, joints, src): the file's elements and ``src``, how messages name the file."""
    is_file = isinstance(source, os.PathLike) or (isinstance(source, str)
                                                  and not source.lstrip().startswith("<"))
    src = f"URDF file {os.fspath(source)}" if is_file else "URDF text"
    try:
        root = ET.parse(source).getroot() if is_file else ET.fromstring(source)
    except ET.ParseError as e:
        raise ValueError(f"{src}: not well-formed XML ({e})") from None
    if root.tag != "robot":
        raise ValueError(f"{src}: the root element must be <robot>, got <{root.tag}>")
    links = {}
    for link in root.findall("link"):
        name = link.get("name")
        inertial = link.find("inertial")
        if inertial is None:
            links[name] = None
            continue
        mass_el, el = inertial.find("mass"), inertial.find("inertia")
        if mass_el is None or el is None:
            raise ValueError(f"{src}, link {name!r}: <inertial> needs <mass> and <inertia>")
        mass = _floats(mass_el.get("value"), 1, f"{src}, link {name!r} mass", finite=False)[0]
        T = _pose(inertial.find("origin"), f"{src}, link {name!r} inertial")
        I = {k: _floats(el.get(k, "0"), 1, f"{src}, link {name!r} inertia {k}")[0]
             for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
        inertia = np.array([[I["ixx"], I["ixy"], I["ixz"]], [I["ixy"], I["iyy"], I["iyz"]],
                            [I["ixz"], I["iyz"], I["izz"]]])
        _check_inertial(src, name, mass, inertia)
        R = T[:3, :3]
        links[name] = _Inertial(mass, T[:3, 3], R @ inertia @ R.T)  # into the link's axes
    joints = {}
    for joint in root.findall("joint"):
        name = joint.get("name")
        kind = joint.get("type")
        axis_el = joint.find("axis")
        axis = (np.array([1.0, 0.0, 0.0]) if axis_el is None
                else _floats(axis_el.get("xyz"), 3, f"{src}, joint {name!r} axis"))
        if kind in ("revolute", "continuous", "prismatic"):
            norm = np.linalg.norm(axis)
            if norm == 0:
                raise ValueError(f"{src}, joint {name!r}: axis must be non-zero, got {axis}")
            axis = axis / norm
        lim = joint.find("limit")
        inf = np.inf
        given = {} if lim is None else {
            k: _floats(lim.get(k), 1, f"{src}, joint {name!r} limit {k}")[0]
            for k in ("lower", "upper", "velocity", "effort") if lim.get(k) is not None}
        lower, upper = ((-inf, inf) if kind == "continuous"
                        else (given.get("lower", -inf), given.get("upper", inf)))
        limit = (lower, upper, given.get("velocity") or inf, given.get("effort") or inf)
        if joint.find("parent") is None or joint.find("child") is None:
            raise ValueError(f"{src}, joint {name!r}: needs <parent> and <child>")
        joints[name] = _Joint(name, kind, joint.find("parent").get("link"),
                              joint.find("child").get("link"),
                              _pose(joint.find("origin"), f"{src}, joint {name!r}"), axis,
                              limit, joint.find("mimic") is not None)
    for j in joints.values():
        for end in (j.parent, j.child):
            if end not in links:
                raise ValueError(f"{src}, joint {j.name!r} names an unknown link {end!r}")
    return links, joints, src


def _combine(parts):
    """One rigid body's (mass, com, inertia about com) from parts in a common frame."""
    m = sum(p[0] for p in parts)
    if m == 0:
        return 0.0, np.zeros(3), np.zeros((3, 3))
    c = sum(p[0] * p[1] for p in parts) / m
    inertia = np.zeros((3, 3))
    for mi, ci, Ii in parts:
        r = ci - c
        inertia += Ii + mi * ((r @ r) * np.eye(3) - np.outer(r, r))  # parallel axis
    return m, c, inertia


def urdf_chain(source, root: str | None = None, tip: str | None = None, *,
               gravity=(0.0, 0.0, -9.81)) -> UrdfChain:
    """Read the serial chain from link ``root`` to link ``tip`` of a URDF.

    Args:
        source: a file path, or the URDF text itself.
        root: the base link (default: the link that is no joint's child).
        tip: the end-effector link (default: the only link without children).
        gravity: (3,) gravitational acceleration in the root link's frame, m/s^2.

    Returns:
        :class:`UrdfChain` with the :class:`~jaxbiman.arms.robot.Arm` and the joint and link names.

    Raises:
        ValueError: naming the file and the joint or link that breaks a rule of this
            module's docstring.
    """
    links, joints, src = _parse(source)
    by_child = {}
    for j in joints.values():
        if j.child in by_child:
            raise ValueError(f"{src}, link {j.child!r} has two parent joints "
                             f"({by_child[j.child].name!r}, {j.name!r}): not a tree")
        by_child[j.child] = j
    children = {name: [j for j in joints.values() if j.parent == name] for name in links}
    if root is None:
        roots = [name for name in links if name not in by_child]
        if len(roots) != 1:
            raise ValueError(f"{src}: give root=, the links without a parent are {roots}")
        root = roots[0]
    if tip is None:
        leaves = [name for name in links if not children[name]]
        if len(leaves) != 1:
            raise ValueError(f"{src}: give tip=, the links without children are {leaves}")
        tip = leaves[0]
    for name, what in ((root, "root"), (tip, "tip")):
        if name not in links:
            raise ValueError(f"{src}: {what} link {name!r} is not in the file; links: "
                             f"{sorted(links)}")
    path, link = [], tip
    while link != root:
        if link not in by_child:
            raise ValueError(f"{src}: tip link {tip!r} does not descend from root link {root!r}")
        path.append(by_child[link])
        link = by_child[link].parent
    path.reverse()
    for j in path:
        if j.type not in ("revolute", "continuous", "fixed"):
            raise ValueError(f"{src}, joint {j.name!r} on the chain from {root!r} to {tip!r} is "
                             f"{j.type}: only revolute, continuous and fixed joints are "
                             f"supported")
        if j.mimic:
            raise ValueError(f"{src}, joint {j.name!r} on the chain mimics another joint: not "
                             f"supported")
    moving = [j for j in path if j.type != "fixed"]
    if not moving:
        raise ValueError(f"{src}: the chain from {root!r} to {tip!r} has no moving joint")
    moving_names = {j.name for j in moving}

    # Each body: the links rigid with a moving joint's child (or the root), in that link's frame.
    def body(start):
        """(parts, frames): inertials and the pose of every link of the body, start frame."""
        parts, frames, stack = [], {start: np.eye(4)}, [start]
        while stack:
            name = stack.pop()
            T = frames[name]
            if links[name] is not None and links[name].mass > 0:
                inl = links[name]
                R = T[:3, :3]
                parts.append((inl.mass, R @ inl.com + T[:3, 3], R @ inl.inertia @ R.T))
            for j in children[name]:
                if j.name in moving_names:
                    continue
                frames[j.child] = T @ j.origin  # locked at zero: only the origin
                stack.append(j.child)
        return parts, frames

    bodies = [body(root)] + [body(j.child) for j in moving]
    rot, trans, mass, com, inertia = [], [], [], [], []
    A_prev = np.eye(3)
    for k in range(len(moving) + 1):
        frames = bodies[k][1]
        if k < len(moving):
            j = moving[k]
            A = _z_to(j.axis)
            X = frames[j.parent] @ j.origin  # joint k+1's URDF frame in body k's frame
            X[:3, :3] = X[:3, :3] @ A  # its z axis along the joint axis
        else:
            X = frames[tip]
        # P_k: from body k's turned frame (URDF link frame times A_k) to X
        P_R, P_t = A_prev.T @ X[:3, :3], A_prev.T @ X[:3, 3]
        rot.append(P_R)
        trans.append(P_t)
        if k > 0:  # link k's numbers, from its URDF frame into chain frame k (= X)
            m, c, inr = _combine(bodies[k][0])
            XR, Xt = X[:3, :3], X[:3, 3]
            mass.append(m)
            com.append(XR.T @ (c - Xt))
            inertia.append(XR.T @ inr @ XR)
        if k < len(moving):
            A_prev = A
    limits = np.array([j.limit for j in moving])
    arm = make_chain(placement_rotation=rot, placement_translation=trans, mass=mass, com=com,
                     inertia=inertia, qlim=limits[:, :2], velocity_limit=limits[:, 2],
                     effort_limit=limits[:, 3], gravity=gravity)
    return UrdfChain(arm, tuple(j.name for j in moving), tuple(j.child for j in moving))


def load_urdf(source, root: str | None = None, tip: str | None = None, *,
              gravity=(0.0, 0.0, -9.81)) -> Arm:
    """The :class:`~jaxbiman.arms.robot.Arm` of :func:`urdf_chain` (same arguments)."""
    return urdf_chain(source, root, tip, gravity=gravity).arm
