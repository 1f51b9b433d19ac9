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

from . import adaptation, control, trajectory
from .control import Controller
from .disturbance import Push, Vibration
from .payload import Ball
from .puma560 import QN, puma560
from .robot import Arm
from .trajectory import MinimumJerk
from .trees import is_concrete

__all__ = [
    "Limits",
    "Scenario",
    "PAPER_SCENARIOS",
    "paper_scenario",
    "validate",
    "get_path",
    "set_path",
]

#: the paper's studies: Sec. IV (internal vibration) and Sec. V (plus the external push).
PAPER_SCENARIOS = ("no_adaptation", "task_space", "task_space_external", "hybrid_external")

#: physics steps per period of the fastest disturbance that count as "resolved".
MIN_SAMPLES_PER_PERIOD = 10


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Limits:
    """Bounds past which a run is declared unstable (checked every control step).

    Attributes:
        max_joint_speed: () largest |qd| of any joint, rad/s.
        max_position_error: () largest hand position error ||x - x*||, m.
    """

    max_joint_speed: jax.Array = 20.0
    max_position_error: jax.Array = 0.5


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Scenario:
    """Two identical arms carrying one ball: parameters of one rollout (SI units).

    Attributes:
        arm: the arm model, shared by both arms.
        q0: (2, n) initial joint angles of the left and right arm, rad.
        left_base: (3,) world position of the left arm's base, m (bases are not rotated).
        hand_distance: () p*, the desired and initial distance between the hands, m; the right
            base sits at ``left_base + p* e_y``, so twin arms at one pose hold the ball, eq. (13).
        ball: the object, eqs. (1)-(5).
        trajectory: the leading hand's minimum-jerk path, eq. (7).
        vibration: internal vibration, eqs. (24)-(25).
        push: external push, eqs. (29)-(31).
        controller: gains of eqs. (14)-(35).
        limits: instability bounds.
        control_dt: () control period, s (zero-order hold between control steps).
        n_steps: static number of control steps of the rollout.
        substeps: static physics steps per control period.
    """

    arm: Arm = dataclasses.field(default_factory=puma560)
    q0: jax.Array = dataclasses.field(default_factory=lambda: jnp.array([QN, QN]))
    left_base: jax.Array = dataclasses.field(default_factory=lambda: jnp.zeros(3))
    hand_distance: jax.Array = 0.48
    ball: Ball = dataclasses.field(default_factory=Ball)
    trajectory: MinimumJerk = dataclasses.field(default_factory=MinimumJerk)
    vibration: Vibration = dataclasses.field(default_factory=Vibration)
    push: Push = dataclasses.field(default_factory=Push)
    controller: Controller = dataclasses.field(default_factory=Controller)
    limits: Limits = dataclasses.field(default_factory=Limits)
    control_dt: jax.Array = 1e-3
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
            _require("Scenario.control_dt", out.control_dt, lambda v: (v > 0) & (v <= 0.05),
                     "(0, 0.05] s")
            _require("Scenario.trajectory.duration", out.trajectory.duration, lambda v: v > 0,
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
    if dataclasses.is_dataclass(old):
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


def get_path(tree, path: str):
    """Value of the nested field ``path`` ('a.b.c') of a dataclass pytree."""
    for part in path.split("."):
        if not hasattr(tree, part):
            raise _no_field(tree, part, path)
        tree = getattr(tree, part)
    return tree


def set_path(tree, path: str, value, _full: str | None = None):
    """Copy of ``tree`` with the nested field ``path`` ('a.b.c') replaced by ``value``."""
    full = path if _full is None else _full
    head, _, rest = path.partition(".")
    if not dataclasses.is_dataclass(tree) or head not in {f.name for f in dataclasses.fields(tree)}:
        raise _no_field(tree, head, full)
    if rest:
        value = set_path(getattr(tree, head), rest, value, full)
    elif isinstance(value, numbers.Integral) and not isinstance(value, bool) and head in _STATIC:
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
    """
    if name not in PAPER_SCENARIOS:
        raise ValueError(f"paper_scenario: name must be one of {PAPER_SCENARIOS}, got {name!r}")
    form = overrides.pop("law_form", "per_step")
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
    sc = sc.replace(**overrides) if overrides else sc
    validate(sc)
    return sc


# --------------------------------------------------------------------------- validation


def _values(x):
    return np.asarray(x, dtype=float)


def _traced(*xs) -> bool:
    """True when a value is a tracer (inside ``jax.jit``): it is checked by value later, when
    the caller's call is concrete (``evaluate`` validates concrete scenarios)."""
    return any(isinstance(x, jax.core.Tracer) for x in xs)


def _require(name, x, ok, allowed):
    if _traced(x):
        return
    x = _values(x)
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{name} must be finite, got {x}")
    if not np.all(ok(x)):
        bad = x[~ok(x)] if x.ndim else x
        raise ValueError(f"{name} = {np.ravel(bad)[0]:g} is out of range: allowed {allowed}")


def _require_shape(name, x, shape):
    s = np.shape(x)
    if s[len(s) - len(shape):] != shape or len(s) < len(shape):
        raise ValueError(f"{name} must have shape {shape} (after any batch axes), got {s}")


def _validate_arm(arm: Arm):
    n = arm.d.shape[-1]
    for name, shape in [("d", (n,)), ("a", (n,)), ("alpha", (n,)), ("offset", (n,)),
                        ("mass", (n,)), ("com", (n, 3)), ("inertia", (n, 3, 3)),
                        ("gravity", (3,))]:
        _require_shape(f"Scenario.arm.{name}", getattr(arm, name), shape)
        _require(f"Scenario.arm.{name}", getattr(arm, name), lambda v: np.abs(v) < 1e6,
                 "finite, |value| < 1e6")
    _require("Scenario.arm.mass", arm.mass, lambda m: m >= 0, "[0, inf) kg")
    _require("Scenario.arm.motor_inertia", arm.motor_inertia, lambda m: m >= 0, "[0, inf) kg m^2")
    eig = np.zeros(1) if _traced(arm.inertia) else np.linalg.eigvalsh(_values(arm.inertia))
    if np.any(eig < -1e-12):
        link = int(np.argwhere(eig < -1e-12)[0][-2]) + 1
        raise ValueError(
            f"Scenario.arm.inertia of link {link} must be positive semi-definite, "
            f"got an eigenvalue {eig.min():g} kg m^2"
        )


def _validate_law(prefix, law: adaptation.AdaptiveLaw, n):
    if law.form not in adaptation.FORMS:
        raise ValueError(f"{prefix}.form must be one of {adaptation.FORMS}, got {law.form!r}")
    if law.product not in adaptation.PRODUCTS:
        raise ValueError(f"{prefix}.product must be one of {adaptation.PRODUCTS}, got "
                         f"{law.product!r}")
    size = 6 if prefix.endswith("task") else n
    for f in ("q_force", "q_stiffness", "q_damping", "mask"):
        _require_shape(f"{prefix}.{f}", getattr(law, f), (size,))
        _require(f"{prefix}.{f}", getattr(law, f), lambda v: v >= 0, "[0, inf) per entry")
    _require(f"{prefix}.a", law.a, lambda v: v >= 0, "[0, inf)")
    _require(f"{prefix}.b", law.b, lambda v: v >= 0, "[0, inf)")


#: fields that hold one number per scenario (shape () unless batched).
SCALAR_FIELDS = ("hand_distance", "control_dt", "ball.mass", "ball.stiffness", "ball.damping",
                 "ball.natural_length", "ball.radius", "trajectory.duration",
                 "vibration.amplitude", "vibration.frequency", "push.amplitude",
                 "push.frequency", "controller.kappa", "controller.task.a", "controller.task.b",
                 "controller.joint.a", "controller.joint.b", "limits.max_joint_speed",
                 "limits.max_position_error", "arm.coulomb_velocity")


def validate(sc: Scenario, *, batched: bool = False) -> Scenario:
    """Check every value of a scenario; raise ``ValueError`` naming field, value and range.

    Works on concrete leaves; ``batched=True`` accepts leading batch axes (as built by
    ``sweep.batched_scenario``), otherwise every scalar field must have shape (). Returns the
    scenario for chaining.
    """
    if not isinstance(sc, Scenario):
        raise TypeError(f"expected a jaxbiman Scenario, got {type(sc).__name__}")
    if not batched:
        for path in SCALAR_FIELDS:
            shape = np.shape(get_path(sc, path))
            if shape != ():
                raise ValueError(f"Scenario.{path} must be a scalar (shape ()), got shape "
                                 f"{shape}; for many values use run_sweep or jax.vmap")
    _validate_arm(sc.arm)
    n = sc.arm.d.shape[-1]
    _require_shape("Scenario.q0", sc.q0, (2, n))
    _require("Scenario.q0", sc.q0, lambda q: np.abs(q) < 4 * np.pi, "(-4 pi, 4 pi) rad")
    _require_shape("Scenario.left_base", sc.left_base, (3,))
    _require("Scenario.left_base", sc.left_base, lambda v: np.abs(v) < 1e3, "(-1e3, 1e3) m")
    b = sc.ball
    _require("Scenario.ball.mass", b.mass, lambda v: v > 0, "(0, inf) kg")
    _require("Scenario.ball.stiffness", b.stiffness, lambda v: v >= 0, "[0, inf) N/m")
    _require("Scenario.ball.damping", b.damping, lambda v: v >= 0, "[0, inf) N s/m")
    _require("Scenario.ball.natural_length", b.natural_length, lambda v: v > 0, "(0, inf) m")
    _require("Scenario.ball.radius", b.radius, lambda v: v > 0, "(0, inf) m")
    _require("Scenario.hand_distance", sc.hand_distance, lambda v: v > 0, "(0, 2r) m")
    if not _traced(b.radius, sc.hand_distance) and np.any(
            _values(sc.hand_distance) >= 2 * _values(b.radius)):
        p, two_r = np.broadcast_arrays(_values(sc.hand_distance), 2 * _values(b.radius))
        i = np.argmax(np.ravel(p >= two_r))
        raise ValueError(
            f"Scenario.hand_distance = {np.ravel(p)[i]:g} m is out of range: allowed (0, 2r) = "
            f"(0, {np.ravel(two_r)[i]:g}) m, or the ball is dropped at once"
        )
    tr = sc.trajectory
    if tr.profile not in trajectory.PROFILES:
        raise ValueError(f"Scenario.trajectory.profile must be one of {trajectory.PROFILES}, "
                         f"got {tr.profile!r}")
    _require("Scenario.trajectory.duration", tr.duration, lambda v: v > 0, "(0, inf) s")
    _require_shape("Scenario.trajectory.displacement", tr.displacement, (3,))
    _require("Scenario.trajectory.displacement", tr.displacement, lambda v: np.abs(v) < 10,
             "(-10, 10) m per axis")
    _require("Scenario.control_dt", sc.control_dt, lambda v: (v > 0) & (v <= 0.05), "(0, 0.05] s")
    if not isinstance(sc.n_steps, int) or sc.n_steps < 1:
        raise ValueError(f"Scenario.n_steps = {sc.n_steps!r} is out of range: allowed int >= 1")
    if not isinstance(sc.substeps, int) or sc.substeps < 1:
        raise ValueError(f"Scenario.substeps = {sc.substeps!r} is out of range: allowed int >= 1")
    for name, dist in (("vibration", sc.vibration), ("push", sc.push)):
        _require(f"Scenario.{name}.amplitude", dist.amplitude, lambda v: v >= 0, "[0, inf) N")
        _require(f"Scenario.{name}.frequency", dist.frequency, lambda v: v >= 0, "[0, inf) Hz")
        if _traced(sc.control_dt, dist.frequency):
            continue
        h = _values(sc.control_dt) / sc.substeps
        fmax = 1.0 / (MIN_SAMPLES_PER_PERIOD * h)
        f = _values(dist.frequency)
        if np.any(f > fmax):
            need = int(np.ceil(np.max(f) * MIN_SAMPLES_PER_PERIOD * np.max(_values(sc.control_dt))))
            raise ValueError(
                f"Scenario.{name}.frequency = {np.max(f):g} Hz cannot be resolved by the physics "
                f"step {np.max(h):g} s: allowed [0, {np.min(fmax):g}] Hz "
                f"({MIN_SAMPLES_PER_PERIOD} steps per period); use substeps >= {need}"
            )
    _require_shape("Scenario.push.direction", sc.push.direction, (6,))
    _require("Scenario.push.direction", sc.push.direction, lambda v: np.abs(v) <= 1e3,
             "finite, |value| <= 1e3")
    _require_shape("Scenario.push.joint_mask", sc.push.joint_mask, (n,))
    _require("Scenario.push.joint_mask", sc.push.joint_mask, lambda v: (v >= 0) & (v <= 1),
             "[0, 1] per joint")
    if sc.push.point not in ("end_effector", "elbow"):
        raise ValueError(f"Scenario.push.point must be 'end_effector' or 'elbow', "
                         f"got {sc.push.point!r}")
    c = sc.controller
    _require("Scenario.controller.kappa", c.kappa, lambda v: v > 0, "(0, inf) 1/s")
    _require_shape("Scenario.controller.margin", c.margin, (n,))
    _require("Scenario.controller.margin", c.margin, lambda v: v >= 0, "[0, inf) per entry")
    if c.margin_space not in control.MARGIN_SPACES:
        raise ValueError(f"Scenario.controller.margin_space must be one of "
                         f"{control.MARGIN_SPACES}, got {c.margin_space!r}")
    if c.right_reference not in control.RIGHT_REFERENCES:
        raise ValueError(f"Scenario.controller.right_reference must be one of "
                         f"{control.RIGHT_REFERENCES}, got {c.right_reference!r}")
    _validate_law("Scenario.controller.task", c.task, n)
    _validate_law("Scenario.controller.joint", c.joint, n)
    _require("Scenario.limits.max_joint_speed", sc.limits.max_joint_speed, lambda v: v > 0,
             "(0, inf) rad/s")
    _require("Scenario.limits.max_position_error", sc.limits.max_position_error, lambda v: v > 0,
             "(0, inf) m")
    return sc
