"""Numbers from rollouts: a streaming accumulator over log rows, and :func:`summarise`.

One definition serves both paths: :func:`summarise` folds :func:`update` over a stored
:class:`~jaxbiman.engine.simulate.Log`; :func:`jaxbiman.engine.simulate.evaluate` folds the same
update inside the rollout's scan without storing the log. Only rows whose state was live count.

Effort is never defined in the paper (PAPER_NOTES 15): ``effort`` is the integral of
||tau_u||^2 dt, ``adaptive_effort`` the same for the adaptive terms alone (tau_x + tau_j).

A user's own metric is a :class:`Metric`, defined anywhere and passed to ``evaluate``,
``summarise`` or ``run_sweep`` (``metrics=(...)``): its value arrives in ``Summary.extra`` and
under its name in sweeps, labelled by the dimensions it declares (docs/EXTENDING.md).
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple, Protocol

import jax
import jax.numpy as jnp
import numpy as np

from ..core.algebra import apply, max_all, maximum, minimum, safe_sqrt, sum_last, where
from .failure import FAILURE_NAMES

__all__ = ["Summary", "Accumulator", "FAILURE_NAMES", "ORIENTATION_WEIGHT", "init", "update",
           "finalize", "summarise", "safe_sqrt", "to_json", "metric", "ARM", "TASK", "JOINT",
           "Metric", "check_metrics"]

#: m/rad: how much a radian of hand orientation error counts against a metre of position error
#: in ``Summary.rms_pose_error_m`` (1 mrad weighs as 0.1 mm). A fixed constant, so that no gain
#: of the controller can change what the tracking error means (unlike ``eps_x``, whose kappa is
#: a gain).
ORIENTATION_WEIGHT = 0.1


class Accumulator(NamedTuple):
    """Running sums over live control steps (arms on the leading axis of each field)."""

    count: jax.Array  # () live steps
    time: jax.Array  # () live time, s
    sum_eps2: jax.Array  # (2,) sum ||eps_x||^2
    max_eps: jax.Array  # (2,)
    sum_pos2: jax.Array  # (2,) sum ||x - x*||^2
    max_pos: jax.Array  # (2,)
    sum_rot2: jax.Array  # (2,) sum ||rotation error||^2
    peak_k: jax.Array  # (2, 6) max |diag K_x|
    sum_k: jax.Array  # (2, 6) sum |diag K_x|
    peak_d: jax.Array  # (2, 6)
    sum_d: jax.Array  # (2, 6)
    peak_f: jax.Array  # (2, 6) max |F_x|
    sum_f: jax.Array  # (2, 6)
    peak_kj: jax.Array  # (2, n) max |diag K_sh|
    peak_dj: jax.Array  # (2, n)
    effort: jax.Array  # (2,) sum ||tau_u||^2 dt
    adaptive_effort: jax.Array  # (2,)
    max_distance: jax.Array  # () max hand distance, m
    max_speed: jax.Array  # () max |qd| over both arms' joints, rad/s
    failure: jax.Array  # () int32
    failure_time: jax.Array  # () s
    failure_margin: jax.Array  # () min of the live steps' failure margins
    extra: tuple = ()  # the running states of the user's metrics (:class:`Metric`), in order


#: a metric's own dimensions after any condition axes: per arm, per arm and task-space
#: component, per arm and joint
ARM, TASK, JOINT = ("arm",), ("arm", "component"), ("arm", "joint")


class Metric(Protocol):
    """A user's own metric, folded over the log rows inside the rollout like the built-in ones.

    Any registered pytree (``jax.tree_util.register_dataclass``, like a law) with:

    * ``name``: a static str, the key of its value in ``Summary.extra`` and in sweeps (not a
      :class:`Summary` field's name);
    * ``dims``: a static tuple of the names of its value's dimensions (``()``, :data:`ARM`,
      :data:`TASK`, :data:`JOINT` or names of its own), which label it in sweep results;
    * ``init(n, dtype)``: its running state before the first row (arrays; arms on the leading
      axis), for arms of n joints;
    * ``update(acc, row)``: the state after one :class:`~jaxbiman.engine.step.Log` row
      (unbatched, arms on the leading axis), written in :mod:`jaxbiman.core.algebra`
      (``where``, ``maximum``, ``sum_last``, ``apply``, operators) so that the fast engine runs
      it too; count only rows whose state was live (``row.alive``);
    * ``value(acc)``: its value from the final state, of the shape ``dims`` names.

    Its numeric fields (a threshold, a weight) are pytree leaves, passed to the compiled
    rollout as arguments.
    """

    name: str
    dims: tuple

    def init(self, n: int, dtype): ...

    def update(self, acc, row): ...

    def value(self, acc): ...


def check_metrics(metrics) -> tuple:
    """``metrics`` as a tuple of :class:`Metric`, or a ``ValueError`` naming what is wrong."""
    metrics = tuple(metrics or ())
    taken = set(Summary.names())
    seen = set()
    for i, m in enumerate(metrics):
        name = getattr(m, "name", None)
        where = f"metrics[{i}]" + (f" ({name!r})" if isinstance(name, str) else "")
        if not isinstance(name, str) or not name.isidentifier():
            raise ValueError(f"{where}: a metric's name must be an identifier str, got "
                             f"{name!r}")
        if name in taken or name in seen:
            raise ValueError(f"{where}: the name {name!r} is taken ("
                             + ("a Summary field" if name in taken else "two metrics") + ")")
        seen.add(name)
        dims = getattr(m, "dims", None)
        if not isinstance(dims, tuple) or not all(isinstance(d, str) for d in dims):
            raise ValueError(f"{where}: dims must be a tuple of str (() for a scalar), got "
                             f"{dims!r}")
        missing = [k for k in ("init", "update", "value") if not callable(getattr(m, k, None))]
        if missing:
            raise ValueError(f"{where}: a metric needs the methods init, update and value; "
                             f"missing {', '.join(missing)}")
        if jax.tree_util.tree_leaves(m) == [m]:
            raise ValueError(f"{where}: {type(m).__name__} is not a registered pytree; "
                             "declare it with jax.tree_util.register_dataclass (name and dims "
                             "as static fields)")
    return metrics


def metric(dims=()):
    """A :class:`Summary` field that declares its own dimensions (a tuple of names; () for a
    scalar), which labelled results (:mod:`jaxbiman.studies.results`) give its trailing axes."""
    return dataclasses.field(metadata=dict(dims=tuple(dims)))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Summary:
    """Outcome of one rollout (arms: index 0 left, 1 right). Indexable by field name too.

    Attributes:
        completed: () bool, no failure over the horizon.
        failure: () int32 code: 0 none, 1 dropped, 2 unstable.
        failure_time_s: () s at the end of the failing control step; nan if none.
        rms_tracking_error: (2,) RMS over time of ||eps_x|| (eps_x = de_x/dt + kappa e_x, the
            paper's sliding variable; its scale depends on the gain kappa).
        max_tracking_error: (2,) max over time of ||eps_x||.
        rms_position_error_m: (2,) RMS of ||x - x*||, m.
        max_position_error_m: (2,) max of ||x - x*||, m.
        rms_orientation_error_rad: (2,) RMS of the rotation error's norm (the last three
            entries of e_x, eq. (19)), rad.
        rms_pose_error_m: (2,) RMS of ||[x - x*; w e_R]|| with w = :data:`ORIENTATION_WEIGHT`,
            m: the tracking error that tuning minimises and reports. Unlike
            ``rms_tracking_error`` (eps_x = de_x/dt + kappa e_x, eq. (19), whose kappa is a
            tunable gain), no gain changes its definition.
        peak_stiffness_diag, mean_abs_stiffness_diag: (2, 6) max and mean of |diag K_x|.
        peak_damping_diag, mean_abs_damping_diag: (2, 6) same for D_x.
        peak_force, mean_abs_force: (2, 6) same for F_x.
        peak_joint_stiffness_diag, peak_joint_damping_diag: (2, n) max |diag K_sh|, |diag D_sh|.
        effort: (2,) integral of ||tau_u||^2 dt, N^2 m^2 s.
        adaptive_effort: (2,) integral of ||tau_x + tau_j||^2 dt, N^2 m^2 s.
        duration_s: () live simulated time, s.
        max_hand_distance_m: () largest distance between the hands while live, m (the ball
            drops at 2r).
        max_joint_speed: () largest |qd| of any joint while live, rad/s (the limit is
            ``Scenario.limits.max_joint_speed``).
        failure_margin: () the failure margin, dimensionless: the minimum over the live steps (the
            failing one included) of ``min(1 - d/2r, 1 - max|qd|/qd_max,
            1 - ||x - x*||/e_max)`` (:mod:`jaxbiman.models.failure`). In (0, 1] while the run holds,
            <= 0 when it fails, continuous in the parameters across the boundary; a hard
            minimum, so its gradient is that of the binding step and check.
        extra: the user's metrics (:class:`Metric`), ``{name: value}``; empty without them.
    """

    completed: jax.Array = metric(())
    failure: jax.Array = metric(())
    failure_time_s: jax.Array = metric(())
    rms_tracking_error: jax.Array = metric(ARM)
    max_tracking_error: jax.Array = metric(ARM)
    rms_position_error_m: jax.Array = metric(ARM)
    max_position_error_m: jax.Array = metric(ARM)
    rms_orientation_error_rad: jax.Array = metric(ARM)
    rms_pose_error_m: jax.Array = metric(ARM)
    peak_stiffness_diag: jax.Array = metric(TASK)
    mean_abs_stiffness_diag: jax.Array = metric(TASK)
    peak_damping_diag: jax.Array = metric(TASK)
    mean_abs_damping_diag: jax.Array = metric(TASK)
    peak_force: jax.Array = metric(TASK)
    mean_abs_force: jax.Array = metric(TASK)
    peak_joint_stiffness_diag: jax.Array = metric(JOINT)
    peak_joint_damping_diag: jax.Array = metric(JOINT)
    effort: jax.Array = metric(ARM)
    adaptive_effort: jax.Array = metric(ARM)
    duration_s: jax.Array = metric(())
    max_hand_distance_m: jax.Array = metric(())
    max_joint_speed: jax.Array = metric(())
    failure_margin: jax.Array = metric(())
    extra: dict = dataclasses.field(default_factory=dict, metadata=dict(dims=None))

    def __getitem__(self, key: str):
        if key in self.extra:
            return self.extra[key]
        if key == "extra" or key not in self.__dataclass_fields__:
            raise KeyError(f"Summary has no metric {key!r}")
        return getattr(self, key)

    def keys(self):
        """Metric names, as for a dict: the fields, then the user's metrics (``extra``)."""
        return [*self.names(), *self.extra]

    @classmethod
    def names(cls) -> tuple:
        """The built-in metrics' names (the fields but ``extra``)."""
        return tuple(f.name for f in dataclasses.fields(cls) if f.name != "extra")

    @classmethod
    def dims(cls, name: str) -> tuple:
        """The dimensions that the metric ``name`` declares (:func:`metric`)."""
        field = cls.__dataclass_fields__.get(name)
        if field is None or name == "extra":
            raise KeyError(f"Summary has no metric {name!r} (a user's metric declares its own: "
                           "Metric.dims)")
        return field.metadata["dims"]


def init(n: int, dtype=float, metrics=()) -> Accumulator:
    """Empty accumulator for arms with n joints (and the user's ``metrics``)."""
    z2, z6, zn = jnp.zeros(2, dtype), jnp.zeros((2, 6), dtype), jnp.zeros((2, n), dtype)
    zero = jnp.zeros((), dtype)
    return Accumulator(
        count=zero, time=zero, sum_eps2=z2, max_eps=z2, sum_pos2=z2, max_pos=z2, sum_rot2=z2,
        peak_k=z6, sum_k=z6, peak_d=z6, sum_d=z6, peak_f=z6, sum_f=z6, peak_kj=zn, peak_dj=zn,
        effort=z2, adaptive_effort=z2, max_distance=zero, max_speed=zero,
        failure=jnp.array(0, jnp.int32), failure_time=jnp.array(jnp.nan, dtype),
        failure_margin=jnp.ones((), dtype), extra=tuple(m.init(n, dtype) for m in metrics))


def update(acc: Accumulator, row, metrics=()) -> Accumulator:
    """Fold one log row (a :class:`~jaxbiman.engine.simulate.Log` slice) into the accumulator
    (and into the states of the user's ``metrics``, those of :func:`init`).

    Written in :mod:`jaxbiman.core.algebra`: the fast engine folds its rows with the same code."""
    live = row.alive
    w = live.astype(jnp.result_type(row.dt))
    eps2 = sum_last(row.eps_x**2)
    # the true hands' errors (the controller's measured ones differ only with sensors)
    pos2 = sum_last(row.e_true[..., :3] ** 2)
    rot2 = sum_last(row.e_true[..., 3:] ** 2)
    eps, pos = apply(safe_sqrt, eps2), apply(safe_sqrt, pos2)  # finite gradients at zero
    k, d, f = abs(row.stiffness_diag), abs(row.damping_diag), abs(row.force)
    keep_max = lambda old, new: where(live, maximum(old, new), old)
    tau_adaptive = row.tau_task + row.tau_joint
    first_failure = (acc.failure == 0) & (row.failure != 0)
    return Accumulator(
        count=acc.count + w,
        time=acc.time + w * row.dt,
        sum_eps2=acc.sum_eps2 + w * eps2,
        max_eps=keep_max(acc.max_eps, eps),
        sum_pos2=acc.sum_pos2 + w * pos2,
        max_pos=keep_max(acc.max_pos, pos),
        sum_rot2=acc.sum_rot2 + w * rot2,
        peak_k=keep_max(acc.peak_k, k),
        sum_k=acc.sum_k + w * k,
        peak_d=keep_max(acc.peak_d, d),
        sum_d=acc.sum_d + w * d,
        peak_f=keep_max(acc.peak_f, f),
        sum_f=acc.sum_f + w * f,
        peak_kj=keep_max(acc.peak_kj, abs(row.joint_stiffness_diag)),
        peak_dj=keep_max(acc.peak_dj, abs(row.joint_damping_diag)),
        effort=acc.effort + w * row.dt * sum_last(row.tau**2),
        adaptive_effort=acc.adaptive_effort + w * row.dt * sum_last(tau_adaptive**2),
        max_distance=keep_max(acc.max_distance, row.hand_distance),
        max_speed=keep_max(acc.max_speed, max_all(abs(row.qd))),
        failure=jnp.where(first_failure, row.failure, acc.failure),
        failure_time=jnp.where(first_failure, row.t + row.dt, acc.failure_time),
        failure_margin=where(live, minimum(acc.failure_margin, row.failure_margin),
                             acc.failure_margin),
        extra=tuple(m.update(a, row) for m, a in zip(metrics, acc.extra, strict=True)),
    )


def finalize(acc: Accumulator, metrics=()) -> Summary:
    """Turn running sums into a :class:`Summary` (the user's ``metrics`` into ``extra``)."""
    n = jnp.maximum(acc.count, 1.0)
    return Summary(
        completed=acc.failure == 0,
        failure=acc.failure,
        failure_time_s=acc.failure_time,
        rms_tracking_error=safe_sqrt(acc.sum_eps2 / n),  # 0 with a zero gradient if no step
        max_tracking_error=acc.max_eps,
        rms_position_error_m=safe_sqrt(acc.sum_pos2 / n),
        max_position_error_m=acc.max_pos,
        rms_orientation_error_rad=safe_sqrt(acc.sum_rot2 / n),
        rms_pose_error_m=safe_sqrt((acc.sum_pos2 + ORIENTATION_WEIGHT**2 * acc.sum_rot2) / n),
        peak_stiffness_diag=acc.peak_k,
        mean_abs_stiffness_diag=acc.sum_k / n,
        peak_damping_diag=acc.peak_d,
        mean_abs_damping_diag=acc.sum_d / n,
        peak_force=acc.peak_f,
        mean_abs_force=acc.sum_f / n,
        peak_joint_stiffness_diag=acc.peak_kj,
        peak_joint_damping_diag=acc.peak_dj,
        effort=acc.effort,
        adaptive_effort=acc.adaptive_effort,
        duration_s=acc.time,
        max_hand_distance_m=acc.max_distance,
        max_joint_speed=acc.max_speed,
        failure_margin=acc.failure_margin,
        extra={m.name: m.value(a) for m, a in zip(metrics, acc.extra, strict=True)},
    )


@jax.jit
def _summarise(log, metrics) -> Summary:
    n = log.q.shape[-1]
    acc, _ = jax.lax.scan(lambda a, row: (update(a, row, metrics), None),
                          init(n, log.q.dtype, metrics), log)
    return finalize(acc, metrics)


def summarise(log, metrics=()) -> Summary:
    """Per-scenario outcome of a :class:`~jaxbiman.engine.simulate.Log`, as arrays (see
    :class:`Summary`; the fields of ``summary.json``), with the user's ``metrics``
    (:class:`Metric`) in ``Summary.extra``."""
    return _summarise(log, check_metrics(metrics))


def to_json(summary: Summary) -> dict:
    """Plain-Python dict of one (unbatched) summary, failure as null/'dropped'/'unstable'."""
    out = {}
    for key in summary.keys():  # the fields, then the user's metrics
        value = np.asarray(summary[key])
        if key == "failure":
            out[key] = FAILURE_NAMES[int(value)]
        elif key == "completed":
            out[key] = bool(value)
        elif key == "failure_time_s":
            out[key] = None if np.isnan(value) else float(value)
        else:
            out[key] = value.tolist()
    return out
