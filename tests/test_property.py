"""Property test: random scenarios over wide ranges of every numeric field, valid and
invalid. Each one either fails validation with a ValueError naming the field, or evaluates to a
finite Summary with a finite gradient of the default tuning cost. Three bases: the paper's
hybrid controller, the same with every hardware model and both random disturbances on, and the
7-joint Panda (a redundant arm).

A few dozen seeded examples run in the suite (one compile, then milliseconds each); set
``JAXBIMAN_PROPERTY_EXAMPLES=2000`` (and another ``JAXBIMAN_PROPERTY_SEED``) for a soak.
"""

import os
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from bases import hardware_base

from jaxbiman import simulate, tuning
from jaxbiman.engine.scenarios import SCALAR_FIELDS, get_path, paper_scenario, set_path, validate

EXAMPLES = int(os.environ.get("JAXBIMAN_PROPERTY_EXAMPLES", "40"))
SEED = int(os.environ.get("JAXBIMAN_PROPERTY_SEED", "20261214"))
STEPS = 40

#: (field, typical magnitude): draws span 1e-4 .. 1e4 times it, some negative or non-finite.
FIELDS = {
    "hand_distance": 0.48, "control_dt": 1e-3, "trajectory.duration": 4.8,
    "ball.mass": 1.0, "ball.stiffness": 1000.0, "ball.damping": 10.0,
    "ball.natural_length": 0.5, "ball.radius": 0.25,
    "vibration.amplitude": 10.0, "vibration.frequency": 50.0,
    "push.amplitude": 50.0, "push.frequency": 1.0,
    "controller.kappa": 1.0, "controller.task.a": 0.1, "controller.task.b": 0.1,
    "controller.joint.a": 0.1, "controller.joint.b": 0.1,
    "limits.max_joint_speed": 20.0, "limits.max_position_error": 0.5,
    "controller.margin": None, "controller.task.q_stiffness": None,
    "controller.task.q_damping": None, "controller.joint.q_force": None,
}
#: the hardware models' and random disturbances' fields, on the hardware base
HARDWARE_FIELDS = {
    "hand_distance": 0.48, "control_dt": 1e-3, "ball.mass": 1.0, "ball.stiffness": 1000.0,
    "controller.kappa": 1.0, "controller.margin": None,
    "sensors.counts_per_rev": 4096.0, "sensors.noise_q": 1e-4, "sensors.noise_qd": 1e-3,
    "sensors.velocity_cutoff": 200.0, "actuators.delay": 0.0015, "actuators.lag": None,
    "actuators.rate_limit": None, "actuators.torque_limit": None,
    "vibration.rms": 8.0, "vibration.f_low": 30.0, "vibration.f_high": 90.0,
    "push.amplitude_low": 20.0, "push.amplitude_high": 80.0, "push.onset_low": 0.005,
    "push.onset_high": 0.01, "push.frequency": 1.0,
}
#: a 7-joint arm: the paper's fields and the redundancy resolution's
PANDA_FIELDS = {**FIELDS, "redundancy.gain": 1.0, "redundancy.damping": 0.01}
BASES = {
    "paper": (lambda: paper_scenario("hybrid_external", n_steps=STEPS), FIELDS),
    "hardware": (lambda: hardware_base(STEPS), HARDWARE_FIELDS),
    "panda": (lambda: paper_scenario("hybrid_external", arm="panda", n_steps=STEPS),
              PANDA_FIELDS),
}


def draw(rng, base, fields):
    """A few ``fields`` changed at random: mostly near their typical value, sometimes far
    off."""
    changes = {}
    for path in rng.choice(list(fields), size=rng.integers(1, 5), replace=False):
        typical = fields[path]
        kind = rng.random()
        if kind < 0.5:
            scale = np.exp(rng.normal(0.0, 0.7))  # near the paper's value
        elif kind < 0.85:
            scale = 10.0 ** rng.uniform(-4, 4)  # far off
        elif kind < 0.95:
            scale = -10.0 ** rng.uniform(-4, 2)  # negative
        else:
            scale = rng.choice([np.nan, np.inf, -np.inf, 0.0])
        if typical is None:  # a vector gain: scale the paper's whole vector
            value = np.asarray(get_path(base, path)) * scale
        else:
            value = float(typical * scale)
        changes[str(path)] = value
    return changes


@pytest.fixture(scope="module")
def engine():
    """One compiled (Summary, cost, gradient) function for all examples."""
    def cost(log_margin, sc, horizon):
        s = simulate.evaluate(set_path(sc, "controller.margin", jnp.exp(log_margin)),
                              engine="reference")
        return tuning.default_cost(s, horizon=horizon), s

    return jax.jit(jax.value_and_grad(cost, has_aux=True))


@pytest.mark.parametrize("name", list(BASES))
def test_random_scenarios_fail_validation_or_run_finite(engine, name):
    rng = np.random.default_rng(SEED)
    make, drawn = BASES[name]
    base = make()
    fields = set(drawn) | set(SCALAR_FIELDS)
    outcome = {"rejected": 0, "ran": 0, "failed_runs": 0}
    ran = []
    for example in range(EXAMPLES):
        changes = draw(rng, base, drawn)
        try:
            sc = base.replace(n_steps=STEPS, **{k.replace(".", "__"): v
                                                for k, v in changes.items()})
            validate(sc)
        except ValueError as err:
            named = re.findall(r"Scenario\.([\w.]+)", str(err))
            assert named and named[0] in fields, (example, changes, str(err))
            outcome["rejected"] += 1
            continue
        horizon = STEPS * float(sc.control_dt)
        sc = jax.tree_util.tree_map(np.asarray, sc)  # one leaf type whatever was drawn: one compile
        (value, summary), grad = engine(jnp.log(sc.controller.margin), sc, horizon)
        done = bool(summary.completed)
        for field in summary.keys():
            x = np.asarray(summary[field])
            if field == "failure_time_s":  # nan exactly when the run completed
                assert np.isnan(x) == done, (example, changes, summary)
            else:
                assert np.all(np.isfinite(x)), (example, field, changes, summary)
        assert np.isfinite(float(value)), (example, changes)
        assert np.all(np.isfinite(np.asarray(grad))), (example, changes, grad)
        ran.append((sc, summary))
        outcome["ran"] += 1
        outcome["failed_runs"] += int(not bool(summary.completed))
    print(f"property test, {name} base: {EXAMPLES} random scenarios: {outcome}")
    assert outcome["rejected"] > 0 and outcome["ran"] > 0  # both branches were exercised
    if name != "paper":
        return  # the fast engine on these bases: test_kernels' hardware leaves, test_urdf's Panda
    # the same scenarios as one batch through the fast engine (the one sweeps use)
    batch = jax.tree_util.tree_map(lambda *xs: np.stack(xs), *[sc for sc, _ in ran])
    fast = jax.jit(jax.vmap(lambda sc: simulate.evaluate(sc, engine="fast")))(batch)
    for i, (_, ref) in enumerate(ran):
        assert bool(fast.completed[i]) == bool(ref.completed), i
        np.testing.assert_allclose(fast.rms_tracking_error[i], ref.rms_tracking_error,
                                   rtol=1e-6, atol=1e-9, err_msg=str(i))
