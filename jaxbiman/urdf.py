"""Serial chains from URDF files: the path between a root link and a tip link as an Arm.

Parsed with the standard library's XML parser: a URDF is a small, flat XML format and the
subset a serial arm needs (links with ``<inertial>``, joints with ``<origin>``, ``<axis>`` and
``<limit>``) does not justify a dependency (urdfpy and yourdfpy pull in trimesh and networkx to
load meshes this module never reads).

Rules (each a ``ValueError`` naming the joint or link when broken):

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


def _floats(text, n, what):
    try:
        vals = [float(x) for x in (text or "").split()]
    except ValueError:
        raise ValueError(f"URDF {what}: expected {n} numbers, got {text!r}") from None
    if len(vals) != n:
        raise ValueError(f"URDF {what}: expected {n} numbers, got {text!r}")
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


def _parse(source) -> tuple[dict, dict]:
    if isinstance(source, os.PathLike) or (isinstance(source, str)
                                           and not source.lstrip().startswith("<")):
        root = ET.parse(source).getroot()
    else:
        root = ET.fromstring(source)
    if root.tag != "robot":
        raise ValueError(f"URDF: the root element must be <robot>, got <{root.tag}>")
    links = {}
    for link in root.findall("link"):
        name = link.get("name")
        inertial = link.find("inertial")
        if inertial is None:
            links[name] = None
            continue
        mass_el, el = inertial.find("mass"), inertial.find("inertia")
        if mass_el is None or el is None:
            raise ValueError(f"URDF link {name!r}: <inertial> needs <mass> and <inertia>")
        mass = _floats(mass_el.get("value"), 1, f"link {name!r} mass")[0]
        T = _pose(inertial.find("origin"), f"link {name!r} inertial")
        I = {k: _floats(el.get(k, "0"), 1, f"link {name!r} inertia {k}")[0]
             for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
        inertia = np.array([[I["ixx"], I["ixy"], I["ixz"]], [I["ixy"], I["iyy"], I["iyz"]],
                            [I["ixz"], I["iyz"], I["izz"]]])
        R = T[:3, :3]
        links[name] = _Inertial(mass, T[:3, 3], R @ inertia @ R.T)  # into the link's axes
    joints = {}
    for joint in root.findall("joint"):
        name = joint.get("name")
        kind = joint.get("type")
        axis_el = joint.find("axis")
        axis = _floats(axis_el.get("xyz"), 3, f"joint {name!r} axis") if axis_el is not None \
            else np.array([1.0, 0.0, 0.0])
        if kind in ("revolute", "continuous", "prismatic"):
            norm = np.linalg.norm(axis)
            if norm == 0:
                raise ValueError(f"URDF joint {name!r}: axis must be non-zero, got {axis}")
            axis = axis / norm
        lim = joint.find("limit")
        inf = np.inf
        given = {} if lim is None else {
            k: _floats(lim.get(k), 1, f"joint {name!r} limit {k}")[0]
            for k in ("lower", "upper", "velocity", "effort") if lim.get(k) is not None}
        lower, upper = ((-inf, inf) if kind == "continuous"
                        else (given.get("lower", -inf), given.get("upper", inf)))
        limit = (lower, upper, given.get("velocity") or inf, given.get("effort") or inf)
        if joint.find("parent") is None or joint.find("child") is None:
            raise ValueError(f"URDF joint {name!r}: needs <parent> and <child>")
        joints[name] = _Joint(name, kind, joint.find("parent").get("link"),
                              joint.find("child").get("link"),
                              _pose(joint.find("origin"), f"joint {name!r}"), axis, limit,
                              joint.find("mimic") is not None)
    for j in joints.values():
        for end in (j.parent, j.child):
            if end not in links:
                raise ValueError(f"URDF joint {j.name!r} names an unknown link {end!r}")
    return links, joints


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
        :class:`UrdfChain` with the :class:`~jaxbiman.robot.Arm` and the joint and link names.

    Raises:
        ValueError: naming the joint or link that breaks a rule of this module's docstring.
    """
    links, joints = _parse(source)
    by_child = {}
    for j in joints.values():
        if j.child in by_child:
            raise ValueError(f"URDF link {j.child!r} has two parent joints "
                             f"({by_child[j.child].name!r}, {j.name!r}): not a tree")
        by_child[j.child] = j
    children = {name: [j for j in joints.values() if j.parent == name] for name in links}
    if root is None:
        roots = [name for name in links if name not in by_child]
        if len(roots) != 1:
            raise ValueError(f"URDF: give root=, the links without a parent are {roots}")
        root = roots[0]
    if tip is None:
        leaves = [name for name in links if not children[name]]
        if len(leaves) != 1:
            raise ValueError(f"URDF: give tip=, the links without children are {leaves}")
        tip = leaves[0]
    for name, what in ((root, "root"), (tip, "tip")):
        if name not in links:
            raise ValueError(f"URDF: {what} link {name!r} is not in the file; links: "
                             f"{sorted(links)}")
    path, link = [], tip
    while link != root:
        if link not in by_child:
            raise ValueError(f"URDF: tip link {tip!r} does not descend from root link {root!r}")
        path.append(by_child[link])
        link = by_child[link].parent
    path.reverse()
    for j in path:
        if j.type not in ("revolute", "continuous", "fixed"):
            raise ValueError(f"URDF joint {j.name!r} on the chain from {root!r} to {tip!r} is "
                             f"{j.type}: only revolute, continuous and fixed joints are "
                             f"supported")
        if j.mimic:
            raise ValueError(f"URDF joint {j.name!r} on the chain mimics another joint: not "
                             f"supported")
    moving = [j for j in path if j.type != "fixed"]
    if not moving:
        raise ValueError(f"URDF: the chain from {root!r} to {tip!r} has no moving joint")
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
    """The :class:`~jaxbiman.robot.Arm` of :func:`urdf_chain` (same arguments)."""
    return urdf_chain(source, root, tip, gravity=gravity).arm
