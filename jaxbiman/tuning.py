"""Gain tuning by gradient descent: ``jax.grad`` through the whole rollout, ``optax`` updates.

The tuned gains (any leaves named by dotted paths, e.g. ``controller.task.q_stiffness`` or
``controller.margin``) are optimised in log space, so they stay positive, against a cost built
from the rollout's :class:`~jaxbiman.metrics.Summary`.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
import optax

from .metrics import Summary
from .scenarios import Scenario, get_path, set_path, validate
from .simulate import evaluate

__all__ = ["default_cost", "TuneResult", "tune", "sensitivity", "GAINS", "robust_cost",
           "batch_cost", "RobustObjective", "tune_robust", "descend", "heldout_table"]


def default_cost(summary: Summary, effort_weight: float = 1e-6, horizon: float = 1.0):
    """Mean RMS ||eps_x|| of both hands + ``effort_weight`` x effort per second, plus a penalty
    of 10 per unit of horizon lost to a failure (a failed run stops accumulating cost)."""
    lost = 1.0 - summary.duration_s / horizon
    effort_rate = jnp.sum(summary.effort) / jnp.maximum(summary.duration_s, 1e-9)
    return jnp.mean(summary.rms_tracking_error) + effort_weight * effort_rate + 10.0 * lost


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


def _log_gains(sc: Scenario, paths) -> dict:
    """``{path: log(gain)}`` at ``paths``, in the scenario's precision (the inverse of
    :func:`_with_gains`)."""
    dtype = jnp.result_type(sc.q0)
    return {p: jnp.log(jnp.asarray(get_path(sc, p), dtype)) for p in paths}


def _with_gains(sc: Scenario, theta: dict) -> Scenario:
    """``sc`` with the gains exp(theta[path]) at each path."""
    for p, v in theta.items():
        sc = set_path(sc, p, jnp.exp(v))
    return sc


def _descend(who: str, loss, theta: dict, *, steps: int, opt, log_bounds: dict, progress,
             compiling: str, label: str = "cost"):
    """Compile ``value_and_grad(loss)`` once, then ``steps`` updates of ``opt`` on the
    log-gains ``theta``, each projected into ``log_bounds``. Returns ``(theta, costs,
    history, seconds, compile_seconds)``; costs and history have ``steps + 1`` entries."""
    if progress:
        progress(compiling)
    t0 = time.perf_counter()
    value_and_grad = jax.jit(jax.value_and_grad(loss)).lower(theta).compile()
    compile_seconds = time.perf_counter() - t0
    if progress:
        progress(f"compiled in {compile_seconds:.1f} s")
    state = opt.init(theta)
    costs, history = [], {p: [] for p in theta}
    t0 = time.perf_counter()
    for i in range(steps + 1):
        value, grad = value_and_grad(theta)
        costs.append(float(value))
        for p in theta:
            history[p].append(np.exp(np.asarray(theta[p])))
        if progress:
            elapsed = time.perf_counter() - t0
            left = elapsed / (i + 1) * (steps - i)
            progress(f"step {i:3d}/{steps}: {label} {float(value):.5f}  "
                     f"({elapsed:.1f} s, about {left:.0f} s left)")
        if i == steps:
            break
        if not all(bool(jnp.all(jnp.isfinite(g))) for g in jax.tree_util.tree_leaves(grad)):
            raise FloatingPointError(f"{who}: non-finite gradient at step {i}")
        updates, state = opt.update(grad, state, theta)
        theta = _clip(optax.apply_updates(theta, updates), log_bounds)
    return (theta, np.asarray(costs), {p: np.stack(v) for p, v in history.items()},
            time.perf_counter() - t0, compile_seconds)


@dataclasses.dataclass
class TuneResult:
    """Outcome of :func:`tune`, :func:`tune_robust` or :func:`jaxbiman.cmaes.tune_cma`: the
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

    def budget(self, backward_cost: float) -> np.ndarray:
        """(K,) cumulative cost in forward-step equivalents: forward + ``backward_cost`` x
        backward steps, where ``backward_cost`` is the measured time of a backward step over
        a forward one (the benchmark's gradient "x forward" minus 1)."""
        back = 0.0 if self.backward_steps is None else self.backward_steps
        return self.forward_steps + backward_cost * back

    def gains(self) -> dict:
        """``{path: tuned value as nested lists}``: JSON-able, loadable back with
        :meth:`Scenario.with_gains <jaxbiman.scenarios.Scenario.with_gains>`."""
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
    theta = _log_gains(base, paths)
    log_bounds = _log_bounds(bounds, base, paths, jnp.result_type(base.q0), "tune")
    # One unbatched scenario: the reference engine is the faster one here, and its gradient
    # compiles in ~11 s (the fast kernels' takes ~1.5 min; README, Performance).
    theta, costs, history, seconds, compile_seconds = _descend(
        "tune", lambda th: cost(evaluate(_with_gains(base, th), engine="reference")), theta,
        steps=steps, opt=optimizer or optax.adam(learning_rate), log_bounds=log_bounds,
        progress=progress,
        compiling=f"compiling the gradient of the cost over {base.n_steps} control steps ...")
    done = base.n_steps * np.arange(1, steps + 2)
    return TuneResult(_with_gains(base, theta), costs, history, seconds, compile_seconds,
                      forward_steps=done, backward_steps=done)


#: every positive gain of the controller, the paths :func:`sensitivity` differentiates by default.
GAINS = ("controller.kappa", "controller.margin",
         "controller.task.q_force", "controller.task.q_stiffness", "controller.task.q_damping",
         "controller.task.a", "controller.task.b",
         "controller.joint.q_force", "controller.joint.q_stiffness", "controller.joint.q_damping",
         "controller.joint.a", "controller.joint.b")


def _outputs(summary: Summary):
    """(mean RMS ||eps_x|| over the hands, effort summed over the arms)."""
    return jnp.stack([jnp.mean(summary.rms_tracking_error), jnp.sum(summary.effort)])


def sensitivity(base: Scenario, paths=GAINS, *, fd_step: float | None = 1e-4) -> list[dict]:
    """Sensitivity of the tracking error and the effort to every gain at ``base``.

    For each entry of each gain at ``paths`` (all > 0): d(RMS ||eps_x||)/d log(gain) and
    d(effort)/d log(gain), by reverse-mode autodiff through the whole rollout (reference
    engine), and, unless ``fd_step`` is None, the same by central finite differences in log
    space (step ``fd_step``), so each row carries its own check.

    Returns one dict per scalar gain: ``path``, ``index``, ``value``, ``d_rms``, ``d_effort``
    and, with finite differences, ``fd_rms``, ``fd_effort``.
    """
    validate(base)
    paths = [p for p in paths if np.size(get_path(base, p)) > 0]
    for p in paths:
        if np.any(np.asarray(get_path(base, p)) <= 0):
            raise ValueError(f"sensitivity: {p} must be > 0 (derivatives are in log space), got "
                             f"{np.asarray(get_path(base, p))}")
    dtype = jnp.result_type(base.q0)
    theta = _log_gains(base, paths)

    def outputs(th):
        return _outputs(evaluate(_with_gains(base, th), engine="reference"))

    jac = jax.jit(jax.jacrev(outputs))(theta)  # {path: (2, *shape)}
    forward = jax.jit(outputs)
    rows = []
    for p in paths:
        values = np.asarray(get_path(base, p), float)
        for index in np.ndindex(values.shape):
            d = np.asarray(jac[p])[(slice(None),) + index]
            row = {"path": p, "index": list(index), "value": float(values[index]),
                   "d_rms": float(d[0]), "d_effort": float(d[1])}
            if fd_step is not None:
                bump = jnp.zeros(values.shape, dtype).at[index].set(fd_step)
                up = {**theta, p: theta[p] + bump}
                down = {**theta, p: theta[p] - bump}
                fd = (np.asarray(forward(up)) - np.asarray(forward(down))) / (2 * fd_step)
                row.update(fd_rms=float(fd[0]), fd_effort=float(fd[1]))
            rows.append(row)
    return rows


# --------------------------------------------------------------------------- robust tuning


def robust_cost(summary: Summary, sc: Scenario, *, effort_weight: float = 1e-6,
                barrier_weight: float = 1.0, barrier_width: float = 0.01):
    """Cost of one rollout for tuning over many conditions: mean RMS ||eps_x|| of the hands +
    ``effort_weight`` x effort per second + smooth barriers on the limits + 10 per unit of
    horizon lost to a failure.

    The barriers are softplus terms, ``barrier_weight * log(1 + exp((x / x_max - 1) /
    barrier_width))`` for the hand distance against 2r, the joint speed against
    ``limits.max_joint_speed`` and the hand error against ``limits.max_position_error``: small
    far from a limit, they grow smoothly as a run approaches it, so the gradient pushes away
    from a drop before it happens, and a run that still fails keeps a non-zero gradient.
    """
    horizon = sc.n_steps * sc.control_dt
    lost = 1.0 - summary.duration_s / horizon
    effort_rate = jnp.sum(summary.effort) / jnp.maximum(summary.duration_s, 1e-9)
    ratios = (summary.max_hand_distance_m / (2.0 * sc.ball.radius),
              summary.max_joint_speed / sc.limits.max_joint_speed,
              jnp.max(summary.max_position_error_m) / sc.limits.max_position_error)
    barrier = sum(jax.nn.softplus((r - 1.0) / barrier_width) for r in ratios)
    return (jnp.mean(summary.rms_tracking_error) + effort_weight * effort_rate
            + barrier_weight * barrier + 10.0 * lost)


def batch_cost(costs, cvar: float | None = None):
    """Mean of a batch of per-rollout costs, or with ``cvar = alpha`` in (0, 1] the mean of the
    worst ceil(alpha B) of them (conditional value at risk)."""
    if cvar is None:
        return jnp.mean(costs)
    if not 0.0 < cvar <= 1.0:
        raise ValueError(f"cvar = {cvar!r} is out of range: allowed (0, 1]")
    k = max(1, int(np.ceil(cvar * costs.shape[0])))
    return jnp.mean(jax.lax.top_k(costs, k)[0])


@dataclasses.dataclass(frozen=True, eq=False)
class RobustObjective:
    """The training cost of robust tuning, as a function of the log-gains at ``paths``:
    :func:`batch_cost` (mean or CVaR) over the training conditions of :func:`robust_cost`.

    Gradient descent (:func:`tune_robust`) and CMA-ES (:func:`jaxbiman.cmaes.tune_cma`)
    minimise this same object, so their costs, budgets and held-out results compare directly.
    Calling it on ``{path: log-gain}`` gives the batch cost (jit, grad and vmap compose);
    :meth:`population` evaluates many gain sets as one batched call.
    """

    base: Scenario  # the scenario whose gains are tuned; its values are the initial gains
    paths: tuple  # dotted paths of the tuned gains (each > 0, tuned in log space)
    train: dict  # path -> (B,) values: the training conditions, one value per condition
    cvar: float | None = None  # None: mean over the batch; alpha: mean of the worst alpha B
    effort_weight: float = 1e-6  # weight of the effort rate (1 / (N^2 m^2)) in robust_cost
    bounds: dict | None = None  # {path: (low, high)} box for some gains, 0 < low <= gain
    engine: str = "reference"  # simulate.ENGINES: the reference compiles its gradient fast
    checkpoint: bool = True  # jax.checkpoint on the scan body: memory flat in the horizon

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
        if not (np.isfinite(self.effort_weight) and self.effort_weight >= 0):
            raise ValueError(f"{who}: effort_weight = {self.effort_weight!r} is out of range: "
                             f"allowed finite >= 0")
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

    def theta0(self) -> dict:
        """The initial log-gains ``{path: log(value in base)}``."""
        return _log_gains(self.base, self.paths)

    def clip(self, theta: dict) -> dict:
        """``theta`` projected into the bounds (log space); leaves may carry batch axes."""
        return _clip(theta, self.log_bounds)

    def scenario(self, theta: dict) -> Scenario:
        """The base scenario with the gains exp(theta)."""
        return _with_gains(self.base, theta)

    def _rollout_cost(self, sc: Scenario):
        s = evaluate(sc, engine=self.engine, checkpoint=self.checkpoint)
        return robust_cost(s, sc, effort_weight=self.effort_weight)

    def __call__(self, theta: dict):
        """The batch cost at the log-gains ``theta`` (a scalar)."""
        batched, in_axes = self._batched
        costs = jax.vmap(self._rollout_cost, in_axes=(in_axes,))(_with_gains(batched, theta))
        return batch_cost(costs, self.cvar)

    def population(self, thetas: dict):
        """(P,) batch costs of P gain sets ``{path: (P, ...) log-gains}``, as one vmapped call
        over the P x B rollouts."""
        batched, in_axes = self._batched
        n_pop = next(iter(thetas.values())).shape[0]
        b = self.conditions
        is_none = lambda a: a is None  # noqa: E731
        sc = jax.tree_util.tree_map(  # condition k of member m at row m B + k
            lambda x, a: x if a is None else jnp.tile(x, (n_pop,) + (1,) * (x.ndim - 1)),
            batched, in_axes, is_leaf=is_none)
        axes = in_axes
        for p, v in thetas.items():
            sc = set_path(sc, p, jnp.exp(jnp.repeat(v, b, axis=0)))
            axes = set_path(axes, p, 0)
        costs = jax.vmap(self._rollout_cost, in_axes=(axes,))(sc).reshape(n_pop, b)
        return jax.vmap(lambda c: batch_cost(c, self.cvar))(costs)


def tune_robust(base: Scenario, paths, train: dict, *, steps: int = 20,
                learning_rate: float = 0.05, cvar: float | None = None,
                effort_weight: float = 1e-6, optimizer=None, progress=None,
                bounds: dict | None = None, engine: str = "reference") -> TuneResult:
    """Tune the gains at ``paths`` over a batch of conditions by gradient descent.

    Args:
        base: starting scenario; its values at ``paths`` are the initial gains (> 0).
        paths: dotted paths of the gains, tuned in log space.
        train: the training conditions, ``{path: (B,) values}`` (e.g. from
            :func:`jaxbiman.sweep.sample`), one value per condition.
        steps, progress: as for :func:`tune`.
        learning_rate: peak step of the default optimiser: gradient clipping to norm 1, then
            Adam with a cosine decay to a tenth of it over ``steps``.
        optimizer: an ``optax.GradientTransformation`` to use instead.
        cvar: None (mean over the batch) or alpha for the mean of the worst alpha-fraction.
        effort_weight: weight of the effort rate in :func:`robust_cost`.
        bounds: optional box for some gains, as for :func:`tune`.
        engine: simulate engine of the rollouts (same numbers; the fast one runs an update 4x
            faster at 64 conditions, 1.4x at 16, but compiles its gradient in about 1.5 min
            instead of 13 s).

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
    """Gradient descent on a :class:`RobustObjective` (what :func:`tune_robust` runs)."""
    _check_descent("descend", steps, learning_rate, optimizer)
    schedule = optax.cosine_decay_schedule(learning_rate, max(steps, 1), alpha=0.1)
    opt = optimizer or optax.chain(optax.clip_by_global_norm(1.0), optax.adam(schedule))
    theta, costs, history, seconds, compile_seconds = _descend(
        "tune_robust", objective, objective.theta0(), steps=steps,
        log_bounds=objective.log_bounds, progress=progress, opt=opt,
        compiling=f"compiling the batched gradient ({objective.conditions} conditions x "
                  f"{objective.base.n_steps} steps) ...", label="batch cost")
    done = objective.steps_per_evaluation * np.arange(1, steps + 2)
    return TuneResult(objective.scenario(theta), costs, history, seconds, compile_seconds,
                      forward_steps=done, backward_steps=done)


def heldout_table(scenarios: dict, conditions: dict, *, engine: str = "reference") -> dict:
    """Compare scenarios (e.g. ``{"paper gains": sc0, "tuned": result.scenario}``) on the
    same held-out conditions ``{path: (N,) values}``: per scenario the success rate, the mean
    and worst RMS ||eps_x|| over the completed runs and their mean effort (N^2 m^2 s)."""
    from .sweep import run_sweep

    table = {}
    for label, sc in scenarios.items():
        r = run_sweep(sc, conditions, product=False, engine=engine)
        ok = np.asarray(r["completed"], bool)
        rms = np.asarray(r["rms_tracking_error"]).mean(axis=1)
        effort = np.asarray(r["effort"]).sum(axis=1)
        table[label] = {"conditions": int(ok.size), "success_rate": float(ok.mean()),
                        "mean_rms": float(rms[ok].mean()) if ok.any() else None,
                        "worst_rms": float(rms[ok].max()) if ok.any() else None,
                        "mean_effort": float(effort[ok].mean()) if ok.any() else None}
    return table
