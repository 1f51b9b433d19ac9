"""The engines: the initial state and the ``lax.scan`` rollout of the control step
(:func:`jaxbiman.engine.step.control_step`) on one of two backends (:data:`ENGINES`).

The control step, its stages and timing are written once in :mod:`jaxbiman.engine.step`; an engine
is that step on a backend: ``'reference'`` on :mod:`jaxbiman.engine.arrays` (arrays, the readable
formulation), ``'fast'`` on :mod:`jaxbiman.engine.fast.backend` (tuples of scalars, built to
vectorise under ``vmap``). Both give the same numbers to round-off (``tests/test_kernels.py``).

With ``Scenario.sensors`` the controller works on the measured (q, qd)
(:mod:`jaxbiman.models.hardware`) and the physics computes its own kinematics at the true state;
with ``Scenario.actuators`` the physics gets the delayed, lagged and limited torque
(``Log.tau_applied``). Without them (the default) both are the paper's ideal loop, unchanged.

Failure is data, not an exception: the ball is *dropped* when the hands are 2r apart; a run is
*unstable* when its state turns non-finite or leaves ``scenario.limits``. Both are detected inside
the scan with their time; afterwards the state is frozen (after an instability at the last state
within the limits, not the blown-up one), so the scan keeps its length and gradients stay
finite.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ..core.trees import is_concrete, is_vmapped
from ..models import control, hardware, metrics
from ..models.failure import FAILURE_NAMES
from ..models.metrics import Summary, check_metrics
from ..models.payload import BallState
from .arrays import Arrays, prepare
from .fast import backend as fast
from .fast import xla
from .scenarios import Scenario, validate
from .step import Log, SimState, control_step

__all__ = ["SimState", "Log", "FAILURE_NAMES", "ENGINES", "initial_state", "rollout",
           "evaluate"]

#: ``'fast'``: the scalar-tuple backend of :mod:`jaxbiman.engine.fast`, built to vectorise under
#: ``vmap`` (much faster than the reference in wide batches, but slower on one unbatched
#: rollout, where it compiles to thousands of tiny kernels; docs/PERFORMANCE.md);
#: ``'reference'``: the readable array backend :mod:`jaxbiman.engine.arrays` it equals; ``'auto'``
#: (default): ``'fast'`` when the scenario arrives batched by ``jax.vmap``, else ``'reference'``.
ENGINES = ("auto", "fast", "reference")


def initial_state(sc: Scenario, prepared=None) -> SimState:
    """Arms at rest at q0, the ball at rest midway between the hands, adapted terms zero
    (``prepared``: the scenario's :func:`~jaxbiman.engine.arrays.prepare`, where built)."""
    dtype = jnp.result_type(sc.q0)
    x0 = (prepare(sc) if prepared is None else prepared).x0
    ctrl0 = control.init(sc.controller, sc.arm.n, dtype)
    ctrl0 = jax.tree_util.tree_map(lambda x: jnp.stack([x, x]), ctrl0)
    q0 = jnp.asarray(sc.q0, dtype)
    return SimState(
        q=q0, qd=jnp.zeros_like(q0), ball=BallState(0.5 * (x0[0] + x0[1]), jnp.zeros(3, dtype)),
        control=ctrl0, reference=q0,
        hardware=jax.vmap(lambda q: hardware.init(sc.sensors, sc.actuators, q))(q0),
        alive=jnp.array(True), failure=jnp.array(0, jnp.int32),
        failure_time=jnp.array(jnp.nan, dtype))


def _scan_inputs(sc: Scenario):
    return jnp.arange(sc.n_steps, dtype=jnp.result_type(sc.q0))


def _choose_engine(engine: str, scenario) -> str:
    if engine not in ENGINES:
        raise ValueError(f"engine must be one of {ENGINES}, got {engine!r}")
    if engine != "auto":
        return engine
    return "fast" if is_vmapped(scenario) else "reference"


def _fast_scan(prepared, body, carry0, state0: SimState):
    """Scan body and initial carry of the fast backend's control step from ``state0``
    (``prepared``: the scenario's :func:`~jaxbiman.engine.arrays.prepare`);
    ``body(row, acc) -> (acc, out)`` folds each row."""
    p = fast.prepare(prepared)

    def step(carry, k):
        state, token, acc = carry
        state, row = control_step(fast.Tuples(token), p, state, k)
        acc, out = body(row, acc)
        return (state, xla.advance(token), acc), out

    return step, (fast.to_state(state0), xla.token(), carry0)


def _rollout(sc: Scenario, engine: str = "fast"):
    p = prepare(sc)
    if engine == "reference":
        return jax.lax.scan(lambda s, k: control_step(Arrays, p, s, k), initial_state(sc, p),
                            _scan_inputs(sc))
    step, carry0 = _fast_scan(p, lambda row, acc: (acc, fast.merge_tree(row)), (),
                              initial_state(sc, p))
    (state, _, _), log = jax.lax.scan(step, carry0, _scan_inputs(sc))
    return fast.merge_tree(state), log


def _segmented_scan(body, carry, xs, every: int):
    """``lax.scan(body, carry, xs)[0]`` with the steps in segments of ``every``, each segment
    under ``jax.checkpoint``: the backward pass keeps one carry per segment and recomputes a
    segment's ``every`` carries when it reaches it (the rest, fewer than ``every`` steps, is
    one more segment)."""
    n = xs.shape[0]
    whole = n - n % every

    @jax.checkpoint
    def segment(carry, ks):
        return jax.lax.scan(body, carry, ks)[0]

    carry, _ = jax.lax.scan(lambda c, ks: (segment(c, ks), None), carry,
                            xs[:whole].reshape((whole // every, every)))
    return segment(carry, xs[whole:]) if whole < n else carry


def _evaluate(sc: Scenario, extra=(), checkpoint: bool | int = False, engine: str = "fast"):
    """Summary of a rollout, with the user's metrics ``extra``; ``checkpoint`` rematerialises
    each step in the backward pass (``jax.checkpoint`` on the scan body), trading recomputation
    for gradient memory; an int k >= 2 also checkpoints segments of k steps
    (:func:`_segmented_scan`)."""
    acc0 = metrics.init(sc.arm.n, jnp.result_type(sc.q0), extra)
    fold = lambda acc, row: metrics.update(acc, row, extra)
    p = prepare(sc)
    if engine == "reference":

        def body(carry, k):
            state, acc = carry
            state, row = control_step(Arrays, p, state, k)
            return (state, fold(acc, row)), None

        carry0 = (initial_state(sc, p), acc0)
    else:
        body, carry0 = _fast_scan(p, lambda row, acc: (fold(acc, row), None),
                                  fast.split_tree(acc0), initial_state(sc, p))
    if checkpoint or engine != "reference":
        # the fast kernels always rematerialise: their reverse mode then compiles and runs
        # faster (docs/PERFORMANCE.md), and the forward pass is unchanged
        body = jax.checkpoint(body)
    if isinstance(checkpoint, bool):
        carry, _ = jax.lax.scan(body, carry0, _scan_inputs(sc))
    else:
        carry = _segmented_scan(body, carry0, _scan_inputs(sc), checkpoint)
    acc = carry[-1]
    if engine != "reference":
        acc = fast.merge_tree(acc)
    return metrics.finalize(acc, extra)


_rollout_jit = jax.jit(_rollout, static_argnames=("engine",))
_evaluate_jit = jax.jit(_evaluate, static_argnames=("checkpoint", "engine"))


def rollout(scenario: Scenario, *, return_state: bool = False, engine: str = "auto"):
    """Simulate a scenario; returns the :class:`Log` (and the final :class:`SimState`).

    Validates the scenario first when its values are concrete (a ``ValueError`` names the
    field); compiled once per static structure. ``jax.vmap(rollout)`` batches it. ``engine``
    is one of :data:`ENGINES` (the same numbers to round-off).
    """
    engine = _choose_engine(engine, scenario)
    if is_concrete(scenario):
        validate(scenario)
    final, log = _rollout_jit(scenario, engine=engine)
    return (log, final) if return_state else log


def evaluate(scenario: Scenario, *, checkpoint: bool | int = False, engine: str = "auto",
             metrics: tuple = ()) -> Summary:
    """Simulate a scenario and return only its :class:`~jaxbiman.models.metrics.Summary`.

    Same numbers as ``summarise(rollout(scenario))`` but keeps no time series, so memory does not
    grow with the horizon: the function to ``vmap`` over thousands of conditions or to
    differentiate (``jax.vmap``, ``jax.grad`` and ``jax.jit`` compose with it; validation runs
    only on concrete inputs). ``checkpoint=True`` cuts the memory of ``jax.grad`` through it
    (each step is recomputed in the backward pass instead of stored; memory then grows with
    one carry per step); ``checkpoint=k`` (an int >= 2) keeps one carry per k steps and
    recomputes a segment when the backward pass reaches it (about n / k + k carries for n steps,
    least near k = sqrt(n), for one more forward pass). ``engine`` is one of
    :data:`ENGINES`; the fast engine always checkpoints (its gradient compiles slowly, the
    reference's several times faster: for gradients of one scenario, or where compile time
    matters, use ``engine='reference'``; see docs/PERFORMANCE.md). ``metrics``: the user's own
    (:class:`~jaxbiman.models.metrics.Metric`), folded in the same scan; their values are in
    ``Summary.extra``.
    """
    engine = _choose_engine(engine, scenario)
    if isinstance(checkpoint, bool) or checkpoint is None:
        checkpoint = bool(checkpoint)
    elif not isinstance(checkpoint, int) or checkpoint < 2:
        raise ValueError(f"checkpoint must be True, False or an int k >= 2 (segments of k "
                         f"steps), got {checkpoint!r}")
    if is_concrete(scenario):
        validate(scenario)
    extra = check_metrics(metrics)
    return _evaluate_jit(scenario, extra, checkpoint=checkpoint, engine=engine)
