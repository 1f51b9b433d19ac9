"""Robust tuning (issue 10): the batched objective, its gradient, CMA-ES on the same objective,
held-out checks and the CLI's tuned.json round trip. Short horizons throughout."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxbiman as jb
from jaxbiman import cli, tuning, tuning_study
from jaxbiman.scenarios import Scenario, get_path

PATHS = ["controller.kappa", "controller.margin"]


@pytest.fixture(scope="module")
def objective():
    base = jb.paper_scenario("hybrid_external", n_steps=60)
    train = jb.sample({"push.amplitude": (10.0, 100.0), "push.frequency": (0.2, 5.0)}, 3,
                      seed=0)
    return tuning.RobustObjective(base, PATHS, train)


@pytest.fixture(scope="module")
def cost_fn(objective):
    return jax.jit(objective)


def test_batched_cost_gradient_matches_central_differences(objective, cost_fn):
    """d(batch cost)/d log(gain), vmap inside value_and_grad, against central differences in
    float64 (step 1e-5 in log space), for all 7 scalar gains: to 1e-6 relative."""
    theta = objective.theta0()
    value, grad = jax.jit(jax.value_and_grad(objective))(theta)
    assert float(value) == pytest.approx(float(cost_fn(theta)), rel=1e-13)
    h = 1e-5
    checked = 0
    for p in PATHS:
        for index in np.ndindex(np.shape(theta[p])):
            bump = jnp.zeros_like(theta[p]).at[index].set(h)
            fd = (float(cost_fn({**theta, p: theta[p] + bump}))
                  - float(cost_fn({**theta, p: theta[p] - bump}))) / (2 * h)
            ad = float(np.asarray(grad[p])[index])
            assert ad == pytest.approx(fd, rel=1e-6, abs=1e-10), (p, index)
            checked += 1
    assert checked == 7 and any(float(np.max(np.abs(g))) > 1e-4 for g in grad.values())


def test_population_is_the_objective_member_by_member(objective, cost_fn):
    theta = objective.theta0()
    offsets = jnp.array([0.0, 0.2, -0.3])
    thetas = {p: v[None] + offsets.reshape((3,) + (1,) * v.ndim) for p, v in theta.items()}
    together = np.asarray(jax.jit(objective.population)(thetas))
    alone = [float(cost_fn({p: v[i] for p, v in thetas.items()})) for i in range(3)]
    np.testing.assert_allclose(together, alone, rtol=1e-12)
    assert len(set(np.round(together, 9))) == 3  # the members really differ


def test_cma_es_lowers_the_training_cost_and_counts_its_budget(objective, cost_fn):
    pytest.importorskip("evosax")
    from jaxbiman import cmaes

    res = cmaes.tune_cma(objective, generations=3, population=4, seed=0)
    assert res.method == "cma-es" and res.cost.shape == (4,)
    assert res.cost[-1] < res.cost[0]
    assert np.all(np.diff(res.cost) <= 0)  # best so far
    # the reported best is what the returned gains really cost
    tuned = {p: jnp.log(jnp.asarray(get_path(res.scenario, p))) for p in PATHS}
    assert float(cost_fn(tuned)) == pytest.approx(res.cost[-1], rel=1e-12)
    b, n = objective.conditions, objective.base.n_steps
    np.testing.assert_array_equal(res.forward_steps, b * n * (1 + 4 * np.arange(4)))
    assert np.all(res.backward_steps == 0)
    assert cmaes.generations_for_budget(objective, b * n * (1 + 4 * 5) + 1, 4) == 5
    with pytest.raises(ValueError, match="population"):
        cmaes.tune_cma(objective, population=1)


def test_objective_refuses_bad_set_ups(objective):
    base, train = objective.base, objective.train
    with pytest.raises(ValueError, match="both tuned and a training condition"):
        tuning.RobustObjective(base, ["push.amplitude"], {"push.amplitude": [10.0, 20.0]})
    with pytest.raises(ValueError, match="cvar"):
        tuning.RobustObjective(base, PATHS, train, cvar=1.5)
    with pytest.raises(ValueError, match="effort_weight"):
        tuning.RobustObjective(base, PATHS, train, effort_weight=-1.0)
    with pytest.raises(ValueError, match="overlap in 1"):
        tuning_study.check_disjoint(base, train, {"push.amplitude": train["push.amplitude"][:1],
                                                  "push.frequency": train["push.frequency"][:1]})
    # another seed of the same box: disjoint
    tuning_study.check_disjoint(base, train, jb.sample(
        {"push.amplitude": (10.0, 100.0), "push.frequency": (0.2, 5.0)}, 3, seed=1))
    with pytest.raises(ValueError, match=r"Scenario.controller.margin: a gain of shape \(2,\)"):
        base.with_gains({"controller.margin": [1.0, 2.0]})


def test_cli_robust_tune_writes_gains_that_load_back(tmp_path, capsys):
    """tuned.json round-trips into Scenario.with_gains and sweep --gains; held-out tables for
    paper, gradient and CMA-ES gains; an overlapping held-out set is one line, exit 2."""
    pytest.importorskip("evosax")
    out = tmp_path / "tune"
    args = ["tune", "--param", "controller.kappa", "--param", "controller.task.q_force",
            "--train", "push.amplitude=10:100,n=2", "--heldout",
            "push.amplitude=100:150,n=2,seed=1", "--steps", "1", "--steps-horizon", "30",
            "--compare", "cma", "--population", "2", "--out", str(out)]
    assert cli.main(args) == 0
    printed = json.loads(capsys.readouterr().out)
    doc = json.loads((out / "tuned.json").read_text())
    assert set(doc["gains"]) == {"controller.kappa", "controller.task.q_force"}
    saved = Scenario.from_dict(json.loads((out / "tuned_scenario.json").read_text()))
    loaded = jb.paper_scenario("hybrid_external", n_steps=30).with_gains(out / "tuned.json")
    for p in doc["gains"]:
        np.testing.assert_array_equal(np.asarray(get_path(loaded, p)),
                                      np.asarray(get_path(saved, p)))
    assert float(loaded.controller.kappa) != 20.0  # tuned, not the paper's
    table = json.loads((out / "heldout.json").read_text())["push.amplitude=100:150,n=2,seed=1"]
    assert set(table) == {"paper gains", "gradient (Adam)", "CMA-ES at the equal budget"}
    assert printed["equal_budget"]["cma_cost"] is not None
    for name in ("cost.png", "heldout.md", "tuned_cma.json"):
        assert (out / name).stat().st_size > 0
    assert cli.main(["sweep", "--scenario", "hybrid_external", "--gains", str(out / "tuned.json"),
                     "--axis", "push.amplitude=10,20", "--steps", "20", "--engine", "reference",
                     "--out", str(tmp_path / "sweep")]) == 0
    capsys.readouterr()
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["tune", "--param", "controller.kappa", "--train", "push.amplitude=10:100,n=2",
                  "--heldout", "push.amplitude=10:100,n=2", "--steps", "1",
                  "--steps-horizon", "10", "--out", str(tmp_path / "bad")])
    assert exit_info.value.code == 2
    assert "overlap" in capsys.readouterr().err
