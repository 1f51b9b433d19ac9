"""The success boundary: the critical value of one parameter at which a run starts to fail.

A disturbance study asks for the largest push or vibration each controller survives, at each
frequency. :func:`boundary` finds it as the root of ``Summary.failure_margin`` (positive while a run
holds, <= 0 when it fails, continuous across the boundary; :mod:`jaxbiman.models.failure`) along one
scalar parameter, for every point of a grid of other parameters at once: each iteration is one
batched rollout of the margin and its derivative along the parameter (forward mode,
``jax.jvp``: no tape, one tangent) at two values per point, then a safeguarded Newton step per
point. The bracket's low end is the holding side: the failure lies towards larger values of
the parameter, so a margin that falls towards it has a negative slope. Newton is taken from the
holding end only: there the margin is the distance to failure (nearly linear in a
disturbance's amplitude), while on the failing side it is the one-step overshoot of the failing
check (near zero, flat), which carries no distance. The two trials straddle the Newton root by
tol/4 on each side, so a good prediction closes the bracket in one iteration; where the root is
not inside the bracket (at a jump it lies far past the failing end), or its step is more than
half the last Newton iteration's (rtsafe's safeguard, which stops a creeping Newton; trisections
in between keep it), the trials are the bracket's trisection points (a guaranteed factor 3 per
iteration: where the root keeps lying past the bracket, as at most jumps, a point closes in
ceil(log3((hi - lo) / tol)) iterations).

:func:`sensitivity` differentiates the traced boundary with respect to gains by the implicit
function theorem, d c / d theta = -(d margin / d theta) / (d margin / d along), at the last
holding point.

The method finds *a* crossing inside the bracket. Where the margin has several roots (a run
that fails at some amplitude and holds again above it), which one it finds depends on the
steps; check a boundary that matters against a coarse grid (``run_sweep``).
"""

from __future__ import annotations

import dataclasses
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from jax.flatten_util import ravel_pytree

from ..core import executables
from ..engine.scenarios import Scenario, get_path, scalar_fields, set_path, validate
from ..engine.simulate import evaluate
from .sweep import batched_scenario, grid
from .tuning import GAINS, log_gains, positive_gains, with_log_gains

__all__ = ["Boundary", "boundary", "trace_crossings", "sensitivity", "sensitivity_table",
           "grid_boundary", "STATUSES"]

#: per-point outcome of a trace: ``found`` (the bracket closed around a crossing to ``tol``),
#: ``above`` (the run holds at the bracket's top: the critical value is above it), ``below``
#: (it fails at the bottom), ``max_iter`` (the iterations ran out before the bracket closed).
STATUSES = ("found", "above", "below", "max_iter")


@dataclasses.dataclass(frozen=True)
class Boundary:
    """A traced boundary, one entry per point of the ``across`` grid (N points).

    Attributes:
        along: the traced scalar path (e.g. ``'push.amplitude'``), in its own unit.
        bracket: (lo, hi) searched; tol: the bracket width at which a point is done.
        axes: across path -> values (the grid's dims, the last varying fastest).
        conditions: across path -> (N,) value at each point.
        critical: (N,) the boundary estimate: the Newton root from the last holding point,
            kept inside [holds, fails]; nan unless ``status == 'found'``.
        holds: (N,) largest evaluated value that holds (lo if none).
        fails: (N,) smallest evaluated value that fails (hi if none).
        failure_margin: (N,) ``Summary.failure_margin`` at ``holds`` (at lo where
            ``below``); slope: (N,) its derivative along.
        status: (N,) one of :data:`STATUSES`.
        jump: (N,) bool, a found point not crossed continuously: a continuous crossing's
            margin at ``holds`` falls towards the failure (towards ``fails``, larger values of
            ``along``: ``slope < 0``) and by at least half itself over the final bracket
            (``margin <= 2 |slope| (fails - holds)``). Otherwise (a rising or flat margin, or a
            large one) the run fails by a jump of the margin (an instability within one step).
            The boundary is still where the outcome changes, but the implicit derivative there
            is the linearised margin's, not proven to be the jump's: check it by finite
            differences.
        rollouts: (N,) rollouts that advanced each point (the two bracket ends included; two
            per iteration).
        batched_rollouts: rollouts run in all (the batch is evaluated whole each iteration,
            points already done included).
        iterations: batched calls after the one at the bracket's ends.
        seconds: wall time of the trace; compile_seconds: of which compiling.
        engine: the engine that ran it; scenario: the base, ``Scenario.to_dict()``.
    """

    along: str
    bracket: tuple
    tol: float
    axes: dict
    conditions: dict
    critical: np.ndarray
    holds: np.ndarray
    fails: np.ndarray
    failure_margin: np.ndarray
    slope: np.ndarray
    status: np.ndarray
    jump: np.ndarray
    rollouts: np.ndarray
    batched_rollouts: int
    iterations: int
    seconds: float
    compile_seconds: float
    engine: str
    scenario: dict = dataclasses.field(default_factory=dict, repr=False)

    def table(self) -> str:
        """Plain-text table: one row per across point."""
        names = list(self.conditions)
        head = "".join(f"{n:>18}" for n in names) + f"  {'critical':>11} {'holds':>11} " \
            f"{'fails':>11} {'status':>8} {'rollouts':>8} {'margin@holds':>12} crossing"
        lines = [f"boundary of {self.along} in [{self.bracket[0]:g}, {self.bracket[1]:g}], "
                 f"tol {self.tol:g}", head]
        for i in range(len(self.critical)):
            cells = "".join(f"{self.conditions[n][i]:>18g}" for n in names)
            crossing = "" if self.status[i] != "found" else (
                "jump" if self.jump[i] else "continuous")
            lines.append(f"{cells}  {self.critical[i]:11.4g} {self.holds[i]:11.4g} "
                         f"{self.fails[i]:11.4g} {self.status[i]:>8} {self.rollouts[i]:8d} "
                         f"{self.failure_margin[i]:12.3g} {crossing}")
        lines.append(f"{int(self.rollouts.sum())} rollouts advanced the points; "
                     f"{self.batched_rollouts} run in {self.iterations + 1} batched calls, "
                     f"{self.seconds:.1f} s ({self.compile_seconds:.1f} s compiling, "
                     f"{self.engine} engine)")
        return "\n".join(lines)

    def to_dict(self) -> dict:
        """Plain-Python dict (JSON-ready)."""
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, dict):
                v = {k: np.asarray(x).tolist() for k, x in v.items()} if f.name != "scenario" \
                    else v
            elif isinstance(v, np.ndarray):
                v = [None if isinstance(x, float) and np.isnan(x) else x for x in v.tolist()]
            elif isinstance(v, tuple):
                v = list(v)
            out[f.name] = v
        return out

    def save(self, out) -> Path:
        """Write ``boundary.json`` and ``boundary.txt`` into the folder ``out``; returns it."""
        out = Path(out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "boundary.json").write_text(json.dumps(self.to_dict(), indent=1) + "\n")
        (out / "boundary.txt").write_text(self.table() + "\n")
        return out


def _checked(base: Scenario, along: str, across: dict, bracket, tol, max_iter):
    if not isinstance(base, Scenario):
        raise ValueError(f"boundary: base must be a Scenario, got {type(base).__name__}")
    if along not in scalar_fields(base):
        raise ValueError(f"boundary: along = {along!r} is not a scalar numeric field of the "
                         f"scenario; allowed: {', '.join(scalar_fields(base))}")
    if along in across:
        raise ValueError(f"boundary: {along!r} is both traced (along) and swept (across)")
    return _checked_search(bracket, tol, max_iter)


def _checked_search(bracket, tol, max_iter):
    try:
        lo, hi = (float(b) for b in bracket)
    except (TypeError, ValueError):
        raise ValueError(f"boundary: bracket must be two numbers (lo, hi), got {bracket!r}") \
            from None
    if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
        raise ValueError(f"boundary: bracket = ({lo}, {hi}) is out of range: allowed finite "
                         f"lo < hi")
    tol = (hi - lo) * 1e-3 if tol is None else float(tol)
    if not (np.isfinite(tol) and 0 < tol < hi - lo):
        raise ValueError(f"boundary: tol = {tol} is out of range: allowed 0 < tol < hi - lo "
                         f"= {hi - lo}")
    if isinstance(max_iter, bool) or not isinstance(max_iter, int) or max_iter < 1:
        raise ValueError(f"boundary: max_iter = {max_iter!r} is out of range: allowed int >= 1")
    return lo, hi, tol


def _margins(in_axes, along: str, engine: str):
    """``(batched, x) -> (N,) margins`` of the N points of ``batched`` with ``along`` = x."""
    run = jax.vmap(lambda sc: evaluate(sc, engine=engine).failure_margin, in_axes=(in_axes,))
    return lambda batched, x: run(set_path(batched, along, x))


def _newton(x, m, s):
    """Newton root estimate from (x, m, s); nan where the slope cannot give one."""
    with np.errstate(divide="ignore", invalid="ignore"):
        r = x - m / s
    return np.where(np.isfinite(r) & (s != 0), r, np.nan)


def _trials(holds, fails, m_h, s_h, tol, last_step):
    """Two trial values per point, (2, N), where Newton is taken, (N,) bool, and its step:
    tol/2 apart around the Newton root from the holding end (kept tol/4 inside the bracket), or
    the bracket's trisection points where that root is not inside (holds, fails) or its step
    (from the holding end to the upper trial) is more than half the last Newton iteration's
    ``last_step`` (so a creeping Newton gives way)."""
    width = fails - holds
    root = _newton(holds, m_h, s_h)
    r = np.clip(root, holds + tol / 4, fails - tol / 4)
    step = r + tol / 4 - holds
    newton = (s_h < 0) & (root > holds) & (root < fails) & (step <= 0.5 * last_step)
    x1 = np.where(newton, r - tol / 4, holds + width / 3)
    x2 = np.where(newton, r + tol / 4, holds + 2 * width / 3)
    return np.stack([x1, x2]), newton, step


def _narrowed(holds, fails, m_h, s_h, x, m, s, active):
    """The bracket after the trials x (2, N) with margins m and slopes s: the smallest failing
    value, then the largest holding value below it (a non-monotone margin keeps the bracket
    ordered)."""
    failed = active & ~(m > 0)
    fails = np.minimum(fails, np.where(failed, x, np.inf).min(axis=0))
    held = active & (m > 0) & (x < fails)
    pick = np.where(held, x, -np.inf).argmax(axis=0)
    cols = np.arange(x.shape[1])
    better = held[pick, cols] & (x[pick, cols] > holds)
    holds = np.where(better, x[pick, cols], holds)
    m_h = np.where(better, m[pick, cols], m_h)
    s_h = np.where(better, s[pick, cols], s_h)
    return holds, fails, m_h, s_h


def trace_crossings(margin, n: int, bracket, tol, max_iter: int = 40, progress=None) -> dict:
    """The root search of :func:`boundary` on any margin function of one parameter x.

    Each call of ``margin`` evaluates two values of x per point: first the bracket's ends,
    then, per point still open, the Newton pair or the trisection points (module doc). The
    bracket's low end is the holding side: a point that holds at ``hi`` is ``above``, one that
    fails at ``lo`` ``below``.

    Args:
        margin: callable, x (2, N) -> (margin, d margin / d x), both (2, N); a value holds
            where its margin is > 0. Points already done are passed their holding value.
        n: N, the number of independent points; bracket: (lo, hi) in the unit of x.
        tol: bracket width at which a point is done; max_iter: calls after the bracket's ends.
        progress: optional callable taking one line of text per iteration.

    Returns a dict with the :class:`Boundary` fields ``critical``, ``holds``, ``fails``,
    ``margin``, ``slope``, ``status``, ``jump``, ``rollouts`` ((N,) arrays, rollouts counting
    the margin's evaluations per point) and ``iterations`` (int).
    """
    lo, hi, tol = _checked_search(bracket, tol, max_iter)

    def run(x):  # (2, N) -> margins and slopes, (2, N) float each
        m, s = margin(x)
        return np.asarray(m, float).reshape(2, n), np.asarray(s, float).reshape(2, n)

    (m_lo, m_hi), (s_lo, s_hi) = run(np.stack([np.full(n, lo), np.full(n, hi)]))
    rollouts = np.full(n, 2)
    below, above = m_lo <= 0, m_hi > 0
    holds, fails, m_h, s_h = np.full(n, lo), np.full(n, hi), m_lo, s_lo
    last_step = np.full(n, np.inf)
    active = ~below & ~above & (fails - holds > tol)
    iterations = 0
    while active.any() and iterations < max_iter:
        x, newton, step = _trials(holds, fails, m_h, s_h, tol, last_step)
        last_step = np.where(active & newton, step, last_step)  # a trisection keeps it
        x = np.where(active, x, holds)  # points done are re-run at a known value (discarded)
        m, s = run(x)
        iterations += 1
        holds, fails, m_h, s_h = _narrowed(holds, fails, m_h, s_h, x, m, s, active)
        rollouts = rollouts + 2 * active
        active = active & (fails - holds > tol)
        if progress:
            widest = np.max(np.where(active, fails - holds, 0.0))
            progress(f"boundary iteration {iterations}: {int(active.sum())} of {n} points "
                     f"still open, widest open bracket {widest:.4g}")
    status = np.where(below, "below", np.where(above, "above", np.where(
        fails - holds > tol, "max_iter", "found")))
    holds, fails = np.where(above, hi, holds), np.where(below, lo, fails)
    m_h, s_h = np.where(above, m_hi, m_h), np.where(above, s_hi, s_h)
    estimate = _newton(holds, m_h, s_h)
    estimate = np.where(np.isfinite(estimate), np.clip(estimate, holds, fails),
                        0.5 * (holds + fails))
    critical = np.where(status == "found", estimate, np.nan)
    # continuous: the margin falls towards the failure (larger x: s_h < 0) fast enough that
    # its tangent at holds reaches zero within twice the final bracket; nan slopes are jumps
    continuous = (s_h < 0) & (m_h <= -2 * s_h * (fails - holds))
    jump = (status == "found") & ~continuous
    return dict(critical=critical, holds=holds, fails=fails, failure_margin=m_h, slope=s_h,
                status=status, jump=jump, rollouts=rollouts, iterations=iterations)


def boundary(base: Scenario, along: str, across: dict | None = None, *, bracket, tol=None,
             max_iter: int = 40, engine: str = "reference", progress=None) -> Boundary:
    """Trace the success boundary of ``along`` at every point of the ``across`` grid.

    Each batched call evaluates two values per point: first the bracket's ends, then two
    trials tol/2 apart around the Newton root from the last holding value (one iteration
    closes the bracket when the root is predicted to within tol/4), or the bracket's
    trisection points when that root is not inside the bracket or its step is more than half
    the last Newton step (:func:`trace_crossings`, module doc).

    Args:
        base: the scenario; along: a scalar path (see ``scenarios.scalar_fields``), e.g.
            ``'push.amplitude'`` (N) or ``'vibration.amplitude'`` (N).
        across: path -> values, the grid of conditions (as ``run_sweep``'s axes; numeric);
            None or {} traces one point, the base itself.
        bracket: (lo, hi) in the unit of ``along``; a point that holds at hi is reported
            ``above``, one that fails at lo ``below``.
        tol: bracket width at which a point is done (default (hi - lo) / 1000).
        max_iter: batched iterations after the bracket's ends.
        engine: ``'reference'`` (default: its forward-mode derivative compiles and runs
            faster than the fast engine's; docs/BOUNDARY.md) or ``'fast'`` (the same numbers).
        progress: optional callable taking one line of text per iteration.

    Returns a :class:`Boundary`. Validates the scenario at both bracket ends first (a
    ``ValueError`` names the field).
    """
    across = dict(across or {})
    lo, hi, tol = _checked(base, along, across, bracket, tol, max_iter)
    conditions = grid(across) if across else {}
    n = len(next(iter(conditions.values()))) if conditions else 1
    dtype = np.asarray(base.q0).dtype
    pairs = {k: np.concatenate([v, v]) for k, v in conditions.items()}  # two trials per point
    batched, in_axes = batched_scenario(base, {**pairs, along: np.full(2 * n, lo)})
    for end in (lo, hi):
        validate(set_path(batched, along, np.full(2 * n, end, dtype)), batched=True)
    if progress:
        progress(f"tracing {along} in [{lo:g}, {hi:g}] (tol {tol:g}) at {n} points, "
                 f"{base.n_steps} control steps, {engine} engine ...")
    t0 = time.perf_counter()
    margins = _margins(in_axes, along, engine)
    compiled, compile_seconds = executables.compiled(
        lambda b, x: jax.jvp(lambda x: margins(b, x), (x,), (jnp.ones_like(x),)),
        (batched, jnp.full(2 * n, lo, dtype)),
        ("slope", executables.axes_key(in_axes), along, engine))

    def run(x):  # (2, N) -> margins and slopes, (2 N,) each
        return jax.device_get(compiled(batched, jnp.asarray(x.reshape(-1), dtype)))

    found = trace_crossings(run, n, (lo, hi), tol, max_iter, progress)
    return Boundary(
        along=along, bracket=(lo, hi), tol=tol,
        axes={k: np.asarray(v, float) for k, v in across.items()},
        conditions={k: np.asarray(v, float) for k, v in conditions.items()},
        **found, batched_rollouts=2 * n * (found["iterations"] + 1),
        seconds=time.perf_counter() - t0, compile_seconds=compile_seconds, engine=engine,
        scenario=base.to_dict())


def sensitivity(result: Boundary, base: Scenario, paths=None, *,
                engine: str = "reference") -> dict:
    """d(critical value)/d log(gain) at each traced point, by the implicit function theorem.

    At the last holding point x_h of each point (within ``result.tol`` of the root),
    ``dc/dtheta = -(d margin/d theta) / (d margin/d along)`` with theta = log(gain) for every
    scalar entry of the gains at ``paths`` (all > 0; default: every entry of ``tuning.GAINS``
    whose gains are all > 0, i.e. the laws in use), by forward mode (one tangent per gain
    entry and the along direction, batched). Points whose status is not ``found`` get nan.

    Returns ``{'rows': [{'path', 'index', 'value', 'd_critical': (N,) list}], 'd_margin_d_along':
    (N,) list, 'd_critical_flat': (K, N) list}``, in the unit of ``along`` per unit of log gain;
    ``d_critical_flat`` is ordered as ``ravel_pytree(tuning.log_gains(base, paths))`` (for an
    optimiser working on the flat log-gains).
    """
    if paths is None:  # every gain of the laws in use (a law switched off has zero gains)
        paths = [p for p in GAINS if np.all(np.asarray(get_path(base, p)) > 0)]
    paths = positive_gains(base, paths, "boundary_sensitivity")
    dtype = jnp.result_type(base.q0)
    n = len(result.holds)
    theta = log_gains(base, paths)
    flat, unravel = ravel_pytree(theta)
    conditions = {k: np.asarray(v) for k, v in result.conditions.items()}
    batched, in_axes = batched_scenario(base, {**conditions, result.along: result.holds})
    margins = _margins(in_axes, result.along, engine)

    def derivatives(b, u, x):  # (k + 1, N): d margin along each gain entry, then along x
        margin = lambda u, x: margins(with_log_gains(b, unravel(u)), x)
        tangents_u = jnp.concatenate([jnp.eye(u.size, dtype=dtype),
                                      jnp.zeros((1, u.size), dtype)])
        tangents_x = jnp.concatenate([jnp.zeros((u.size, n), dtype), jnp.ones((1, n), dtype)])
        return jax.vmap(lambda du, dx: jax.jvp(margin, (u, x), (du, dx))[1])(tangents_u,
                                                                            tangents_x)

    x0 = jnp.asarray(result.holds, dtype)
    compiled, _ = executables.compiled(
        derivatives, (batched, flat, x0),
        ("ift", executables.axes_key(in_axes), result.along, engine, tuple(paths)))
    d = np.asarray(compiled(batched, flat, x0))
    k = flat.size
    d_theta, d_along = d[:k], d[k]
    found = np.asarray(result.status) == "found"
    with np.errstate(divide="ignore", invalid="ignore"):
        d_critical = np.where(found, -d_theta / d_along, np.nan)
    position = unravel(jnp.arange(flat.size, dtype=dtype))  # entry of each gain in flat
    rows = []
    for p in paths:
        values = np.asarray(get_path(base, p), float)
        where = np.asarray(position[p]).astype(int)
        for index in np.ndindex(values.shape):
            rows.append({"path": p, "index": list(index), "value": float(values[index]),
                         "d_critical": d_critical[where[index]].tolist()})
    return {"rows": rows, "d_margin_d_along": d_along.tolist(),
            "d_critical_flat": d_critical.tolist()}


def sensitivity_table(result: Boundary, sens: dict, top: int | None = None) -> str:
    """Markdown table of :func:`sensitivity`: one row per gain entry, one column per traced
    point, sorted by the largest |d critical / d log gain| (the ``top`` rows, default all)."""
    names = list(result.conditions)
    cols = [", ".join(f"{n.split('.')[-1]} {result.conditions[n][i]:g}" for n in names) or
            "base" for i in range(len(result.critical))]
    rows = sorted(sens["rows"], key=lambda r: -np.nanmax(np.abs(r["d_critical"])))[:top]
    unit = result.along
    jumps = [cols[i] for i in np.nonzero(result.jump)[0]]
    note = (f" (crossings by a jump, the derivative unproven: {'; '.join(jumps)})"
            if jumps else "")
    lines = [f"d(critical {unit}) / d log(gain), at the critical values "
             + ", ".join(f"{c:.4g}" for c in result.critical) + note,
             "", "| gain | value | " + " | ".join(cols) + " |",
             "|---|---:|" + "---:|" * len(cols)]
    for r in rows:
        name = r["path"] + (f"[{', '.join(map(str, r['index']))}]" if r["index"] else "")
        lines.append(f"| {name} | {r['value']:g} | "
                     + " | ".join(f"{d:+.4g}" for d in r["d_critical"]) + " |")
    return "\n".join(lines)


def grid_boundary(result, along: str, across: str) -> dict:
    """The boundary read off a dense two-axis sweep (a ``run_sweep`` result): for each value of
    ``across``, the largest ``along`` value below the first failure (``last_holding``) and that
    first failing value (``first_failing``; nan where none fails). Returns
    ``{'across': (M,), 'last_holding': (M,), 'first_failing': (M,)}``."""
    a = np.asarray(result[f"axis:{along}"], float)
    c = np.asarray(result[f"axis:{across}"], float)
    ok = np.asarray(result["completed"], bool)
    values = np.unique(c)
    last, first = [], []
    for v in values:
        sel = c == v
        xs, done = a[sel], ok[sel]
        order = np.argsort(xs)
        xs, done = xs[order], done[order]
        bad = np.nonzero(~done)[0]
        first.append(xs[bad[0]] if bad.size else np.nan)
        kept = xs[: bad[0]] if bad.size else xs
        last.append(kept[-1] if kept.size else np.nan)
    return {"across": values, "last_holding": np.array(last), "first_failing": np.array(first)}
