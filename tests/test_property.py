"""Property test: random scenarios over wide ranges of every numeric field, valid and
invalid. Each one either fails validation with a ValueError naming the field, or evaluates to a
finite Summary with a finite gradient of the default tuning cost.

A few dozen seeded examples run in the suite (one compile, then milliseconds each); set
``JAXBIMAN_PROPERTY_EXAMPLES=2000`` (and another ``JAXBIMAN_PROPERTY_SEED``) for a soak.
"""

import os
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxbiman import simulate, tuning
from jaxbiman.scenarios import SCALAR_FIELDS, get_path, paper_scenario, set_path, validate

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


def draw(rng, base):
    """A few fields changed at random: mostly near their typical value, sometimes far off."""
    changes = {}
    for path in rng.choice(list(FIELDS), size=rng.integers(1, 5), replace=False):
        typical = FIELDS[path]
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


def test_random_scenarios_fail_validation_or_run_finite(engine):
    rng = np.random.default_rng(SEED)
    base = paper_scenario("hybrid_external", n_steps=STEPS)
    fields = set(FIELDS) | set(SCALAR_FIELDS)
    outcome = {"rejected": 0, "ran": 0, "failed_runs": 0}
    ran = []
    for example in range(EXAMPLES):
        changes = draw(rng, base)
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
        (value, summary), grad = engine(jnp.log(sc.controller.margin), sc, horizon)
        done = bool(summary.completed)
        for name, x in vars(summary).items():
            x = np.asarray(x)
            if name == "failure_time_s":  # nan exactly when the run completed
                assert np.isnan(x) == done, (example, changes, summary)
            else:
                assert np.all(np.isfinite(x)), (example, name, changes, summary)
        assert np.isfinite(float(value)), (example, changes)
        assert np.all(np.isfinite(np.asarray(grad))), (example, changes, grad)
        ran.append((sc, summary))
        outcome["ran"] += 1
        outcome["failed_runs"] += int(not bool(summary.completed))
    # the same scenarios as one batch through the fast engine (the one sweeps use)
    batch = jax.tree_util.tree_map(lambda *xs: np.stack(xs), *[sc for sc, _ in ran])
    fast = jax.jit(jax.vmap(lambda sc: simulate.evaluate(sc, engine="fast")))(batch)
    for i, (_, ref) in enumerate(ran):
        assert bool(fast.completed[i]) == bool(ref.completed), i
        np.testing.assert_allclose(fast.rms_tracking_error[i], ref.rms_tracking_error,
                                   rtol=1e-6, atol=1e-9, err_msg=str(i))
    print(f"property test: {EXAMPLES} random scenarios: {outcome}")
    assert outcome["rejected"] > 0 and outcome["ran"] > 0  # both branches were exercised
