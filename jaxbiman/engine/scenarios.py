"""Scenarios: everything a rollout needs, as one immutable pytree, and the paper's four set-ups.

``paper_scenario(name)`` returns one of :data:`PAPER_SCENARIOS`; override any field with
``scenario.replace(vibration__amplitude=5.0, ball__mass=2.0)`` (``__`` walks into nested
fields) or ``paper_scenario(name, **same_overrides)``. ``validate(scenario)`` checks every value
in plain Python before anything is traced, and works on batched leaves too.
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import numbers
import os
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from ..arms import registry as arms
from ..arms import robot
from ..arms.puma560 import QN, puma560
from ..arms.robot import Arm
from ..core import fields
from ..core.fields import declared, param, require, traced
from ..core.fields import part as _part
from ..core.trees import is_concrete
from ..models import adaptation, control
from ..models.control import Controller
from ..models.disturbance import Push, Vibration
from ..models.failure import Limits
from ..models.hardware import Actuators, Sensors
from ..models.payload import Ball
from ..models.trajectory import MinimumJerk, Redundancy

__all__ = [
    "Scenario",
    "PAPER_SCENARIOS",
    "paper_scenario",
    "for_arm",
    "validate",
    "scalar_fields",
    "get_path",
    "set_path",
]

#: the paper's studies: Sec. IV (internal vibration) and Sec. V (plus the external push).
PAPER_SCENARIOS = ("no_adaptation", "task_space", "task_space_external", "hybrid_external")

#: physics steps per period of the fastest disturbance that count as "resolved".
MIN_SAMPLES_PER_PERIOD = 10


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Scenario:
    """Two identical arms carrying one ball: parameters of one rollout (SI units).

    Attributes:
        arm: the arm model: the left arm's, and the right arm's too unless ``right_arm``.
        right_arm: the right arm's model (the same number of joints), or None (the default):
            twin arms, as in the paper.
        q0: (2, n) initial joint angles of the left and right arm, rad.
        left_base: (3,) world position of the left arm's base, m.
        hand_distance: () p*, the desired and initial distance between the hands, m; the right
            base sits at ``left_base + p* e_y + right_base_offset``, so twin arms at one pose
            hold the ball, eq. (13).
        right_base_offset: (3,) m, moves the right base from there (default 0).
        base_yaw: (2,) rotation of each arm's base about the world z axis, rad (default 0: both
            bases aligned with the world, as in the paper).
        ball: the object, eqs. (1)-(5).
        trajectory: the leading hand's minimum-jerk path, eq. (7).
        redundancy: how an arm with n > 6 joints resolves eqs. (11)-(12) (idle for n = 6).
        vibration: internal vibration, eqs. (24)-(25); any
            :class:`~jaxbiman.models.disturbance.ObjectDisturbance`.
        push: external push, eqs. (29)-(31); any
            :class:`~jaxbiman.models.disturbance.ArmDisturbance`.
        controller: gains of eqs. (14)-(35).
        limits: instability bounds.
        sensors: joint sensors (:class:`~jaxbiman.models.hardware.Sensors`: quantisation, noise,
            velocity filter); None: the controller reads the true state (the paper).
        actuators: loop delay and actuators (:class:`~jaxbiman.models.hardware.Actuators`: lag,
            rate and torque limits); None: torques applied at once, unlimited (the paper).
        control_dt: () control period, s (zero-order hold between control steps).
        n_steps: static number of control steps of the rollout.
        substeps: static physics steps per control period.
    """

    arm: Arm = dataclasses.field(default_factory=puma560)
    right_arm: Arm | None = dataclasses.field(default=None, metadata=dict(copy_of="arm"))
    q0: jax.Array = param(unit="rad", low=-4 * np.pi, high=4 * np.pi, low_open=True,
                          high_open=True, shape=(2, "n"), factory=lambda: jnp.array([QN, QN]))
    left_base: jax.Array = param(unit="m", low=-1e3, high=1e3, low_open=True, high_open=True,
                                 shape=(3,), factory=lambda: jnp.zeros(3))
    hand_distance: jax.Array = param(0.48, unit="m", low=0.0, low_open=True)
    right_base_offset: jax.Array = param(unit="m", low=-1e3, high=1e3, low_open=True,
                                         high_open=True, shape=(3,),
                                         factory=lambda: jnp.zeros(3))
    base_yaw: jax.Array = param(unit="rad", low=-4 * np.pi, high=4 * np.pi, shape=(2,),
                                factory=lambda: jnp.zeros(2))
    ball: Ball = _part(Ball)
    trajectory: MinimumJerk = _part(MinimumJerk)
    redundancy: Redundancy = _part(Redundancy)
    vibration: Vibration = _part(Vibration)
    push: Push = _part(Push)
    controller: Controller = _part(Controller)
    limits: Limits = _part(Limits)
    sensors: Sensors | None = dataclasses.field(default=None, metadata=dict(optional=Sensors))
    actuators: Actuators | None = dataclasses.field(default=None,
                                                    metadata=dict(optional=Actuators))
    control_dt: jax.Array = param(1e-3, unit="s", low=0.0, high=0.05, low_open=True)
    n_steps: int = dataclasses.field(default=4800, metadata=dict(static=True))
    substeps: int = dataclasses.field(default=1, metadata=dict(static=True))

    def replace(self, **changes) -> Scenario:
        """Copy with fields replaced; ``a__b=v`` sets nested field ``a.b`` (e.g.
        ``vibration__frequency=100.0``). Changing ``trajectory__duration`` or ``control_dt``
        resets ``n_steps`` to one period unless ``n_steps`` is given too. A concrete result is
        validated (a ``ValueError`` names the field and its range; leading batch axes are
        allowed, for ``jax.vmap``); under tracing the values are checked at ``evaluate``."""
        out = self
        for key, value in changes.items():
            path = key.replace("__", ".")
            _check_replacement(self, path, value)
            out = set_path(out, path, value)
        timing = any(k in ("control_dt", "trajectory__duration", "trajectory") for k in changes)
        if timing and "n_steps" not in changes and is_concrete(out):
            # the horizon is derived from these two: check them first (0 or nan would raise
            # ZeroDivisionError or "cannot convert float NaN to integer" below)
            require("Scenario.control_dt", out.control_dt, lambda v: (v > 0) & (v <= 0.05),
                     "(0, 0.05] s")
            require("Scenario.trajectory.duration", out.trajectory.duration, lambda v: v > 0,
                     "(0, inf) s")
            out = dataclasses.replace(out, n_steps=_steps_for(out))
        if is_concrete(out):  # refuse a bad value here, not at evaluate (traced values pass)
            validate(out, batched=True)
        return out

    def with_gains(self, gains) -> Scenario:
        """Copy with the gains ``{dotted path: value}`` set (numbers or nested lists of the
        field's shape), e.g. the ``"gains"`` of a ``jaxbiman tune`` ``tuned.json``: pass the
        dict, the whole document, or the file's path. Each value must keep the field's shape;
        the result is validated."""
        if isinstance(gains, (str, os.PathLike)):
            try:
                with open(gains) as f:
                    gains = json.load(f)
            except (json.JSONDecodeError, UnicodeDecodeError) as err:
                raise ValueError(f"Scenario.with_gains: {os.fspath(gains)} is not JSON ({err}); "
                                 f"pass a jaxbiman tune tuned.json or a {{path: value}} JSON "
                                 f"file") from None
        if isinstance(gains, dict) and isinstance(gains.get("gains"), dict):
            gains = gains["gains"]
        if not isinstance(gains, dict):
            raise ValueError(f"Scenario.with_gains wants {{path: value}}, got "
                             f"{type(gains).__name__}")
        out = self
        for path, value in gains.items():
            old = np.asarray(get_path(self, path))
            if np.shape(value) != old.shape:
                raise ValueError(f"Scenario.{path}: a gain of shape {np.shape(value)}, the "
                                 f"field has shape {old.shape}")
            out = out.replace(**{path.replace(".", "__"): np.asarray(value, old.dtype)})
        return validate(out)

    def to_dict(self) -> dict:
        """Every field as nested plain Python (lists for arrays, static fields included): JSON
        ready, and :meth:`from_dict` rebuilds the same scenario from it exactly."""
        return _to_plain(self)

    @classmethod
    def from_dict(cls, data: dict) -> Scenario:
        """The scenario of a :meth:`to_dict` document (e.g. read from a JSON file). Fields it
        leaves out keep the defaults of ``Scenario()``; an unknown field raises a
        ``ValueError`` naming it; the result is validated."""
        if not isinstance(data, dict):
            raise ValueError(f"Scenario.from_dict wants a dict, got {type(data).__name__}")
        return validate(_from_plain(cls(), data, "Scenario"))


def _to_plain(x):
    if dataclasses.is_dataclass(x):
        return {f.name: _to_plain(getattr(x, f.name)) for f in dataclasses.fields(x)}
    if isinstance(x, (str, bool, int)) or x is None:
        return x
    return np.asarray(x).tolist()


def _from_plain(template, data, where: str):
    """``template`` (a dataclass instance) with the fields of ``data`` replaced, recursively."""
    names = {f.name: f for f in dataclasses.fields(template)}
    unknown = sorted(set(data) - set(names))
    if unknown:
        close = difflib.get_close_matches(unknown[0], list(names), n=3, cutoff=0.6)
        hint = ("did you mean " + " or ".join(repr(c) for c in close) + "?" if close else
                f"fields: {sorted(names)}")
        raise ValueError(f"{where}.{unknown[0]} is not a field of {type(template).__name__}; "
                         f"{hint}")
    changes = {}
    for name, value in data.items():
        old, path = getattr(template, name), f"{where}.{name}"
        optional = names[name].metadata.get("optional")
        copy_of = names[name].metadata.get("copy_of")
        if (optional is not None or copy_of is not None) and value is None:
            changes[name] = None
            continue
        if optional is not None and old is None:
            old = optional()  # an absent part: its fields over the default's
        if copy_of is not None and old is None:  # right_arm: its fields over arm's
            old = changes.get(copy_of, getattr(template, copy_of))
        if dataclasses.is_dataclass(old):
            if not isinstance(value, dict):
                raise ValueError(f"{path} wants a dict of {type(old).__name__} fields, got "
                                 f"{type(value).__name__}")
            changes[name] = _from_plain(old, value, path)
        elif names[name].metadata.get("static"):
            changes[name] = value
        else:
            try:
                arr = np.asarray(value, dtype=np.asarray(old).dtype)
            except (TypeError, ValueError):
                raise ValueError(f"{path} must be a number or nested list of numbers, got "
                                 f"{value!r:.60}") from None
            changes[name] = jnp.asarray(arr)
    return dataclasses.replace(template, **changes)


def _steps_for(sc: Scenario) -> int:
    return int(round(float(np.max(np.asarray(sc.trajectory.duration))) /
                     float(np.min(np.asarray(sc.control_dt)))))


_STATIC = ("n_steps", "substeps")


#: the methods the step calls on a law (adaptation.Law) or a disturbance (disturbance.*).
_PROTOCOL_METHODS = ("init", "update", "force", "terms", "forces", "torque")


def _check_replacement(sc, path: str, value) -> None:
    """What ``Scenario.replace`` accepts for ``path``: a sub-model of the same type where a
    sub-model sits, a string or int for a static field, else a real number or array (an array
    on a scalar field may be a batch for ``jax.vmap``; :func:`validate` checks shapes)."""
    name = f"Scenario.{path}"
    head, _, last = path.rpartition(".")
    try:
        parent = get_path(sc, head) if head else sc
    except AttributeError:
        return  # set_path raises the AttributeError naming the full path
    if not dataclasses.is_dataclass(parent) or last not in {f.name for f in
                                                            dataclasses.fields(parent)}:
        return  # set_path raises the AttributeError naming the path
    old = getattr(parent, last)
    field = next(f for f in dataclasses.fields(parent) if f.name == last)
    if field.metadata.get("static"):
        return  # choices and sizes: validate() checks them
    if "optional" in field.metadata:  # an optional part: None or one of its class
        if value is not None and not isinstance(value, field.metadata["optional"]):
            raise ValueError(f"{name} must be None or a {field.metadata['optional'].__name__}, "
                             f"got {type(value).__name__} {value!r:.60}")
        return
    if "copy_of" in field.metadata:  # right_arm: None or an Arm
        if value is not None and not isinstance(value, Arm):
            raise ValueError(f"{name} must be None or a jaxbiman.Arm, got "
                             f"{type(value).__name__} {value!r:.60}")
        return
    if dataclasses.is_dataclass(old):
        # a law or a disturbance may be replaced by any model with the methods the step calls
        protocol = [m for m in _PROTOCOL_METHODS if callable(getattr(old, m, None))]
        if protocol and dataclasses.is_dataclass(value) and all(
                callable(getattr(value, m, None)) for m in protocol):
            return
        if not isinstance(value, type(old)):
            raise ValueError(f"{name} must be a {type(old).__name__}, got "
                             f"{type(value).__name__} {value!r:.60}")
        return
    if isinstance(value, jax.core.Tracer):
        return
    if value is None or isinstance(value, (str, bytes)) or dataclasses.is_dataclass(value):
        raise ValueError(f"{name} must be a real number or array, got "
                         f"{type(value).__name__} {value!r:.60}")
    arr = np.asarray(value)
    if arr.dtype.kind not in "fiu":
        raise ValueError(f"{name} must be a real number or array, got dtype {arr.dtype}")


def _no_field(tree, part: str, path: str) -> AttributeError:
    """The error for a path whose ``part`` names no field of ``tree``: the full dotted path
    and the closest field names (or all of them)."""
    names = [f.name for f in dataclasses.fields(tree)] if dataclasses.is_dataclass(tree) else []
    close = difflib.get_close_matches(part, names, n=3, cutoff=0.6)
    if close:
        hint = "; did you mean " + " or ".join(repr(c) for c in close) + "?"
    elif names:
        hint = f"; its fields are {', '.join(names)}"
    else:
        hint = f" ({type(tree).__name__} has no fields)"
    return AttributeError(f"no field {part!r} in {type(tree).__name__} (path {path!r}){hint}")


def _child(tree, name: str):
    """Field ``name`` of ``tree``; an absent optional part (None) reads as its default
    instance, whose every value is the ideal one (e.g. ``actuators.delay`` is 0), and an absent
    ``right_arm`` as ``arm`` (the twin)."""
    value = getattr(tree, name)
    if value is None and dataclasses.is_dataclass(tree):
        field = next((f for f in dataclasses.fields(tree) if f.name == name), None)
        if field is not None and "optional" in field.metadata:
            return field.metadata["optional"]()
        if field is not None and "copy_of" in field.metadata:  # right_arm: the twin of arm
            return getattr(tree, field.metadata["copy_of"])
    return value


def get_path(tree, path: str):
    """Value of the nested field ``path`` ('a.b.c') of a dataclass pytree (through an absent
    optional part, its default)."""
    parts = path.split(".")
    for i, part in enumerate(parts):
        if not hasattr(tree, part):
            raise _no_field(tree, part, path)
        tree = _child(tree, part) if i < len(parts) - 1 else getattr(tree, part)
    return tree


def set_path(tree, path: str, value, _full: str | None = None):
    """Copy of ``tree`` with the nested field ``path`` ('a.b.c') replaced by ``value``."""
    full = path if _full is None else _full
    head, _, rest = path.partition(".")
    if not dataclasses.is_dataclass(tree) or head not in {f.name for f in dataclasses.fields(tree)}:
        raise _no_field(tree, head, full)
    if rest:  # into an absent optional part: its default with this one field set
        value = set_path(_child(tree, head), rest, value, full)
    elif isinstance(value, numbers.Integral) and not isinstance(value, bool) and (
            head in _STATIC or next(f for f in dataclasses.fields(tree)
                                    if f.name == head).metadata.get("static")):
        value = int(value)  # static sizes stay Python ints (n_steps, substeps)
    elif type(value) is int:
        pass  # e.g. vmap in_axes trees built with set_path (see sweep.batched_scenario)
    elif not isinstance(value, str) and not dataclasses.is_dataclass(value):
        value = jnp.asarray(value)
    return dataclasses.replace(tree, **{head: value})


_WARNED = []


def _warn_if_float32() -> None:
    if not jax.config.jax_enable_x64 and not _WARNED:
        _WARNED.append(True)
        warnings.warn("jaxbiman: JAX runs in float32, the paper's reference numbers are float64; "
                      "add jax.config.update('jax_enable_x64', True) right after importing jax",
                      stacklevel=3)


def paper_scenario(name: str, base: Scenario | None = None, **overrides) -> Scenario:
    """One of the paper's four studies on the built-in defaults, with optional overrides.

    * ``no_adaptation``: Sec. IV, basic controller (14) only; A_int = 10 N, f_int = 50 Hz.
    * ``task_space``: Sec. IV, eq. (26) with the task-space law (20), gains (27)-(28).
    * ``task_space_external``: Sec. V, eq. (26) plus the push A_ext = 50 N, f_ext = 1 Hz.
    * ``hybrid_external``: Sec. V, eq. (34): task space plus proximal joint law (32), (35).

    ``law_form='continuous'`` among the overrides picks the rate form of the law for both laws.
    ``base`` (default ``Scenario()``) supplies everything the study does not set: the arm, the
    ball, the trajectory, the limits and the timing (e.g. a scenario read from a file); the
    study sets the controller, the push and the vibration.

    ``arm`` among the overrides may name a shipped arm (``"panda"``, ``"ur5"``,
    :data:`jaxbiman.arms.ARMS`): the study is then mapped onto it by :func:`for_arm`.
    """
    if name not in PAPER_SCENARIOS:
        raise ValueError(f"paper_scenario: name must be one of {PAPER_SCENARIOS}, got {name!r}")
    form = overrides.pop("law_form", "per_step")
    arm_name = overrides.pop("arm") if isinstance(overrides.get("arm"), str) else None
    if form not in adaptation.FORMS:
        raise ValueError(
            f"paper_scenario: law_form must be one of {adaptation.FORMS}, got {form!r}"
        )
    ctrl = Controller(task=control.paper_task_law(form), joint=control.paper_joint_law(form))
    if name == "no_adaptation":
        ctrl = ctrl.without_task().without_joint()
    elif name in ("task_space", "task_space_external"):
        ctrl = ctrl.without_joint()
    push = Push(amplitude=50.0, frequency=1.0) if name.endswith("_external") else Push()
    _warn_if_float32()
    if base is not None and not isinstance(base, Scenario):
        raise ValueError(f"paper_scenario: base must be a Scenario, got {type(base).__name__}")
    sc = dataclasses.replace(base if base is not None else Scenario(), controller=ctrl,
                             push=push, vibration=Vibration(10.0, 50.0))
    if arm_name is not None:
        sc = for_arm(sc, arm_name)
    sc = sc.replace(**overrides) if overrides else sc
    validate(sc)
    return sc


def arm_pair(sc: Scenario) -> Arm:
    """Both arms' models stacked on a leading axis 2 (left, right), each base's yaw folded into
    its first placement P_0 (``Rz(yaw) P_0``), so each model's base frame has the world's
    orientation (gravity, along world z, is unchanged by a yaw). What both engines run."""
    right = sc.arm if sc.right_arm is None else sc.right_arm
    pair = jax.tree_util.tree_map(lambda a, b: jnp.stack([jnp.asarray(a), jnp.asarray(b)]),
                                  sc.arm, right)
    yaw = jnp.asarray(sc.base_yaw)
    c, s_, z, o = jnp.cos(yaw), jnp.sin(yaw), jnp.zeros_like(yaw), jnp.ones_like(yaw)
    Rz = jnp.stack([jnp.stack([c, -s_, z], -1), jnp.stack([s_, c, z], -1),
                    jnp.stack([z, z, o], -1)], -2)  # (2, 3, 3)
    P0R, P0t = pair.placement_rotation[:, 0], pair.placement_translation[:, 0]
    rot0 = jnp.sum(Rz[:, :, :, None] * P0R[:, None, :, :], axis=2)  # Rz @ P0R
    trans0 = jnp.sum(Rz * P0t[:, None, :], axis=-1)  # Rz @ P0t
    return dataclasses.replace(
        pair, placement_rotation=pair.placement_rotation.at[:, 0].set(rot0),
        placement_translation=pair.placement_translation.at[:, 0].set(trans0))


def for_arm(sc: Scenario, arm, scale_disturbances: bool = True, hand_position=None) -> Scenario:
    """A PUMA 560 scenario ``sc`` moved onto another shipped arm (a name or an
    :class:`~jaxbiman.arms.ArmSpec`), by the rules of :mod:`jaxbiman.arms`.

    * the arm, and both arms' start posture ``q0``: the spec's nominal posture, or with
      ``hand_position`` ((3,) m, base frame) the posture that puts the hand there with the
      nominal hand orientation, by :func:`jaxbiman.arms.robot.inverse_kinematics` from the nominal
      posture (the solution nearest to it; refused if the residual exceeds 1e-9 m);
    * every joint-sized number (the margin L, the joint law's gains and Gamma, the push's
      Gamma, any actuator limits) re-indexed by the spec's ``role``: joint j takes the value of
      PUMA joint ``role[j]`` (:func:`jaxbiman.core.fields.take`);
    * the push acts at the spec's ``elbow_frame``;
    * with ``scale_disturbances``, every force of the vibration and the push (the fields in N)
      times ``payload / 2.5 kg``, the PUMA 560's payload.

    The ball, the path, the hand distance and the task-space gains are kept.
    """
    spec = arms.get(arm) if isinstance(arm, str) else arm
    if sc.arm.n != 6:
        raise ValueError(f"for_arm maps a PUMA 560 (6-joint) scenario onto another arm; "
                         f"Scenario.arm has {sc.arm.n} joints")
    out = fields.take(sc, "n", spec.role)
    posture = jnp.asarray(spec.posture, jnp.result_type(sc.q0))
    push = out.push
    if "elbow_frame" in {f.name for f in dataclasses.fields(push)}:
        push = dataclasses.replace(push, elbow_frame=spec.elbow_frame)
    new_arm = spec.build()
    if hand_position is not None:
        pose = np.array(robot.fkine(new_arm, posture))
        pose[:3, 3] = np.asarray(hand_position, float)
        posture = robot.inverse_kinematics(new_arm, pose, posture)
        miss = float(jnp.max(jnp.abs(robot.fkine(new_arm, posture) - pose)))
        if not miss < 1e-9:
            raise ValueError(f"for_arm: hand_position {np.asarray(hand_position).tolist()} m is "
                             f"out of the {spec.name}'s reach from its nominal posture (pose "
                             f"residual {miss:.3g})")
    out = dataclasses.replace(out, arm=new_arm, right_arm=None, q0=jnp.stack([posture, posture]),
                              push=push)
    if scale_disturbances:
        factor = spec.payload / arms.REFERENCE_PAYLOAD
        out = dataclasses.replace(out, vibration=fields.scale(out.vibration, "N", factor),
                                  push=fields.scale(out.push, "N", factor))
    validate(out)
    return out


# --------------------------------------------------------------------------- validation


def _values(x):
    return np.asarray(x, dtype=float)


def _require_shape(name, x, shape):
    s = np.shape(x)
    if s[len(s) - len(shape):] != shape or len(s) < len(shape):
        raise ValueError(f"{name} must have shape {shape} (after any batch axes), got {s}")


def _validate_arm(arm: Arm, name: str = "Scenario.arm"):
    n = arm.mass.shape[-1]
    for field, shape in [("placement_rotation", (n + 1, 3, 3)),
                         ("placement_translation", (n + 1, 3)), ("offset", (n,)),
                         ("mass", (n,)), ("com", (n, 3)), ("inertia", (n, 3, 3)),
                         ("gravity", (3,))]:
        _require_shape(f"{name}.{field}", getattr(arm, field), shape)
        require(f"{name}.{field}", getattr(arm, field), lambda v: np.abs(v) < 1e6,
                 "finite, |value| < 1e6")
    require(f"{name}.mass", arm.mass, lambda m: m >= 0, "[0, inf) kg")
    require(f"{name}.motor_inertia", arm.motor_inertia, lambda m: m >= 0, "[0, inf) kg m^2")
    eig = np.zeros(1) if traced(arm.inertia) else np.linalg.eigvalsh(_values(arm.inertia))
    if np.any(eig < -1e-12):
        link = int(np.argwhere(eig < -1e-12)[0][-2]) + 1
        raise ValueError(
            f"{name}.inertia of link {link} must be positive semi-definite, "
            f"got an eigenvalue {eig.min():g} kg m^2"
        )


def _validate_resolution(sc: Scenario, name: str, dist) -> None:
    """What a disturbance's fields declare (``fields.param``): each ``at_most`` field must not
    exceed the field it names (a random one's ranges, low <= high), each ``resolved`` field (a
    frequency, Hz; a band's upper edge) must be resolved by the physics step."""
    for low, high in declared(dist, "at_most").items():
        if not traced(getattr(dist, low), getattr(dist, high)) and np.any(
                _values(getattr(dist, low)) > _values(getattr(dist, high))):
            raise ValueError(f"Scenario.{name}.{low} = {np.max(_values(getattr(dist, low))):g} "
                             f"is out of range: allowed [0, {name}.{high}] (low <= high)")
    for key in declared(dist, "resolved"):
        if traced(sc.control_dt, getattr(dist, key)):
            continue
        h = _values(sc.control_dt) / sc.substeps
        fmax = 1.0 / (MIN_SAMPLES_PER_PERIOD * h)
        f = _values(getattr(dist, key))
        if np.any(f > fmax):
            need = int(np.ceil(np.max(f) * MIN_SAMPLES_PER_PERIOD
                               * np.max(_values(sc.control_dt))))
            raise ValueError(
                f"Scenario.{name}.{key} = {np.max(f):g} Hz cannot be resolved by the physics "
                f"step {np.max(h):g} s: allowed [0, {np.min(fmax):g}] Hz "
                f"({MIN_SAMPLES_PER_PERIOD} steps per period); use substeps >= {need}"
            )


def _validate_delay(sc: Scenario) -> None:
    """The delay must fit the actuators' torque history."""
    buffer = sc.actuators.buffer
    if isinstance(buffer, bool) or not isinstance(buffer, int) or buffer < 1:
        raise ValueError(f"Scenario.actuators.buffer = {buffer!r} is out of range: allowed "
                         f"int >= 1")
    if traced(sc.actuators.delay, sc.control_dt):
        return
    most = (buffer - 1) * np.min(_values(sc.control_dt))
    delay = np.max(_values(sc.actuators.delay))
    if delay > most * (1 + 1e-12):
        need = int(np.ceil(delay / np.min(_values(sc.control_dt)) - 1e-9)) + 1
        raise ValueError(f"Scenario.actuators.delay = {delay:g} s is out of range: allowed "
                         f"[0, {most:g}] s ((buffer - 1) control periods); use "
                         f"actuators=Actuators(buffer={need}) or more")


def scalar_fields(sc: Scenario | None = None) -> tuple[str, ...]:
    """Dotted paths of the fields of ``sc`` (default ``Scenario()``) that hold one number per
    scenario (shape () unless batched), from the fields' declarations."""
    return tuple(fields.scalar_paths(Scenario() if sc is None else sc)) + (
        "arm.coulomb_velocity",)


def __getattr__(name):
    if name == "SCALAR_FIELDS":  # built on first use: importing jaxbiman creates no arrays
        return scalar_fields()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def validate(sc: Scenario, *, batched: bool = False) -> Scenario:
    """Check every value of a scenario; raise ``ValueError`` naming field, value and range.

    A walk over the fields' declarations (:mod:`jaxbiman.core.fields`: unit, shape, range, choices)
    plus the few checks across fields. Works on concrete leaves; ``batched=True`` accepts
    leading batch axes (as built by ``sweep.batched_scenario``), otherwise every field must
    have its declared shape exactly. Returns the scenario for chaining.
    """
    if not isinstance(sc, Scenario):
        raise TypeError(f"expected a jaxbiman Scenario, got {type(sc).__name__}")
    for name in _STATIC:
        value = getattr(sc, name)
        if not isinstance(value, int) or value < 1:
            raise ValueError(f"Scenario.{name} = {value!r} is out of range: allowed int >= 1")
    if not batched and np.shape(sc.arm.coulomb_velocity) != ():
        raise ValueError(f"Scenario.arm.coulomb_velocity must be a scalar (shape ()), got "
                         f"shape {np.shape(sc.arm.coulomb_velocity)}; for many values use "
                         f"run_sweep or jax.vmap")
    _validate_arm(sc.arm)
    if sc.right_arm is not None:
        if not isinstance(sc.right_arm, Arm):
            raise ValueError(f"Scenario.right_arm must be a jaxbiman.Arm or None, got "
                             f"{type(sc.right_arm).__name__}")
        if sc.right_arm.n != sc.arm.n:
            raise ValueError(f"Scenario.right_arm must have as many joints as Scenario.arm "
                             f"({sc.arm.n}), got {sc.right_arm.n}")
        _validate_arm(sc.right_arm, "Scenario.right_arm")
    fields.check(sc, "Scenario", {"n": sc.arm.n}, batched)
    if not traced(sc.ball.radius, sc.hand_distance) and np.any(
            _values(sc.hand_distance) >= 2 * _values(sc.ball.radius)):
        p, two_r = np.broadcast_arrays(_values(sc.hand_distance), 2 * _values(sc.ball.radius))
        i = np.argmax(np.ravel(p >= two_r))
        raise ValueError(
            f"Scenario.hand_distance = {np.ravel(p)[i]:g} m is out of range: allowed (0, 2r) = "
            f"(0, {np.ravel(two_r)[i]:g}) m, or the ball is dropped at once"
        )
    if sc.actuators is not None:
        _validate_delay(sc)
    _validate_resolution(sc, "vibration", sc.vibration)
    _validate_resolution(sc, "push", sc.push)
    return sc
