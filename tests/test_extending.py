"""A model defined outside the package runs on both engines (docs/EXTENDING.md).

Two adaptive laws are written here, in this test file only, against the
:class:`jaxbiman.models.adaptation.Law` protocol with :mod:`jaxbiman.core.algebra`: a constant-gain
impedance (no adaptation; Hogan's impedance control) and an error-scheduled impedance whose
target stiffness and damping fall as a / (1 + b ||eps||^2) and which the state follows with a
first-order lag. Both run on the reference engine and on the fast engine (``run_sweep``), and
the two engines give the same numbers. A disturbance is written here too (a chirp), whose
fields declare the checks that validation makes on them, and a metric (the peak force of the
ball on each hand), folded in the rollouts of both engines and labelled in sweeps.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxbiman as jb
from jaxbiman import simulate
from jaxbiman.core.algebra import (
    apply,
    diag,
    dot,
    maximum,
    minimum,
    mv,
    sum_last,
    where,
    zeros_like,
)
from jaxbiman.core.fields import param
from jaxbiman.models.adaptation import AdaptiveState


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ConstantImpedance:
    """tau = -K e - D ed with constant diagonal K, D (n,): no adaptation, no state. Its fields
    are declared with their ranges, so building a scenario validates them."""

    stiffness: jax.Array = param(unit="N/m, N m/rad", low=0.0, shape=("dim",))
    damping: jax.Array = param(unit="N s/m, N m s/rad", low=0.0, shape=("dim",))

    def init(self, n, dtype=float):
        return ()

    def update(self, state, e, ed, eps, dt):
        return state

    def force(self, state, e, ed):
        return -self.stiffness * e - self.damping * ed

    def terms(self, state):
        return AdaptiveState(zeros_like(self.stiffness), diag(self.stiffness),
                             diag(self.damping))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ScheduledImpedance:
    """K* = diag(k) / (1 + b ||eps||^2), D* likewise with d; K, D follow K*, D* with time
    constant tau s (backward Euler): K(t) = (K(t - dt) + dt / tau K*) / (1 + dt / tau)."""

    k: jax.Array  # (n,) stiffness at zero error
    d: jax.Array  # (n,) damping at zero error
    b: jax.Array = 3.0  # 1/|eps|^2
    tau: jax.Array = 0.05  # s

    def init(self, n, dtype=float):
        return jb.adaptation.init(n, dtype)

    def update(self, state, e, ed, eps, dt):
        s = 1.0 / (1.0 + self.b * dot(eps, eps))
        lag = dt / self.tau
        K = (state.stiffness + lag * diag(self.k * s)) / (1.0 + lag)
        D = (state.damping + lag * diag(self.d * s)) / (1.0 + lag)
        return AdaptiveState(state.force, K, D)

    def force(self, state, e, ed):
        return -mv(state.stiffness, e) - mv(state.damping, ed)

    def terms(self, state):
        return state


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class PeakHandForce:
    """Largest force of the ball on each hand while the run is live, ||F_hand||, N (per arm)."""

    name: str = dataclasses.field(default="peak_hand_force_n", metadata=dict(static=True))
    dims: tuple = dataclasses.field(default=("arm",), metadata=dict(static=True))

    def init(self, n, dtype):
        return jnp.zeros(2, dtype)

    def update(self, acc, row):
        force = apply(jnp.sqrt, sum_last(row.hand_force**2))  # (2,)
        return where(row.alive, maximum(acc, force), acc)

    def value(self, acc):
        return acc


SHORT = 150


def _scenarios():
    base = jb.paper_scenario("task_space", n_steps=SHORT)
    k = jnp.array([400.0, 400.0, 400.0, 20.0, 20.0, 20.0])
    d = jnp.array([20.0, 20.0, 20.0, 1.0, 1.0, 1.0])
    constant = base.replace(controller__task=ConstantImpedance(k, d))
    scheduled = base.replace(controller__task=ScheduledImpedance(k, d),
                             controller__joint=ScheduledImpedance(k * 0.1, d * 0.1))
    return dict(constant=constant, scheduled=scheduled)


@pytest.fixture(scope="module")
def runs():
    return {name: {eng: simulate.rollout(sc, return_state=True, engine=eng)
                   for eng in ("fast", "reference")} for name, sc in _scenarios().items()}


@pytest.mark.parametrize("name", ["constant", "scheduled"])
def test_a_user_law_gives_the_same_rollout_on_both_engines(runs, name):
    (log_f, _), (log_r, fin_r) = runs[name]["fast"], runs[name]["reference"]
    for field in log_r._fields:
        a, b = np.asarray(getattr(log_f, field)), np.asarray(getattr(log_r, field))
        assert a.shape == b.shape, field
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12, err_msg=field)
    assert bool(fin_r.alive)
    # the law acted: its stiffness is in the log and its torque moved the arm
    k = np.asarray(log_r.stiffness_diag)[-1, 0]
    assert k[0] > 1.0 and np.all(np.asarray(log_r.force) == 0)
    assert np.max(np.abs(np.asarray(log_r.tau_task))) > 1e-3


def test_constant_impedance_with_zero_gains_is_the_no_adaptation_study():
    """An independent check of the plumbing: the user law with K = D = 0 applies no torque,
    so it must reproduce the paper's basic controller (task and joint laws off)."""
    ref = jb.paper_scenario("no_adaptation", n_steps=SHORT)
    z = jnp.zeros(6)
    mine = ref.replace(controller__task=ConstantImpedance(z, z))
    a, b = simulate.rollout(mine, engine="reference"), simulate.rollout(ref, engine="reference")
    np.testing.assert_allclose(np.asarray(a.x), np.asarray(b.x), rtol=0, atol=1e-14)


def test_a_user_law_runs_in_run_sweep_on_the_fast_engine_and_sweeps_its_own_leaves(tmp_path):
    """The user's law, swept over its own leaf on the fast engine, with the user's metric: both
    equal the reference engine's evaluate condition by condition."""
    sc = _scenarios()["scheduled"].replace(n_steps=60)
    axes = {"vibration.amplitude": [0.0, 10.0], "controller.task.b": [1.0, 30.0]}
    mine = (PeakHandForce(),)
    res = jb.run_sweep(sc, axes, engine="fast", chunk=4, metrics=mine, out=tmp_path / "sweep")
    for i, (amp, b) in enumerate([(a, b) for a in axes["vibration.amplitude"]
                                  for b in axes["controller.task.b"]]):
        one = dataclasses.replace(sc.controller.task, b=jnp.asarray(b))
        ref = jb.evaluate(sc.replace(vibration__amplitude=amp, controller__task=one),
                          engine="reference", metrics=mine)
        np.testing.assert_allclose(res["rms_pose_error_m"][i], ref.rms_pose_error_m,
                                   rtol=1e-10)
        np.testing.assert_allclose(res["peak_stiffness_diag"][i], ref.peak_stiffness_diag,
                                   rtol=1e-10)
        np.testing.assert_allclose(res["peak_hand_force_n"][i], ref["peak_hand_force_n"],
                                   rtol=1e-10)
    # b moves the outcome: the schedule is live in the fast engine
    assert not np.allclose(res["peak_stiffness_diag"][0], res["peak_stiffness_diag"][1])
    # the vibration moves the user's metric, which is labelled by the dims it declares
    force = res.grid("peak_hand_force_n")
    assert force.shape == (2, 2, 2) and np.all(force[1] > force[0] + 1.0)
    assert res.to_xarray()["peak_hand_force_n"].dims == (
        "vibration.amplitude", "controller.task.b", "arm")
    again = jb.load_sweep(tmp_path / "sweep")
    np.testing.assert_array_equal(again["peak_hand_force_n"], res["peak_hand_force_n"])
    assert again.to_xarray()["peak_hand_force_n"].dims[-1] == "arm"


@pytest.mark.parametrize("engine", ["fast", "reference"])
def test_a_user_metric_is_what_its_definition_gives_on_the_log(runs, engine):
    """Independent of the fold: the peak of ||F_hand|| over the live rows of the stored log,
    in numpy, against ``summarise`` with the metric, on each engine's log; the built-in
    metrics do not move when a metric is added."""
    log, _ = runs["scheduled"][engine]
    alive = np.asarray(log.alive)
    want = np.linalg.norm(np.asarray(log.hand_force)[alive], axis=-1).max(axis=0)
    with_metric = jb.summarise(log, metrics=(PeakHandForce(),))
    np.testing.assert_allclose(with_metric.extra["peak_hand_force_n"], want, rtol=1e-13)
    assert want.shape == (2,) and np.all(want > 1.0)
    plain = jb.summarise(log)
    for name in plain.keys():
        np.testing.assert_array_equal(np.asarray(with_metric[name]), np.asarray(plain[name]))
    assert with_metric.keys()[-1] == "peak_hand_force_n" and plain.extra == {}
    assert jb.metrics.to_json(jax.tree_util.tree_map(np.asarray, with_metric))[
        "peak_hand_force_n"] == pytest.approx(want.tolist(), rel=1e-13)


@dataclasses.dataclass(frozen=True)
class Unregistered:
    name: str = "unregistered"
    dims: tuple = ()

    def init(self, n, dtype):
        return jnp.zeros((), dtype)

    def update(self, acc, row):
        return acc

    def value(self, acc):
        return acc


def test_a_user_metric_that_cannot_run_is_refused_by_name():
    sc = jb.paper_scenario("task_space", n_steps=SHORT)
    clash = PeakHandForce(name="rms_tracking_error")
    with pytest.raises(ValueError, match=r"metrics\[0\] \('rms_tracking_error'\): the name "
                                         r"'rms_tracking_error' is taken \(a Summary field\)"):
        jb.evaluate(sc, metrics=(clash,))
    with pytest.raises(ValueError, match=r"the name 'peak_hand_force_n' is taken \(two metrics"):
        jb.run_sweep(sc, {"vibration.amplitude": [0.0]}, metrics=(PeakHandForce(),) * 2)
    with pytest.raises(ValueError, match=r"dims must be a tuple of str"):
        jb.evaluate(sc, metrics=(PeakHandForce(dims="arm"),))
    with pytest.raises(ValueError, match=r"Unregistered is not a registered pytree"):
        jb.evaluate(sc, metrics=(Unregistered(),))
    with pytest.raises(ValueError, match=r"a metric's name must be an identifier"):
        jb.evaluate(sc, metrics=(PeakHandForce(name="peak force"),))


def test_a_user_law_declared_with_param_is_validated_by_the_walk():
    sc = _scenarios()["constant"]
    law = sc.controller.task
    with pytest.raises(ValueError, match=r"Scenario\.controller\.task\.stiffness = -1 is out of "
                                         r"range: allowed \[0, inf\)"):
        sc.replace(controller__task=dataclasses.replace(law, stiffness=-law.stiffness / 400))
    with pytest.raises(ValueError, match=r"controller\.task\.damping must have shape \(6,\)"):
        sc.replace(controller__task=dataclasses.replace(law, damping=jnp.ones(5)))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Chirp:
    """A vibration of the object whose frequency sweeps linearly from f_start to f_end Hz over
    sweep_time s, rectified like eq. (25). Its fields have names of their own; what validation
    checks across them is declared on them (``resolved``, ``at_most``)."""

    amplitude: jax.Array = param(10.0, unit="N", low=0.0)
    f_start: jax.Array = param(20.0, unit="Hz", low=0.0, at_most="f_end")
    f_end: jax.Array = param(80.0, unit="Hz", low=0.0, resolved=True)
    sweep_time: jax.Array = param(1.0, unit="s", low=0.0, low_open=True)

    def forces(self, t, axis):
        rate = (self.f_end - self.f_start) / self.sweep_time  # Hz/s
        y = self.amplitude * jnp.sin(2 * jnp.pi * self.f_start * t + jnp.pi * rate * t * t)
        return minimum(y, 0.0) * axis, maximum(y, 0.0) * axis


def test_a_user_disturbance_is_checked_by_what_its_fields_declare():
    """The chirp's upper frequency must be resolved by the physics step and its range ordered,
    as declared; at f_start = f_end it is the paper's vibration, log for log."""
    base = jb.paper_scenario("task_space", n_steps=SHORT)
    with pytest.raises(ValueError, match=r"Scenario\.vibration\.f_end = 2000 Hz cannot be "
                                         r"resolved .* use substeps >= 20"):
        base.replace(vibration=Chirp(f_end=2000.0))
    with pytest.raises(ValueError, match=r"Scenario\.vibration\.f_start = 90 is out of range: "
                                         r"allowed \[0, vibration\.f_end\] \(low <= high\)"):
        base.replace(vibration=Chirp(f_start=90.0))
    with pytest.raises(ValueError, match=r"Scenario\.vibration\.sweep_time = 0 is out of range"):
        base.replace(vibration=Chirp(sweep_time=0.0))
    assert base.replace(vibration=Chirp(f_end=2000.0), substeps=20).substeps == 20
    steady = Chirp(amplitude=10.0, f_start=50.0, f_end=50.0)
    paper = base.replace(vibration=jb.Vibration(amplitude=10.0, frequency=50.0))
    a = simulate.rollout(base.replace(vibration=steady), engine="reference")
    b = simulate.rollout(paper, engine="reference")
    np.testing.assert_array_equal(np.asarray(a.x), np.asarray(b.x))
    # and the chirp acted: without it the hands move otherwise
    still = simulate.rollout(base.replace(vibration=dataclasses.replace(steady, amplitude=0.0)),
                             engine="reference")
    assert float(jnp.max(jnp.abs(still.x - a.x))) > 1e-6
