"""Gain tuning by gradient descent: ``jax.grad`` through the whole rollout, ``optax`` updates.

The tuned gains (any leaves named by dotted paths, e.g. ``controller.task.q_stiffness`` or
``controller.margin``) are optimised in log space, so they stay positive, against a cost built
from the rollout's :class:`~jaxbiman.models.metrics.Summary`.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from ..core import executables
from ..engine.scenarios import Scenario, get_path, set_path, validate
from ..engine.simulate import ENGINES, evaluate
from ..models.metrics import Summary

__all__ = ["default_cost", "tracking_cost", "TuneResult", "tune", "sensitivity", "GAINS",
           "gradient_engine", "gradient_times", "GRADIENT_COSTS", "GradientCost", "log_gains",
           "with_log_gains", "positive_gains",
           "robust_cost", "batch_cost", "RobustObjective", "tune_robust", "descend",
           "descend_runs", "heldout_table", "heldout_row", "HELDOUT_COLUMNS", "TRACKING_SCALE",
           "EFFORT_WEIGHT", "FAILURE_PENALTY", "effort_rate", "EFFORT_CAP_WIDTH",
           "LINESEARCHES"]


#: m: the tracking term of the tuning costs is the pose error in units of this (1 mm), so a
#: cost of 5 means about 5 mm of RMS tracking error.
TRACKING_SCALE = 1e-3

#: effort weight of the tuning costs, per N^2 m^2 of effort rate (1/s x N^2 m^2 s): at the
#: paper's gains (effort rate ~6e3-9e3 N^2 m^2/s, pose error ~5-8 mm) effort is about a tenth
#: of the cost.
EFFORT_WEIGHT = 1e-4


def tracking_cost(summary: Summary):
    """Mean over the hands of RMS ||[x - x*; w e_R]|| (``Summary.rms_pose_error_m``) in units of
    :data:`TRACKING_SCALE` (mm): the tracking term of every tuning cost. Built from the pose
    error alone, it means the same whatever the gains (kappa included)."""
    return jnp.mean(summary.rms_pose_error_m) / TRACKING_SCALE


#: cost per unit of horizon lost to a failure (a failed run stops accumulating tracking cost):
#: a drop half-way costs 50, several times the paper gains' whole tracking cost.
FAILURE_PENALTY = 100.0


def default_cost(summary: Summary, effort_weight: float = EFFORT_WEIGHT, horizon: float = 1.0):
    """:func:`tracking_cost` (mm) + ``effort_weight`` x effort per second, plus
    :data:`FAILURE_PENALTY` per unit of horizon lost to a failure."""
    lost = 1.0 - summary.duration_s / horizon
    effort_rate = jnp.sum(summary.effort) / jnp.maximum(summary.duration_s, 1e-9)
    return tracking_cost(summary) + effort_weight * effort_rate + FAILURE_PENALTY * lost


def _log_bounds(bounds, base, paths, dtype, who: str) -> dict:
    """``{path: (low, high)}`` gain bounds as log-space (low, high) arrays, checked."""
    out = {}
    for p, pair in (bounds or {}).items():
        if p not in paths:
            raise ValueError(f"{who}: bounds name {p}, which is not among the tuned paths")
        try:
            low, high = (np.broadcast_to(np.asarray(b, float), np.shape(get_path(base, p)))
                         for b in pair)
        except (TypeError, ValueError):
            raise ValueError(f"{who}: bounds[{p!r}] wants (low, high), each a number or an "
                             f"array of the gain's shape, got {pair!r}") from None
        value = np.asarray(get_path(base, p), float)
        if np.any(low <= 0) or np.any(high < low) or np.any(value < low) or np.any(value > high):
            raise ValueError(f"{who}: bounds[{p!r}] must satisfy 0 < low <= gain <= high, got "
                             f"low {low}, gain {value}, high {high}")
        out[p] = (jnp.log(jnp.asarray(low, dtype)), jnp.log(jnp.asarray(high, dtype)))
    return out


def _clip(theta: dict, log_bounds: dict) -> dict:
    return {p: (jnp.clip(v, *log_bounds[p]) if p in log_bounds else v) for p, v in theta.items()}


def _checked_paths(who: str, base: Scenario, paths) -> tuple:
    """The tuned paths as a tuple, after checking that each names a positive real gain."""
    validate(base)
    if isinstance(paths, str):
        raise ValueError(f"{who}: paths must be a list of dotted paths, got the string "
                         f"{paths!r}; write [{paths!r}]")
    paths = tuple(paths)
    if len(set(paths)) != len(paths):
        raise ValueError(f"{who}: a path is given twice in {list(paths)}")
    if not paths:
        raise ValueError(f"{who}: paths is empty; name at least one gain, e.g. "
                         "['controller.margin']")
    for p in paths:
        value = get_path(base, p)
        if not isinstance(value, (jax.Array, np.ndarray, float, int)) or isinstance(value, bool) \
                or not np.issubdtype(np.asarray(value).dtype, np.floating):
            raise ValueError(f"{who}: {p} is not a real-valued gain (it holds "
                             f"{type(value).__name__} {value!r:.40}); only array fields are "
                             f"tuned, static choices and sub-models are not")
        if np.any(np.asarray(value) <= 0):
            raise ValueError(f"{who}: {p} must be > 0 to be tuned in log space, got "
                             f"{np.asarray(value)}")
    return paths


def _check_descent(who: str, steps, learning_rate, optimizer) -> None:
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        raise ValueError(f"{who}: steps = {steps!r} is out of range: allowed int >= 1")
    if optimizer is None and not (np.isfinite(learning_rate) and learning_rate > 0):
        raise ValueError(f"{who}: learning_rate = {learning_rate!r} is out of range: allowed "
                         f"finite > 0")


def log_gains(sc: Scenario, paths) -> dict:
    """``{path: log(gain)}`` at ``paths``, in the scenario's precision (the inverse of
    :func:`with_log_gains`)."""
    dtype = jnp.result_type(sc.q0)
    return {p: jnp.log(jnp.asarray(get_path(sc, p), dtype)) for p in paths}


def with_log_gains(sc: Scenario, theta: dict) -> Scenario:
    """``sc`` with the gains exp(theta[path]) at each path."""
    for p, v in theta.items():
        sc = set_path(sc, p, jnp.exp(v))
    return sc


def _exact_start(history: dict, base: Scenario, theta: dict, theta0: dict) -> dict:
    """``history`` ({path: (K, R, ...)}) with the first entry of every run that started at
    the base gains set to the base values themselves (exp(log(g)) is g only to round-off:
    tuned.json would store 5 as 4.999999999999999)."""
    out = {}
    for p, h in history.items():
        h = np.array(h)
        start = np.asarray(theta[p])
        for r in range(h.shape[1]):
            if np.array_equal(start[r], np.asarray(theta0[p])):
                h[0, r] = np.asarray(get_path(base, p))
        out[p] = h
    return out


def _per_run(scales, u):
    """Multiply each run's slice of ``u`` (leading axis R) by ``scales`` (R,)."""
    return u * scales.reshape((-1,) + (1,) * (u.ndim - 1))


def _where_runs(mask, a, b):
    """Run by run (leading axis R), ``a`` where ``mask`` (R,) is set, else ``b``."""
    mask = jnp.asarray(mask)
    return jax.tree_util.tree_map(
        lambda x, y: jnp.where(mask.reshape((-1,) + (1,) * (jnp.ndim(x) - 1)), x, y), a, b)


def _descend(who: str, value_and_grad, theta: dict, *, steps: int, opt, scales, log_bounds: dict,
             progress, compiling: str, label: str = "cost", args=(), reject: float | None = None,
             value_fn=None, done=None):
    """R independent descents at once: ``theta`` holds R runs' log-gains (leading axis R),
    ``value_and_grad(theta, *args)`` maps them to ((R,) costs, gradients; ``args`` are data
    such as training conditions, passed as arguments so that they are not baked into the
    compiled program as constants). Compiles it once, then ``steps`` updates of ``opt``
    (vmapped over the runs, run r's update scaled by ``scales[r]``, its learning rate), each
    projected into ``log_bounds``.

    With ``reject`` (a fraction), an iterate whose cost exceeds the run's best so far by more
    than that fraction is rejected: the run goes back to its best iterate (and the gradient
    measured there), its optimiser state starts afresh and its step is halved. Nothing is
    evaluated twice, so the budget is the same. Returns ``(theta, costs (steps + 1, R), history
    {path: (steps + 1, R, ...)}, seconds, compile_seconds, trace)``; ``trace`` holds
    ``rejected`` (steps + 1, R) and ``scale`` (steps + 1, R), the step factor in force.

    With ``value_fn`` (``(theta of one run, *args of that run) -> cost``), ``opt`` is an optax
    line search (``GradientTransformationExtraArgs``): each run's update gets its value,
    gradient and ``value_fn``, and ``trace`` also holds ``linesearch`` (steps + 1, R), the
    cost evaluations the search made before each point (0 at the start). ``done(i,
    linesearch so far (i + 1, R))`` True ends the descent after point i (e.g. a spent budget)."""
    if progress:
        progress(compiling)
    t0 = time.perf_counter()
    value_and_grad = jax.jit(value_and_grad).lower(theta, *args).compile()
    compile_seconds = time.perf_counter() - t0
    if progress:
        progress(f"compiled in {compile_seconds:.1f} s")
    dtype = jnp.result_type(*jax.tree_util.tree_leaves(theta))
    scale = np.array(np.broadcast_to(np.asarray(scales, float), (len(next(iter(
        theta.values()))),)))

    @jax.jit
    def update(grad, state, theta, scales, value, *args):
        if value_fn is None:
            updates, state = jax.vmap(opt.update)(grad, state, theta)
        else:
            def one(g, st, th, v, *a):
                return opt.update(g, st, th, value=v, grad=g,
                                  value_fn=lambda x: value_fn(x, *a))

            updates, state = jax.vmap(one)(grad, state, theta, value, *args)
        updates = jax.tree_util.tree_map(lambda u: _per_run(scales, u), updates)
        return _clip(optax.apply_updates(theta, updates), log_bounds), state

    fresh = jax.vmap(opt.init)(theta)
    state = fresh
    costs, history, rejected, scale_log = [], {p: [] for p in theta}, [], []
    searched = [np.zeros(len(scale), int)]
    best = None
    t0 = time.perf_counter()
    for i in range(steps + 1):
        value, grad = value_and_grad(theta, *args)
        value = np.asarray(value)
        costs.append(value)
        for p in theta:
            history[p].append(np.exp(np.asarray(theta[p])))
        bad = np.zeros(value.shape, bool)
        if reject is not None:
            if best is None:
                best = (value.copy(), theta, grad)
            else:
                bad = value > best[0] + reject * np.abs(best[0])
                better = value < best[0]
                best = (np.where(better, value, best[0]), _where_runs(better, theta, best[1]),
                        _where_runs(better, grad, best[2]))
        rejected.append(bad)
        scale_log.append(scale.copy())
        if progress:
            elapsed = time.perf_counter() - t0
            left = elapsed / (i + 1) * (steps - i)
            text = (f"{value[0]:.5f}" if value.size == 1 else
                    f"best {value.min():.5f}, median {np.median(value):.5f}, worst "
                    f"{value.max():.5f} of {value.size} runs")
            note = f", {int(bad.sum())} rejected" if bad.any() else ""
            progress(f"step {i:3d}/{steps}: {label} {text}{note}  ({elapsed:.1f} s, about "
                     f"{left:.0f} s left)")
        if i == steps or (done is not None and done(i, np.stack(searched))):
            break
        if bad.any():  # back to the best iterate, afresh, with half the step
            theta = _where_runs(bad, best[1], theta)
            grad = _where_runs(bad, best[2], grad)
            state = _where_runs(bad, fresh, state)
            scale = np.where(bad, scale / 2, scale)
        finite = np.logical_and.reduce([np.all(np.isfinite(np.asarray(g)).reshape(len(value), -1),
                                               axis=1)
                                        for g in jax.tree_util.tree_leaves(grad)])
        if not finite.all():
            raise FloatingPointError(f"{who}: non-finite gradient at step {i} (run(s) "
                                     f"{np.flatnonzero(~finite).tolist()})")
        theta, state = update(grad, state, theta, jnp.asarray(scale, dtype),
                              jnp.asarray(value, dtype), *args)
        searched.append(np.zeros(len(scale), int) if value_fn is None else np.asarray(
            optax.tree_utils.tree_get(state, "num_linesearch_steps")))
    trace = {"rejected": np.stack(rejected), "scale": np.stack(scale_log)}
    if value_fn is not None:
        trace["linesearch"] = np.stack(searched)
    return (theta, np.stack(costs), {p: np.stack(v) for p, v in history.items()},
            time.perf_counter() - t0, compile_seconds, trace)


@dataclasses.dataclass
class TuneResult:
    """Outcome of :func:`tune`, :func:`tune_robust` or :func:`jaxbiman.studies.cmaes.tune_cma`: the
    tuned scenario, the history of cost and gains, and what it cost to get there."""

    scenario: Scenario
    cost: np.ndarray  # (K,) training cost at each recorded point (gradient: before each update
    #                   and after the last; CMA-ES: the initial gains, then best so far)
    params: dict  # path -> (K, ...) gain values at those points
    seconds: float  # wall time of the updates, s
    compile_seconds: float = 0.0  # wall time of compiling, s
    forward_steps: np.ndarray | None = None  # (K,) two-arm control steps simulated forward
    #                                          by each point, cumulative
    backward_steps: np.ndarray | None = None  # (K,) of those also run backward (gradients)
    method: str = "adam"
    trace: dict = dataclasses.field(default_factory=dict)  # method-specific (K,) series
    engine: str | None = None  # simulate engine the rollouts ran on ("reference" or "fast")
    #: where "auto" chose the engine: ``{engine: (compile_s, run_s)}`` that
    #: :func:`gradient_times` predicted for each (compare ``compile_seconds`` and ``seconds``)
    predicted: dict = dataclasses.field(default_factory=dict)

    def budget(self, backward_cost: float) -> np.ndarray:
        """(K,) cumulative cost in forward-step equivalents: forward + ``backward_cost`` x
        backward steps, where ``backward_cost`` is the measured time of a backward step over
        a forward one (the benchmark's gradient "x forward" minus 1)."""
        back = 0.0 if self.backward_steps is None else self.backward_steps
        return self.forward_steps + backward_cost * back

    def gains(self) -> dict:
        """``{path: tuned value as nested lists}``: JSON-able, loadable back with
        :meth:`Scenario.with_gains <jaxbiman.engine.scenarios.Scenario.with_gains>`."""
        return {p: np.asarray(get_path(self.scenario, p)).tolist() for p in self.params}


def tune(base: Scenario, paths, *, steps: int = 20, learning_rate: float = 0.05,
         cost: Callable | None = None, optimizer=None, progress=None,
         bounds: dict | None = None) -> TuneResult:
    """Minimise ``cost(evaluate(scenario))`` over the gains at ``paths`` by gradient descent.

    Args:
        base: starting scenario; its values at ``paths`` are the initial gains (must be > 0).
        paths: dotted paths of the leaves to tune.
        steps: optimiser updates.
        learning_rate: step size of the default ``optax.adam`` on log-gains.
        cost: ``Summary -> scalar``; default :func:`default_cost` over the base horizon.
        optimizer: an ``optax.GradientTransformation`` to use instead of Adam.
        progress: callable taking one line of text per update.
        bounds: optional ``{path: (low, high)}`` box for some gains (numbers or arrays of the
            gain's shape, 0 < low <= initial gain <= high); each update is projected into it.
    """
    paths = _checked_paths("tune", base, paths)
    _check_descent("tune", steps, learning_rate, optimizer)
    horizon = base.n_steps * float(base.control_dt)
    cost = cost or (lambda s: default_cost(s, horizon=horizon))
    theta = {p: v[None] for p, v in log_gains(base, paths).items()}  # one run
    log_bounds = _log_bounds(bounds, base, paths, jnp.result_type(base.q0), "tune")
    # One unbatched scenario: the reference engine is the faster one here, and its gradient
    # compiles several times faster than the fast kernels' (docs/PERFORMANCE.md).
    loss = lambda th: cost(evaluate(with_log_gains(base, th), engine="reference"))  # noqa: E731
    # optax.adam(lr) is scale_by_adam, then scale(-lr): the learning rate is the run's scale
    opt = optimizer or optax.chain(optax.scale_by_adam(), optax.scale(-1.0))
    start = theta
    theta, costs, history, seconds, compile_seconds, _ = _descend(
        "tune", jax.vmap(jax.value_and_grad(loss)), theta, steps=steps, opt=opt,
        scales=[1.0 if optimizer else learning_rate], log_bounds=log_bounds, progress=progress,
        compiling=f"compiling the gradient of the cost over {base.n_steps} control steps ...")
    done = base.n_steps * np.arange(1, steps + 2)
    history = _exact_start(history, base, start, log_gains(base, paths))
    theta = {p: v[0] for p, v in theta.items()}
    return TuneResult(with_log_gains(base, theta), costs[:, 0],
                      {p: v[:, 0] for p, v in history.items()}, seconds, compile_seconds,
                      forward_steps=done, backward_steps=done, engine="reference")


#: every positive gain of the controller, the paths :func:`sensitivity` differentiates by default.
GAINS = ("controller.kappa", "controller.margin",
         "controller.task.q_force", "controller.task.q_stiffness", "controller.task.q_damping",
         "controller.task.a", "controller.task.b",
         "controller.joint.q_force", "controller.joint.q_stiffness", "controller.joint.q_damping",
         "controller.joint.a", "controller.joint.b")


def _outputs(summary: Summary):
    """(mean RMS pose error over the hands, m; effort summed over the arms, N^2 m^2 s)."""
    return jnp.stack([jnp.mean(summary.rms_pose_error_m), jnp.sum(summary.effort)])


def positive_gains(base: Scenario, paths, who: str) -> list:
    """``paths`` less those of empty gains, each checked > 0 (derivatives are taken in log
    space); a ``ValueError`` names the gain, prefixed by ``who``."""
    paths = [p for p in paths if np.size(get_path(base, p)) > 0]
    for p in paths:
        if np.any(np.asarray(get_path(base, p)) <= 0):
            raise ValueError(f"{who}: {p} must be > 0 (derivatives are in log space), got "
                             f"{np.asarray(get_path(base, p))}")
    return paths


def sensitivity(base: Scenario, paths=GAINS, *, fd_step: float | None = 1e-4) -> list[dict]:
    """Sensitivity of the tracking error and the effort to every gain at ``base``.

    For each entry of each gain at ``paths`` (all > 0): d(RMS pose error, m; the mean of the
    hands' ``Summary.rms_pose_error_m``, whose meaning no gain changes)/d log(gain) and
    d(effort)/d log(gain), by reverse-mode autodiff through the whole rollout (reference
    engine), and, unless ``fd_step`` is None, the same by central finite differences in log
    space (step ``fd_step``), so each row carries its own check.

    Returns one dict per scalar gain: ``path``, ``index``, ``value``, ``d_error``,
    ``d_effort`` and, with finite differences, ``fd_error``, ``fd_effort``.
    """
    validate(base)
    paths = positive_gains(base, paths, "sensitivity")
    dtype = jnp.result_type(base.q0)
    theta = log_gains(base, paths)

    def outputs(th):
        return _outputs(evaluate(with_log_gains(base, th), engine="reference"))

    jac = jax.jit(jax.jacrev(outputs))(theta)  # {path: (2, *shape)}
    forward = jax.jit(outputs)
    rows = []
    for p in paths:
        values = np.asarray(get_path(base, p), float)
        for index in np.ndindex(values.shape):
            d = np.asarray(jac[p])[(slice(None),) + index]
            row = {"path": p, "index": list(index), "value": float(values[index]),
                   "d_error": float(d[0]), "d_effort": float(d[1])}
            if fd_step is not None:
                bump = jnp.zeros(values.shape, dtype).at[index].set(fd_step)
                up = {**theta, p: theta[p] + bump}
                down = {**theta, p: theta[p] - bump}
                fd = (np.asarray(forward(up)) - np.asarray(forward(down))) / (2 * fd_step)
                row.update(fd_error=float(fd[0]), fd_effort=float(fd[1]))
            rows.append(row)
    return rows


# --------------------------------------------------------------------------- robust tuning


def effort_rate(summary: Summary):
    """Effort per second of live time, both arms: sum(effort) / duration, N^2 m^2 / s."""
    return jnp.sum(summary.effort) / jnp.maximum(summary.duration_s, 1e-9)


#: log-units: width of the effort cap's barrier (:func:`robust_cost`): the barrier is 5 % of its
#: value at the cap 0.15 log-units (14 %) below it.
EFFORT_CAP_WIDTH = 0.05


def robust_cost(summary: Summary, sc: Scenario, *, effort_weight: float = EFFORT_WEIGHT,
                barrier_weight: float = 10.0, barrier_width: float = 0.01,
                effort_cap=None):
    """Cost of one rollout for tuning over many conditions: :func:`tracking_cost` (the pose
    error in mm, which no gain can redefine) + ``effort_weight`` x effort per second + smooth
    barriers on the limits + :data:`FAILURE_PENALTY` per unit of horizon lost to a failure.

    The barriers are softplus terms, ``barrier_weight * log(1 + exp((x / x_max - 1) /
    barrier_width))`` for the hand distance against 2r, the joint speed against
    ``limits.max_joint_speed`` and the hand error against ``limits.max_position_error``: small
    far from a limit, they grow smoothly as a run approaches it, so the gradient pushes away
    from a drop before it happens, and a run that still fails keeps a non-zero gradient. (The
    paper's hands start at 0.96 x 2r, so the hand-distance barrier never falls below ~0.18:
    a constant that moves no gradient, about 2 % of the paper gains' cost.)

    ``effort_cap`` (N^2 m^2 / s, a number or traced scalar) makes the effort a constraint as
    well as, or instead of, a weighted term: ``barrier_weight * log(1 + exp(log(rate / cap) /
    EFFORT_CAP_WIDTH))`` on the effort rate. Too stiff a gain set sets the arms oscillating
    long before anything fails (docs/TUNING.md): the effort rate grows 10-100x within a tenth
    of a log-unit; the cap puts a smooth wall in front of that onset.
    """
    horizon = sc.n_steps * sc.control_dt
    lost = 1.0 - summary.duration_s / horizon
    rate = effort_rate(summary)
    ratios = (summary.max_hand_distance_m / (2.0 * sc.ball.radius),
              summary.max_joint_speed / sc.limits.max_joint_speed,
              jnp.max(summary.max_position_error_m) / sc.limits.max_position_error)
    barrier = sum(jax.nn.softplus((r - 1.0) / barrier_width) for r in ratios)
    if effort_cap is not None:
        barrier += jax.nn.softplus(jnp.log(jnp.maximum(rate, 1e-30) / effort_cap)
                                   / EFFORT_CAP_WIDTH)
    return (tracking_cost(summary) + effort_weight * rate + barrier_weight * barrier
            + FAILURE_PENALTY * lost)


def batch_cost(costs, cvar: float | None = None):
    """Mean of a batch of per-rollout costs, or with ``cvar = alpha`` in (0, 1] the mean of the
    worst ceil(alpha B) of them (conditional value at risk)."""
    if cvar is None:
        return jnp.mean(costs)
    if not 0.0 < cvar <= 1.0:
        raise ValueError(f"cvar = {cvar!r} is out of range: allowed (0, 1]")
    k = max(1, int(np.ceil(cvar * costs.shape[0])))
    return jnp.mean(jax.lax.top_k(costs, k)[0])


def _with_conditions(batched: Scenario, base: Scenario, conditions: dict) -> Scenario:
    """``batched`` with its swept leaves set to ``conditions`` ({path: (B,) or (B, ...)}, may be
    traced), a scalar axis of a vector leaf scaling the base value as in ``batched_scenario``."""
    for p, v in conditions.items():
        leaf = get_path(base, p)
        v = jnp.asarray(v, jnp.result_type(leaf))
        if v.ndim == 1 and jnp.ndim(leaf) >= 1:
            v = v.reshape((-1,) + (1,) * jnp.ndim(leaf)) * leaf
        batched = set_path(batched, p, v)
    return batched


def _tile_members(sc: Scenario, in_axes, thetas: dict, b: int):
    """Scenario of P gain sets x B conditions (member m's condition k at row m B + k) from a
    batched scenario of B conditions and ``{path: (P, ...)}`` log-gains; with its in_axes."""
    n_pop = next(iter(thetas.values())).shape[0]
    is_none = lambda a: a is None  # noqa: E731
    sc = jax.tree_util.tree_map(
        lambda x, a: x if a is None else jnp.tile(x, (n_pop,) + (1,) * (x.ndim - 1)),
        sc, in_axes, is_leaf=is_none)
    for p, v in thetas.items():
        sc = set_path(sc, p, jnp.exp(jnp.repeat(v, b, axis=0)))
        in_axes = set_path(in_axes, p, 0)
    return sc, in_axes


class GradientCost(NamedTuple):
    """What one engine's batched robust-tuning gradient (``value_and_grad`` of
    :class:`RobustObjective`, 19 log-gains, ``jax.checkpoint`` per step) took, s: its compile,
    and one update of R rollouts of :data:`COST_STEPS` steps, ``fixed + per_rollout R``."""

    compile_s: float
    fixed_s: float
    per_rollout_s: float


#: control steps per rollout of the measured updates in :data:`GRADIENT_COSTS`
COST_STEPS = 4800
#: measured by ``python benchmarks/gradient_routes.py`` (benchmarks/gradient_routes.json: the
#: mean compile, and the least-squares line of the update's run time through R = 4, 16 and 64
#: rollouts; a 2-core machine, 2026-12-17/18). The fast engine's update is launch-bound (about
#: the same at 4 rollouts as at 16) and compiles several times longer; the reference's grows
#: with the batch. On another machine both scale alike, and what the choice needs is their
#: ratio; a program in the persistent compilation cache compiles in seconds, which the model
#: does not know (pass an engine explicitly then).
GRADIENT_COSTS = {"reference": GradientCost(49.7, 12.4, 2.39),
                  "fast": GradientCost(285.1, 27.0, 0.150)}


def gradient_times(evaluations: int, rollouts: int, n_steps: int) -> dict:
    """``{engine: (compile_s, run_s)}``: what a descent of ``evaluations`` value-and-gradient
    calls, each of ``rollouts`` rollouts (runs x conditions) of ``n_steps`` control steps,
    would take on each engine by :data:`GRADIENT_COSTS` (run time proportional to the steps)."""
    out = {}
    for engine, c in GRADIENT_COSTS.items():
        update = (c.fixed_s + c.per_rollout_s * rollouts) * n_steps / COST_STEPS
        out[engine] = (c.compile_s, evaluations * update)
    return out


def gradient_engine(engine: str, evaluations: int, rollouts: int, n_steps: int) -> str:
    """The engine whose batched gradient finishes a descent first: ``engine`` itself unless it
    is "auto", then the one whose compile plus ``evaluations`` updates (of ``rollouts`` x
    ``n_steps`` each) :func:`gradient_times` predicts shorter. Both engines give the same
    numbers (tests/test_kernels.py)."""
    if engine not in ENGINES:
        raise ValueError(f"engine = {engine!r} is not allowed: one of {ENGINES}")
    if engine != "auto":
        return engine
    times = gradient_times(evaluations, rollouts, n_steps)
    return min(times, key=lambda e: sum(times[e]))


@dataclasses.dataclass(frozen=True, eq=False)
class RobustObjective:
    """The training cost of robust tuning, as a function of the log-gains at ``paths``:
    :func:`batch_cost` (mean or CVaR) over the training conditions of :func:`robust_cost`.

    Gradient descent (:func:`tune_robust`, :func:`descend_runs`) and CMA-ES
    (:func:`jaxbiman.studies.cmaes.tune_cma`) minimise this same object, so their costs, budgets and
    held-out results compare directly. Calling it on ``{path: log-gain}`` gives the batch cost
    (jit, grad and vmap compose); :meth:`cost` takes the training conditions as an argument too
    (so many training draws share one compiled function) and :meth:`population` evaluates many
    gain sets as one batched call.
    """

    base: Scenario  # the scenario whose gains are tuned; its values are the initial gains
    paths: tuple  # dotted paths of the tuned gains (each > 0, tuned in log space)
    train: dict  # path -> (B,) values: the training conditions, one value per condition
    cvar: float | None = None  # None: mean over the batch; alpha: mean of the worst alpha B
    effort_weight: float = EFFORT_WEIGHT  # weight of the effort rate (per N^2 m^2), robust_cost
    bounds: dict | None = None  # {path: (low, high)} box for some gains, 0 < low <= gain
    engine: str = "auto"  # simulate.ENGINES; auto: gradient_engine() for descents, fast else
    checkpoint: bool | int = True  # jax.checkpoint per step; an int k: also per k steps
    effort_limit: float | None = None  # cap on each condition's effort rate, a multiple of
    #                                    the initial gains' on that condition (robust_cost)

    def __post_init__(self):
        who = "RobustObjective"
        paths = _checked_paths(who, self.base, self.paths)
        train = {k: np.atleast_1d(np.asarray(v, float)) for k, v in dict(self.train).items()}
        lengths = {k: len(v) for k, v in train.items()}
        if not train or len(set(lengths.values())) != 1:
            raise ValueError(f"{who}: train needs >= 1 path with the same number of values "
                             f"each, got {lengths}")
        if set(paths) & set(train):
            raise ValueError(f"{who}: {sorted(set(paths) & set(train))} is both tuned and a "
                             f"training condition")
        if self.cvar is not None and not 0.0 < self.cvar <= 1.0:
            raise ValueError(f"{who}: cvar = {self.cvar!r} is out of range: allowed (0, 1]")
        if self.engine not in ENGINES:
            raise ValueError(f"{who}: engine = {self.engine!r} is not allowed: one of {ENGINES}")
        if not (np.isfinite(self.effort_weight) and self.effort_weight >= 0):
            raise ValueError(f"{who}: effort_weight = {self.effort_weight!r} is out of range: "
                             f"allowed finite >= 0")
        if self.effort_limit is not None and not (np.isfinite(self.effort_limit)
                                                  and self.effort_limit > 0):
            raise ValueError(f"{who}: effort_limit = {self.effort_limit!r} is out of range: "
                             f"allowed None or finite > 0")
        from .sweep import batched_scenario

        batched, in_axes = batched_scenario(self.base, train)
        validate(batched, batched=True)
        dtype = jnp.result_type(self.base.q0)
        object.__setattr__(self, "paths", paths)
        object.__setattr__(self, "train", train)
        object.__setattr__(self, "_batched", (batched, in_axes))
        object.__setattr__(self, "log_bounds",
                           _log_bounds(self.bounds, self.base, paths, dtype, who))

    @property
    def conditions(self) -> int:
        """B, the number of training conditions."""
        return len(next(iter(self.train.values())))

    @property
    def steps_per_evaluation(self) -> int:
        """Two-arm control steps simulated by one evaluation of the cost: B x n_steps."""
        return self.conditions * self.base.n_steps

    def repeated_train(self, runs: int) -> dict:
        """The objective's own conditions for ``runs`` runs at once: ``{path: (runs, B)}``."""
        return {p: np.broadcast_to(v, (runs,) + v.shape) for p, v in self.train.items()}

    def theta0(self) -> dict:
        """The initial log-gains ``{path: log(value in base)}``."""
        return log_gains(self.base, self.paths)

    def clip(self, theta: dict) -> dict:
        """``theta`` projected into the bounds (log space); leaves may carry batch axes."""
        return _clip(theta, self.log_bounds)

    def scenario(self, theta: dict) -> Scenario:
        """The base scenario with the gains exp(theta)."""
        return with_log_gains(self.base, theta)

    def _training(self, train):
        batched, in_axes = self._batched
        if train is None:
            return batched, in_axes
        if set(train) != set(self.train):
            raise ValueError(f"RobustObjective: train names {sorted(train)}, the objective's "
                             f"conditions are {sorted(self.train)}")
        return _with_conditions(batched, self.base, train), in_axes

    def _rollout_cost(self, sc: Scenario, cap=None):
        s = evaluate(sc, engine=self.engine, checkpoint=self.checkpoint)
        return robust_cost(s, sc, effort_weight=self.effort_weight, effort_cap=cap)

    def effort_caps(self, train: dict | None = None):
        """(B,) the effort-rate cap of each training condition, N^2 m^2 / s: ``effort_limit``
        x the initial gains' effort rate there (a forward batch on ``train``, default the
        objective's own conditions; leading run axes of ``train`` carry through). None when
        the objective has no ``effort_limit``."""
        if self.effort_limit is None:
            return None
        if train is not None and np.ndim(next(iter(train.values()))) > 1:
            return jax.vmap(self.effort_caps)(train)
        batched, in_axes = self._training(train)
        rates = jax.vmap(lambda sc: effort_rate(evaluate(sc, engine=self.engine)),
                         in_axes=(in_axes,))(batched)
        return self.effort_limit * jax.lax.stop_gradient(rates)

    def _caps(self, train, caps):
        if self.effort_limit is None or caps is not None:
            return caps
        if train is None:  # the objective's own conditions: computed once, kept
            if "_own_caps" not in self.__dict__:
                with jax.ensure_compile_time_eval():  # concrete even inside a trace
                    object.__setattr__(self, "_own_caps",
                                       np.asarray(jax.jit(self.effort_caps)()))
            return self.__dict__["_own_caps"]
        return self.effort_caps(train)

    def cost(self, theta: dict, train: dict | None = None, caps=None):
        """The batch cost at the log-gains ``theta`` on the training conditions ``train``
        (``{path: (B,) values}`` on the objective's paths, may be traced; default its own),
        with ``caps`` ((B,) from :meth:`effort_caps`; computed when needed and not given)."""
        caps = self._caps(train, caps)
        batched, in_axes = self._training(train)
        costs = jax.vmap(self._rollout_cost, in_axes=(in_axes, 0 if caps is not None else None)
                         )(with_log_gains(batched, theta), caps)
        return batch_cost(costs, self.cvar)

    def summaries(self, theta: dict, train: dict | None = None) -> Summary:
        """The (B,)-batched :class:`~jaxbiman.models.metrics.Summary` of the rollouts at the
        log-gains ``theta`` on the training conditions (``train`` as for :meth:`cost`)."""
        batched, in_axes = self._training(train)
        return jax.vmap(lambda sc: evaluate(sc, engine=self.engine, checkpoint=self.checkpoint),
                        in_axes=(in_axes,))(with_log_gains(batched, theta))

    def __call__(self, theta: dict):
        """The batch cost at the log-gains ``theta`` (a scalar)."""
        return self.cost(theta)

    def population(self, thetas: dict, train: dict | None = None, caps=None):
        """(P,) batch costs of P gain sets ``{path: (P, ...) log-gains}`` (on ``train`` with
        ``caps``, as for :meth:`cost`), as one vmapped call over the P x B rollouts."""
        caps = self._caps(train, caps)
        batched, in_axes = self._training(train)
        n_pop = next(iter(thetas.values())).shape[0]
        sc, axes = _tile_members(batched, in_axes, thetas, self.conditions)
        tiled = None if caps is None else jnp.tile(caps, n_pop)
        costs = jax.vmap(self._rollout_cost, in_axes=(axes, None if caps is None else 0))(
            sc, tiled).reshape(n_pop, -1)
        return jax.vmap(lambda c: batch_cost(c, self.cvar))(costs)


def tune_robust(base: Scenario, paths, train: dict, *, steps: int = 20,
                learning_rate: float = 0.05, cvar: float | None = None,
                effort_weight: float = EFFORT_WEIGHT, optimizer=None, progress=None,
                bounds: dict | None = None, engine: str = "auto") -> TuneResult:
    """Tune the gains at ``paths`` over a batch of conditions by gradient descent.

    Args:
        base: starting scenario; its values at ``paths`` are the initial gains (> 0).
        paths: dotted paths of the gains, tuned in log space.
        train: the training conditions, ``{path: (B,) values}`` (e.g. from
            :func:`jaxbiman.studies.sweep.sample`), one value per condition.
        steps, progress: as for :func:`tune`.
        learning_rate: peak step of the default optimiser: gradient clipping to norm 1, then
            Adam with a cosine decay to a tenth of it over ``steps``.
        optimizer: an ``optax.GradientTransformation`` to use instead.
        cvar: None (mean over the batch) or alpha for the mean of the worst alpha-fraction.
        effort_weight: weight of the effort rate in :func:`robust_cost`.
        bounds: optional box for some gains, as for :func:`tune`.
        engine: simulate engine of the rollouts (the same numbers either way): "auto" takes
            the fast engine's gradient where it pays for its longer compile over the
            ``steps`` updates (:func:`gradient_engine`), else the reference.

    The batch runs under ``vmap`` inside one ``value_and_grad`` with ``jax.checkpoint`` on the
    scan body, so memory stays bounded on long horizons (:class:`RobustObjective`).
    ``TuneResult.cost`` is the batch cost before each update and after the last.
    """
    _check_descent("tune_robust", steps, learning_rate, optimizer)
    objective = RobustObjective(base, paths, train, cvar=cvar, effort_weight=effort_weight,
                                bounds=bounds, engine=engine)
    return descend(objective, steps=steps, learning_rate=learning_rate, optimizer=optimizer,
                   progress=progress)


def descend(objective: RobustObjective, *, steps: int = 20, learning_rate: float = 0.05,
            optimizer=None, progress=None) -> TuneResult:
    """Gradient descent on a :class:`RobustObjective` (what :func:`tune_robust` runs): one
    run of :func:`descend_runs` from the initial gains on the objective's conditions."""
    _check_descent("descend", steps, learning_rate, optimizer)
    return descend_runs(objective, steps=steps, learning_rates=[learning_rate],
                        optimizer=optimizer, progress=progress)[0]


def descend_runs(objective: RobustObjective, *, steps: int = 20, learning_rates=(0.05,),
                 starts: dict | None = None, trains: dict | None = None, optimizer=None,
                 reject: float | None = None, linesearch: str | None = None,
                 linesearch_steps: int = 8, budget: float | None = None,
                 backward_cost: float = 0.0, progress=None) -> list[TuneResult]:
    """R gradient descents on ``objective`` at once, as one batched ``value_and_grad``: run r
    starts from ``starts`` (``{path: (R, ...)}`` log-gains; default the initial gains), trains
    on ``trains`` (``{path: (R, B)}`` on the objective's condition paths; default its own
    conditions) and steps with ``learning_rates[r]`` (the peak of the default schedule: clip
    to global norm 1 per run, then Adam on a cosine decay to a tenth over ``steps``; with
    ``optimizer``, a factor on its updates). The runs are independent (each has its own Adam
    state and gradient clip); batching them only shares the compiled function and the
    vectorised rollouts. ``reject`` (a fraction, e.g. 0.1): an iterate more than that much
    costlier than the run's best is rejected, and the run restarts from its best iterate with
    half the step (the landscape has steep walls where the arms start to oscillate; see
    ``_descend``). Returns one :class:`TuneResult` per run; its ``scenario`` has the
    best iterate's gains (the lowest training cost measured on the way, as CMA-ES keeps its best
    candidate: no extra evaluation), its ``cost`` the cost of every iterate.

    ``linesearch`` (one of :data:`LINESEARCHES`) replaces the schedule by a line search
    along each update, at most ``linesearch_steps`` cost evaluations per update, each counted
    in the run's budget: "backtracking", Adam's direction with optax's backtracking (Armijo)
    search from at most the run's learning rate (a non-finite cost counts as a failed trial);
    "lbfgs", optax's L-BFGS with its zoom (strong Wolfe) search, each trial a value and a
    gradient. Both need the runs to share one learning rate. With ``budget`` (forward-step
    equivalents, a backward step priced ``backward_cost``) the descent ends early once no
    run can afford another evaluation."""
    rates = np.atleast_1d(np.asarray(learning_rates, float))
    for lr in rates:
        _check_descent("descend_runs", steps, float(lr), optimizer)
    n_runs = len(rates)
    theta = starts if starts is not None else {
        p: jnp.broadcast_to(v, (n_runs,) + v.shape) for p, v in objective.theta0().items()}
    theta = objective.clip({p: jnp.asarray(v) for p, v in theta.items()})
    trains = trains if trains is not None else objective.repeated_train(n_runs)
    shapes = {p: np.shape(v)[0] for p, v in {**theta, **trains}.items()}
    if set(shapes.values()) != {n_runs}:
        raise ValueError(f"descend_runs: {n_runs} learning rate(s), but the runs' leading axes "
                         f"are {shapes}")
    dtype = jnp.result_type(objective.base.q0)
    trains = {p: jnp.asarray(v, dtype) for p, v in trains.items()}
    caps = None if objective.effort_limit is None else jax.jit(objective.effort_caps)(trains)
    schedule = optax.cosine_decay_schedule(1.0, max(steps, 1), alpha=0.1)
    opt = optimizer or optax.chain(optax.clip_by_global_norm(1.0), optax.scale_by_adam(),
                                   optax.scale_by_schedule(schedule), optax.scale(-1.0))
    scales = rates
    if linesearch is not None:
        if linesearch not in LINESEARCHES:
            raise ValueError(f"descend_runs: linesearch = {linesearch!r} is not allowed: one "
                             f"of {LINESEARCHES}")
        if optimizer is not None or reject is not None or len(set(rates.tolist())) != 1:
            raise ValueError("descend_runs: a linesearch sets its own optimizer and steps: "
                             "give neither optimizer nor reject, and one learning rate")
        opt = _linesearch_optimizer(linesearch, float(rates[0]), linesearch_steps)
        scales = np.ones_like(rates)
    work = (steps + 1, n_runs * objective.conditions, objective.base.n_steps)
    engine = gradient_engine(objective.engine, *work)
    predicted = gradient_times(*work) if objective.engine == "auto" else {}
    if predicted and progress:
        progress(f"engine {engine}: predicted compile + run " + ", ".join(
            f"{e} {c:.0f} + {r:.0f} s" for e, (c, r) in predicted.items())
            + " (tuning.GRADIENT_COSTS)")
    if engine != objective.engine:
        objective = dataclasses.replace(objective, engine=engine)
    grad_fn = jax.value_and_grad(objective.cost)
    per = objective.steps_per_evaluation

    def cumulative(searched):  # (K, R) forward and backward steps by each point
        evaluations = np.arange(1, len(searched) + 1)[:, None]
        total = np.cumsum(searched, axis=0)
        searched_backward = total if linesearch == "lbfgs" else np.zeros_like(total)
        return per * (evaluations + total), per * (evaluations + searched_backward)

    def spent(i, searched):
        if budget is None:
            return False
        forward, backward = cumulative(searched)
        return bool(np.all(forward[-1] + backward_cost * backward[-1]
                           + per * (1.0 + backward_cost) > budget))

    start = theta
    theta, costs, history, seconds, compile_seconds, trace = _descend(
        "tune_robust", jax.vmap(grad_fn), theta, args=(trains, caps), steps=steps, opt=opt,
        scales=scales, log_bounds=objective.log_bounds, progress=progress, reject=reject,
        value_fn=None if linesearch is None else objective.cost, done=spent,
        compiling=f"compiling the batched gradient ({n_runs} run(s) x {objective.conditions} "
                  f"conditions x {objective.base.n_steps} steps, {engine} engine) ...",
        label="batch cost")
    forward, backward = cumulative(trace.get("linesearch", np.zeros((len(costs), n_runs), int)))
    history = _exact_start(history, objective.base, start, objective.theta0())
    best = np.argmin(costs, axis=0)  # (R,) the best iterate of each run
    method = {None: "adam", "backtracking": "adam+backtracking", "lbfgs": "lbfgs"}[linesearch]
    method = "adam+reject" if reject is not None else method
    return [TuneResult(objective.base.with_gains({p: v[best[r], r].tolist()
                                                  for p, v in history.items()}), costs[:, r],
                       {p: v[:, r] for p, v in history.items()}, seconds / n_runs,
                       compile_seconds, forward_steps=forward[:, r],
                       backward_steps=backward[:, r], method=method,
                       trace={"learning_rate": trace["scale"][:, r],
                              "rejected": trace["rejected"][:, r],
                              **({"linesearch": trace["linesearch"][:, r]}
                                 if "linesearch" in trace else {})}, engine=engine,
                       predicted=predicted)
            for r in range(n_runs)]


#: the line searches of :func:`descend_runs`.
LINESEARCHES = ("backtracking", "lbfgs")


def _linesearch_optimizer(kind: str, learning_rate: float, max_steps: int):
    """The optax transformation of a :func:`descend_runs` line search (its updates are the
    step to take: the search has scaled them)."""
    if kind == "backtracking":
        return optax.chain(optax.clip_by_global_norm(1.0), optax.scale_by_adam(),
                           optax.scale(-1.0), optax.scale_by_backtracking_linesearch(
                               max_backtracking_steps=max_steps,
                               max_learning_rate=learning_rate, decrease_factor=0.5,
                               increase_factor=1.5))
    return optax.lbfgs(memory_size=10, linesearch=optax.scale_by_zoom_linesearch(
        max_linesearch_steps=max_steps, max_learning_rate=learning_rate))


#: the columns of :func:`heldout_table`'s rows besides the counts (all over completed runs).
HELDOUT_COLUMNS = ("mean_error_mm", "worst_error_mm", "mean_position_mm", "worst_position_mm",
                   "mean_orientation_mrad", "mean_eps_x", "mean_effort")


def heldout_row(s: Summary) -> dict:
    """One :func:`heldout_table` row from a batch of N summaries (fields with a leading N
    axis): success rate, and over the completed runs the mean and worst RMS pose error (mm,
    the tuning error), RMS position error (mm), mean RMS orientation error (mrad), mean RMS
    ||eps_x|| (kappa-dependent, for reference) and mean effort (N^2 m^2 s), each averaged over
    the hands (effort summed over the arms)."""
    ok = np.asarray(s.completed, bool)
    columns = {"error_mm": 1e3 * np.asarray(s.rms_pose_error_m).mean(axis=1),
               "position_mm": 1e3 * np.asarray(s.rms_position_error_m).mean(axis=1),
               "orientation_mrad": 1e3 * np.asarray(s.rms_orientation_error_rad).mean(axis=1),
               "eps_x": np.asarray(s.rms_tracking_error).mean(axis=1),
               "effort": np.asarray(s.effort).sum(axis=1)}
    row = {"conditions": int(ok.size), "success_rate": float(ok.mean())}
    for name, values in columns.items():
        row[f"mean_{name}"] = float(values[ok].mean()) if ok.any() else None
        if name in ("error_mm", "position_mm"):
            row[f"worst_{name}"] = float(values[ok].max()) if ok.any() else None
    return row


def heldout_table(scenarios: dict, conditions: dict, *, engine: str = "fast") -> dict:
    """Compare scenarios (e.g. ``{"paper gains": sc0, "tuned": result.scenario}``, all of one
    structure) on the same held-out conditions ``{path: (N,) values}``: one vmapped call over
    every scenario and condition; per scenario a :func:`heldout_row`."""
    from .sweep import batched_scenario

    labels = list(scenarios)
    for sc in scenarios.values():
        validate(sc)
    first, cond_axes = batched_scenario(scenarios[labels[0]], conditions)
    validate(first, batched=True)
    stacked = jax.tree_util.tree_map(lambda *xs: jnp.stack([jnp.asarray(x) for x in xs]),
                                     *scenarios.values())

    def on_conditions(sc, values):
        batched = _with_conditions(sc, sc, values)
        return jax.vmap(lambda c: evaluate(c, engine=engine), in_axes=(cond_axes,))(batched)

    values = {p: jnp.asarray(v) for p, v in conditions.items()}  # data, not baked constants
    run, _ = executables.compiled(jax.vmap(on_conditions, in_axes=(0, None)), (stacked, values),
                                  ("heldout", engine, executables.axes_key(cond_axes)))
    summaries = run(stacked, values)
    return {label: heldout_row(jax.tree_util.tree_map(lambda x, i=i: x[i], summaries))
            for i, label in enumerate(labels)}
