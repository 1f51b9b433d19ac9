"""Tuning gains to push the success boundary out, by gradient through the implicit derivative.

The objective, maximised over log-gains theta (boxed, like ``tune_robust``'s):

    J(theta) = softmin_tau( c_i(theta) / c_i(theta0) ) - w (E(theta) / E(theta0) - 1)

with c_i the critical value of ``along`` at the i-th ``across`` point (:func:`~jaxbiman.
boundaries.boundary`), softmin_tau(z) = -tau log mean exp(-z / tau) (tau -> 0: the worst point; a
smooth minimum, so every point's gradient counts where they are close), and E the effort of ``base``
itself (the nominal run), which keeps the gains from buying margin with torque. Its gradient is
exact up to the trace's tolerance: dc_i/dtheta by the implicit function theorem
(:func:`~jaxbiman.studies.boundaries.sensitivity`) and dE/dtheta by forward mode. Each step
re-traces the boundary from a bracket around the last critical values (the global bracket where a
point leaves it).
"""

from __future__ import annotations

import dataclasses
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax
from jax.flatten_util import ravel_pytree

from ..engine.scenarios import Scenario
from ..engine.simulate import evaluate
from .boundaries import boundary, sensitivity
from .tuning import log_gains, with_log_gains

__all__ = ["BoundaryTuneResult", "tune_boundary", "softmin"]


def softmin(z, tau: float):
    """-tau log mean exp(-z / tau): a smooth minimum of z (N,), and its weights (N,)."""
    z = np.asarray(z, float)
    shifted = -(z - z.min()) / tau
    w = np.exp(shifted) / np.exp(shifted).sum()
    return float(z.min() - tau * np.log(np.mean(np.exp(shifted)))), w


@dataclasses.dataclass(frozen=True)
class BoundaryTuneResult:
    """A margin-tuning run.

    Attributes:
        paths: the tuned gains; initial, best, final: ``{path: gain}`` (best: the iterate of
            the largest objective, evaluated, costing nothing extra).
        objective: (steps + 1,) J at each iterate; critical: (steps + 1, N) the traced critical
            values; effort: (steps + 1,) E (N^2 m^2 s).
        best_at: index of the best iterate; rollouts: rollouts run in all (traces, implicit
            derivatives, effort); seconds: wall time.
        boundaries: the traced boundary at the initial and at the best iterate.
    """

    paths: tuple
    initial: dict
    best: dict
    final: dict
    objective: np.ndarray
    critical: np.ndarray
    effort: np.ndarray
    best_at: int
    rollouts: int
    seconds: float
    boundaries: tuple


def _effort_and_gradient(base: Scenario, paths, dtype):
    """``u -> (E, dE/du)`` at flat log-gains u, by forward mode (one tangent per entry)."""
    theta = log_gains(base, paths)
    flat, unravel = ravel_pytree(theta)

    def effort(u):
        return jnp.sum(evaluate(with_log_gains(base, unravel(u)), engine="reference").effort)

    def both(u):
        tangents = jnp.eye(u.size, dtype=dtype)
        values, slopes = jax.vmap(lambda t: jax.jvp(effort, (u,), (t,)))(tangents)
        return values[0], slopes

    return jax.jit(both), flat, unravel


def tune_boundary(base: Scenario, along: str, across: dict, paths, *, bracket, tol=None,
                steps: int = 15, learning_rate: float = 0.1, effort_weight: float = 0.1,
                tau: float = 0.05, box: float = 10.0, progress=None) -> BoundaryTuneResult:
    """Adam ascent of the boundary objective J (module doc) over the log-gains at ``paths``.

    Args:
        base: the nominal scenario (its effort is E); along, across, bracket, tol: as for
            :func:`~jaxbiman.studies.boundaries.boundary` (every point must be ``found`` at the
            initial gains).
        paths: gains to tune (all > 0), e.g. ``tuning_study.PATHS``.
        steps: Adam updates; learning_rate: on the log-gains; effort_weight: w; tau: the
            soft minimum's temperature, in units of the relative critical value.
        box: each gain stays within [1/box, box] x its initial value.
    """
    paths = tuple(paths)
    for name, v, ok in (("steps", steps, isinstance(steps, int) and steps >= 1),
                        ("learning_rate", learning_rate, learning_rate > 0),
                        ("effort_weight", effort_weight, effort_weight >= 0),
                        ("tau", tau, tau > 0), ("box", box, box > 1)):
        if not ok:
            raise ValueError(f"tune_boundary: {name} = {v!r} is out of range")
    dtype = jnp.result_type(base.q0)
    t0 = time.perf_counter()
    effort_fn, u, unravel = _effort_and_gradient(base, paths, dtype)
    u0 = np.asarray(u)
    lo_box, hi_box = u0 - np.log(box), u0 + np.log(box)
    opt = optax.adam(learning_rate)
    state = opt.init(jnp.asarray(u0))
    lo, hi = (float(b) for b in bracket)
    history, rollouts, previous = [], 0, None
    traces = {}
    u_now = u0
    for k in range(steps + 1):
        sc = with_log_gains(base, unravel(jnp.asarray(u_now, dtype)))
        window = (lo, hi) if previous is None else (
            max(lo, 0.8 * np.nanmin(previous)), min(hi, 1.25 * np.nanmax(previous)))
        res = boundary(sc, along, across, bracket=window, tol=tol)
        rollouts += int(res.batched_rollouts)
        if not (res.status == "found").all() and window != (lo, hi):
            res = boundary(sc, along, across, bracket=(lo, hi), tol=tol)
            rollouts += int(res.batched_rollouts)
        if not (res.status == "found").all():
            if k == 0:
                raise ValueError(f"tune_boundary: the boundary of {along} is not inside "
                                 f"bracket {bracket} at every point at the initial gains "
                                 f"(status {list(res.status)})")
            break  # a later iterate left the bracket: stop, keeping the best so far
        c = res.critical
        c0 = c if k == 0 else history[0]["critical"]
        value, weights = softmin(c / c0, tau)
        e, de = (np.asarray(x, float) for x in effort_fn(jnp.asarray(u_now, dtype)))
        e0 = e if k == 0 else history[0]["effort"]
        objective = value - effort_weight * (e / e0 - 1)
        history.append({"u": u_now, "critical": c, "effort": e, "objective": objective})
        traces[k] = res
        if progress:
            progress(f"boundary tuning {k}/{steps}: J {objective:.4f}, critical "
                     + ", ".join(f"{x:.4g}" for x in c) + f", effort {e:.4g}")
        if k == steps:
            break
        sens = sensitivity(res, sc, paths)
        rollouts += (u0.size + 1) * len(c) + u0.size
        d_c = np.array(sens["d_critical_flat"])  # (k, N), in the order of u
        grad = d_c @ (weights / c0) - effort_weight * de / e0
        updates, state = opt.update(jnp.asarray(-grad), state)  # ascent
        u_now = np.clip(np.asarray(optax.apply_updates(jnp.asarray(u_now), updates)),
                        lo_box, hi_box)
        previous = c
    best_at = int(np.argmax([h["objective"] for h in history]))
    gains = lambda u: {p: np.asarray(jnp.exp(v)).tolist()
                       for p, v in unravel(jnp.asarray(u, dtype)).items()}
    return BoundaryTuneResult(
        paths=paths, initial=gains(u0), best=gains(history[best_at]["u"]),
        final=gains(history[-1]["u"]),
        objective=np.array([h["objective"] for h in history]),
        critical=np.array([h["critical"] for h in history]),
        effort=np.array([h["effort"] for h in history]), best_at=best_at, rollouts=rollouts,
        seconds=time.perf_counter() - t0, boundaries=(traces[0], traces[best_at]))

