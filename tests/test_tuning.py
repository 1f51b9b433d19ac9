"""Robust tuning: the batched objective, its gradient, CMA-ES on the same objective,
held-out checks and the CLI's tuned.json round trip. Short horizons throughout."""

import dataclasses
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxbiman as jb
from jaxbiman import cli, tuning, tuning_study
from jaxbiman.engine.scenarios import Scenario, get_path

PATHS = ["controller.kappa", "controller.margin"]


@pytest.fixture(scope="module")
def objective():
    base = jb.paper_scenario("hybrid_external", n_steps=60)
    train = jb.sample({"push.amplitude": (10.0, 100.0), "push.frequency": (0.2, 5.0)}, 3,
                      seed=0)
    # the reference engine: it compiles these short gradients in seconds (test_kernels checks
    # that the engines agree, test_auto_engine_* which one "auto" takes); cvar 0.5: the mean
    # of the worst two of the three conditions, so every gradient here runs through top_k
    return tuning.RobustObjective(base, PATHS, train, cvar=0.5, engine="reference")


@pytest.fixture(scope="module")
def cost_fn(objective):
    return jax.jit(objective)


def test_batched_cost_gradient_matches_central_differences(objective, cost_fn):
    """d(batch cost)/d log(gain), vmap inside value_and_grad, against central differences in
    float64 (step 1e-5 in log space), for all 7 scalar gains: to 1e-6 relative (or 1e-6 of the
    largest entry, for entries near zero)."""
    theta = objective.theta0()
    value, grad = jax.jit(jax.value_and_grad(objective))(theta)
    assert float(value) == pytest.approx(float(cost_fn(theta)), rel=1e-13)
    h = 1e-5
    scale = max(float(np.max(np.abs(g))) for g in grad.values())
    checked = 0
    for p in PATHS:
        for index in np.ndindex(np.shape(theta[p])):
            bump = jnp.zeros_like(theta[p]).at[index].set(h)
            fd = (float(cost_fn({**theta, p: theta[p] + bump}))
                  - float(cost_fn({**theta, p: theta[p] - bump}))) / (2 * h)
            ad = float(np.asarray(grad[p])[index])
            assert ad == pytest.approx(fd, rel=1e-6, abs=1e-6 * scale), (p, index)
            checked += 1
    assert checked == 7 and any(float(np.max(np.abs(g))) > 1e-4 for g in grad.values())


def test_fast_engine_gradient_equals_the_reference_and_central_differences(objective):
    """The fast engine's batched gradient, which ``gradient_engine("auto")`` picks at realistic
    batch sizes: its value and all 7 entries equal the reference engine's to 1e-9, and its two
    largest entries equal central differences of the fast engine's own cost (step 1e-5 in log
    space; the values come from the same compiled program, so one compile serves both)."""
    fast = dataclasses.replace(objective, engine="fast")
    theta = objective.theta0()
    v_ref, g_ref = jax.jit(jax.value_and_grad(objective))(theta)
    fast_value_and_grad = jax.jit(jax.value_and_grad(fast))
    v_fast, g_fast = fast_value_and_grad(theta)
    assert float(v_fast) == pytest.approx(float(v_ref), rel=1e-12)
    scale = max(float(np.max(np.abs(g))) for g in g_ref.values())
    for p in PATHS:
        np.testing.assert_allclose(np.asarray(g_fast[p]), np.asarray(g_ref[p]), rtol=1e-9,
                                   atol=1e-12 * scale, err_msg=p)
    entries = sorted(((abs(float(np.asarray(g_fast[p])[i])), p, i) for p in PATHS
                      for i in np.ndindex(np.shape(theta[p]))), reverse=True)[:2]
    h = 1e-5
    for _, p, i in entries:
        bump = jnp.zeros_like(theta[p]).at[i].set(h)
        up, down = (float(fast_value_and_grad({**theta, p: theta[p] + sign * bump})[0])
                    for sign in (1.0, -1.0))
        fd = (up - down) / (2 * h)
        assert float(np.asarray(g_fast[p])[i]) == pytest.approx(fd, rel=1e-6, abs=1e-6 * scale)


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
    # the module objective's set-up (gains, training draw, horizon, engine) and CMA-ES's
    # population of test_cma_es_lowers_*: the command builds the programs those tests build
    args = ["tune", "--param", PATHS[0], "--param", PATHS[1],
            "--train", "push.amplitude=10:100,push.frequency=0.2:5,n=3,seed=0", "--heldout",
            "push.amplitude=100:150,n=2,seed=1", "--updates", "4", "--steps-horizon", "60",
            "--compare", "cma", "--compare", "hybrid", "--population", "4", "--engine",
            "reference", "--cvar", "0.5", "--out", str(out)]
    assert cli.main(args) == 0
    printed = json.loads(capsys.readouterr().out)
    doc = json.loads((out / "tuned.json").read_text())
    assert set(doc["gains"]) == set(PATHS)
    saved = Scenario.from_dict(json.loads((out / "tuned_scenario.json").read_text()))
    loaded = jb.paper_scenario("hybrid_external", n_steps=60).with_gains(out / "tuned.json")
    for p in doc["gains"]:
        np.testing.assert_array_equal(np.asarray(get_path(loaded, p)),
                                      np.asarray(get_path(saved, p)))
    assert float(loaded.controller.kappa) != 20.0  # tuned, not the paper's
    table = json.loads((out / "heldout.json").read_text())["push.amplitude=100:150,n=2,seed=1"]
    assert set(table) == {"paper gains", "gradient (Adam)", "CMA-ES at the equal budget",
                          "Adam, then CMA-ES"}
    assert printed["equal_budget"]["cma_cost"] is not None
    hybrid = json.loads((out / "tuned_hybrid.json").read_text())
    assert hybrid["method"] == "adam+cma-es" and hybrid["phase"][0] == 0 == 1 - hybrid["phase"][-1]
    assert hybrid["budget"][-1] <= printed["equal_budget"]["forward_steps"] * (1 + 1e-9)
    for name in ("cost.png", "heldout.md", "tuned_cma.json"):
        assert (out / name).stat().st_size > 0
    assert cli.main(["sweep", "--scenario", "hybrid_external", "--gains", str(out / "tuned.json"),
                     "--axis", "push.amplitude=10,20", "--steps", "20", "--engine", "reference",
                     "--out", str(tmp_path / "sweep")]) == 0
    capsys.readouterr()
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["tune", "--param", "controller.kappa", "--train", "push.amplitude=10:100,n=2",
                  "--heldout", "push.amplitude=10:100,n=2", "--updates", "1",
                  "--steps-horizon", "10", "--out", str(tmp_path / "bad")])
    assert exit_info.value.code == 2
    assert "overlap" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exit_info:
        cli.main(["tune", "--param", "controller.kappa", "--effort-limit", "2", "--out",
                  str(tmp_path / "bad")])
    assert exit_info.value.code == 2
    assert "--effort-limit needs --train" in capsys.readouterr().err


def test_tuning_error_of_a_trajectory_does_not_depend_on_kappa():
    """The tuning cost's tracking term is the pose error, so re-reading one fixed
    trajectory with another kappa (eps_x = de_x/dt + kappa e_x recomputed) leaves the tuning
    error and the whole robust cost unchanged, while RMS ||eps_x|| changes with kappa."""
    from jaxbiman import metrics, simulate

    sc = jb.paper_scenario("hybrid_external", n_steps=80)
    log = simulate.rollout(sc, engine="reference")
    kappa = float(sc.controller.kappa)
    ed_x = log.eps_x - kappa * log.e_x
    summaries = [metrics.summarise(log._replace(eps_x=ed_x + k * log.e_x))
                 for k in (kappa, 3.0 * kappa, kappa / 4.0)]
    eps = [float(np.mean(s.rms_tracking_error)) for s in summaries]
    assert eps[1] > 1.5 * eps[0] and eps[2] < eps[0]  # the kappa-dependent measure moves
    for s in summaries[1:]:
        np.testing.assert_array_equal(np.asarray(s.rms_pose_error_m),
                                      np.asarray(summaries[0].rms_pose_error_m))
        assert float(tuning.tracking_cost(s)) == float(tuning.tracking_cost(summaries[0]))
        assert float(tuning.robust_cost(s, sc)) == float(tuning.robust_cost(summaries[0], sc))
    # the pose error is RMS ||[x - x*; w e_R]||, from the log directly
    w = metrics.ORIENTATION_WEIGHT
    pose = np.sqrt(np.mean(np.sum(np.asarray(log.e_x[:, :, :3]) ** 2, -1)
                           + w**2 * np.sum(np.asarray(log.e_x[:, :, 3:]) ** 2, -1), axis=0))
    np.testing.assert_allclose(np.asarray(summaries[0].rms_pose_error_m), pose, rtol=1e-12)
    assert float(tuning.tracking_cost(summaries[0])) == pytest.approx(1e3 * pose.mean())


def test_batched_runs_equal_separate_runs(objective):
    """descend_runs: R runs in one compiled call, each with its own learning rate, start and
    training draw, equal R separate descents (own Adam state and gradient clip per run)."""
    draw = jb.sample({"push.amplitude": (10.0, 100.0), "push.frequency": (0.2, 5.0)}, 3, seed=4)
    trains = {p: np.stack([objective.train[p], draw[p]]) for p in objective.train}
    starts = tuning_study.random_starts(objective, [0, 7], 0.2)
    runs = tuning.descend_runs(objective, steps=2, learning_rates=[0.05, 0.2], starts=starts,
                               trains=trains)
    assert not np.allclose(starts["controller.kappa"][0], starts["controller.kappa"][1])
    for r, lr in enumerate((0.05, 0.2)):
        obj = tuning.RobustObjective(objective.base, PATHS, {p: v[r] for p, v in trains.items()},
                                     cvar=objective.cvar, engine="reference")
        alone = tuning.descend_runs(obj, steps=2, learning_rates=[lr],
                                    starts={p: v[r:r + 1] for p, v in starts.items()})[0]
        np.testing.assert_allclose(runs[r].cost, alone.cost, rtol=1e-10)
        for p in PATHS:
            np.testing.assert_allclose(runs[r].params[p], alone.params[p], rtol=1e-10)
    assert runs[0].cost[-1] != runs[1].cost[-1]


def test_cma_es_tells_what_it_evaluated_and_caps_its_step(objective, cost_fn):
    """Candidates are projected into the box, evaluated and told there (so every
    recorded gain set is inside the box), the step size never exceeds the cap (a quarter of
    the box width by default), and batched runs equal separate ones seed by seed."""
    pytest.importorskip("evosax")
    from jaxbiman import cmaes

    base = objective.base
    bounds = {p: (np.asarray(get_path(base, p)) / 1.5, np.asarray(get_path(base, p)) * 1.5)
              for p in PATHS}
    boxed = tuning.RobustObjective(base, PATHS, objective.train, bounds=bounds,
                                   cvar=objective.cvar, engine="reference")
    runs = cmaes.tune_cma_runs(boxed, generations=3, population=4, sigmas=[2.0, 2.0],
                               seeds=[0, 1])
    cap = 2 * np.log(1.5) / 4
    for res in runs:
        assert np.all(res.trace["sigma"] <= cap + 1e-12)
        for p, (lo, hi) in bounds.items():
            assert np.all(res.params[p] >= lo * (1 - 1e-12))
            assert np.all(res.params[p] <= hi * (1 + 1e-12))
    alone = cmaes.tune_cma(boxed, generations=3, population=4, sigma=2.0, seed=1)
    np.testing.assert_allclose(runs[1].cost, alone.cost, rtol=1e-10)
    assert not np.allclose(runs[0].cost, runs[1].cost)
    assert cmaes.default_population(19) == 12
    with pytest.raises(ValueError, match="sigma_max"):
        cmaes.tune_cma(boxed, generations=1, population=4, sigma_max=0.0)


def test_heldout_table_batches_scenarios_and_reports_kappa_free_errors(objective):
    """heldout_table evaluates every scenario x condition in one call; its numbers are those
    of separate evaluations, and it reports pose and position errors beside eps_x."""
    from jaxbiman import simulate

    base = objective.base
    other = base.with_gains({"controller.kappa": 35.0})
    held = {"push.amplitude": np.array([30.0, 70.0]), "push.frequency": np.array([1.0, 3.0])}
    table = tuning.heldout_table({"paper": base, "kappa 35": other}, held, engine="reference")
    for label, sc in (("paper", base), ("kappa 35", other)):
        alone = [simulate.evaluate(sc.replace(push__amplitude=a, push__frequency=f),
                                   engine="reference")
                 for a, f in zip(held["push.amplitude"], held["push.frequency"], strict=True)]
        errors = [1e3 * float(np.mean(s.rms_pose_error_m)) for s in alone]
        row = table[label]
        assert set(tuning.HELDOUT_COLUMNS) <= set(row)
        assert row["mean_error_mm"] == pytest.approx(np.mean(errors), rel=1e-10)
        assert row["worst_error_mm"] == pytest.approx(np.max(errors), rel=1e-10)
        eps = [float(np.mean(s.rms_tracking_error)) for s in alone]
        assert row["mean_eps_x"] == pytest.approx(np.mean(eps), rel=1e-10)
    assert "pose error" in tuning_study.format_heldout({"held": table})


def test_auto_engine_takes_the_gradient_that_finishes_first(objective):
    """tuning.gradient_engine: "auto" is the engine whose predicted compile + run is shorter
    (the fast one for tune_robust's 20 updates at 16 conditions x the paper horizon, and from
    two updates at 64; the reference for small batches or short horizons, which never repay
    the fast gradient's compile); an explicit engine is kept; an unknown one is refused."""
    ge, times = tuning.gradient_engine, tuning.gradient_times
    assert ge("auto", 21, 16, 4800) == "fast"
    assert ge("auto", 7, 3, 60) == "reference"
    assert ge("auto", 1000, 4, 4800) == "reference"  # small batch: never faster
    assert ge("auto", 21, 16, 300) == "reference"  # the compile is not repaid
    assert ge("auto", 1, 64, 4800) == "reference" and ge("auto", 3, 64, 4800) == "fast"
    for work in [(21, 16, 4800), (3, 64, 4800), (7, 3, 60), (50, 32, 1200)]:
        t = times(*work)
        assert ge("auto", *work) == min(t, key=lambda e: t[e][0] + t[e][1])
    (c_ref, r_ref), (c_fast, r_fast) = times(21, 16, 4800)["reference"], times(21, 16, 4800)["fast"]
    assert c_fast > 5 * c_ref and r_ref > 1.5 * r_fast  # the fast gradient: slow compile, fast run
    assert ge("fast", 1, 1, 1) == "fast" and ge("reference", 10**3, 10**3, 10**3) == "reference"
    with pytest.raises(ValueError, match="engine = 'turbo' is not allowed: one of"):
        ge("turbo", 1, 1, 1)
    with pytest.raises(ValueError, match="RobustObjective: engine = 'turbo'"):
        tuning.RobustObjective(objective.base, PATHS, objective.train, engine="turbo")


def test_gradient_costs_are_the_committed_measurements():
    """tuning.GRADIENT_COSTS, which the engine choice runs on, are the mean compile and the
    least-squares run-time line of benchmarks/gradient_routes.json, to the printed digits."""
    stored = Path(__file__).parents[1] / "benchmarks" / "gradient_routes.json"
    rows = json.loads(stored.read_text())["settings"]["default"]["engines"]
    assert {r["steps"] for r in rows} == {tuning.COST_STEPS}
    batch = np.array([r["batch"] for r in rows], float)
    for engine, cost in tuning.GRADIENT_COSTS.items():
        run = np.array([r[f"{engine}_update"]["run_s"] for r in rows])
        fixed, per = np.linalg.lstsq(np.stack([np.ones_like(batch), batch], 1), run,
                                     rcond=None)[0]
        compile_s = np.mean([r[f"{engine}_update"]["compile_s"] for r in rows])
        assert cost.compile_s == pytest.approx(compile_s, abs=0.05), engine
        assert cost.fixed_s == pytest.approx(fixed, abs=0.05), engine
        assert cost.per_rollout_s == pytest.approx(per, abs=0.005), engine


def test_step_rejection_goes_back_to_the_best_iterate_with_half_the_step(objective):
    """descend_runs(reject=...): an iterate costlier than the run's best (here: any increase)
    is undone, the run restarts from its best iterate with half the step, and the returned
    gains are the best iterate's. The step is far too large on purpose."""
    res = tuning.descend_runs(objective, steps=6, learning_rates=[8.0], reject=0.0)[0]
    rejected, lr = res.trace["rejected"], res.trace["learning_rate"]
    assert rejected.any() and res.method == "adam+reject"
    for i in np.flatnonzero(rejected):
        assert res.cost[i] > np.min(res.cost[:i])
        if i + 1 < len(lr):
            assert lr[i + 1] == pytest.approx(lr[i] / 2)
    k = int(np.argmin(res.cost))
    for p in PATHS:
        np.testing.assert_allclose(np.asarray(get_path(res.scenario, p)), res.params[p][k],
                                   rtol=1e-12)
    # engine="auto" (the default): far too little work to repay the fast gradient's compile
    plain = tuning.descend_runs(dataclasses.replace(objective, engine="auto"), steps=6,
                                learning_rates=[8.0])[0]
    assert res.engine == plain.engine == "reference"
    assert plain.method == "adam" and not plain.trace["rejected"].any()
    np.testing.assert_allclose(plain.cost[:2], res.cost[:2], rtol=1e-12)  # same first step


def test_replicated_study_table_reports_compile_time_and_engine_beside_wall_time():
    """format_replicated on the stored study (docs/tuning/main.json, written before runs
    carried their compile time and engine): those cells read "-"; once a run carries them,
    its method's row shows them beside the budget and the wall time."""
    import pathlib

    def method_rows(study):
        lines = tuning_study.format_replicated(study).splitlines()
        at = next(i for i, line in enumerate(lines) if line.startswith("| method |"))
        assert "wall time per run" in lines[at]
        assert lines[at].endswith("| compile (s, once for all runs) | engine |")
        rows = lines[at + 2: lines.index("", at)]
        return {line.split("|")[1].strip(): line for line in rows}

    doc = json.loads((pathlib.Path(__file__).parents[1] / "docs/tuning/main.json").read_text())
    rows = method_rows(doc)
    assert rows["gradient"].endswith("| - | - |") and rows["paper gains"].endswith("| - | - |")
    for run in doc["runs"]:
        run.update(compile_seconds=267.4 if run["method"] == "gradient" else 68.7,
                   engine="fast")
    rows = method_rows(doc)
    assert rows["gradient"].endswith("| 267 | fast |")
    assert rows["cma-es"].endswith("| 69 | fast |")


def test_a_replicated_study_runs_end_to_end_in_the_stored_study_s_format(objective):
    """The tuning study of notebook 03 and sweeps/tune_robust.py, tiny, on this module's
    objective: step sizes chosen on the training draw, the gradient's quality check, both
    methods on two draws at an equal budget (the backward step's price measured on these
    runs) and a step-rejection variant merged beside them. Its documents carry every field
    the committed study (docs/tuning, which the notebook reads) carries, and the notebook's
    tables and figures read them."""
    pytest.importorskip("evosax")
    import pathlib

    import matplotlib

    matplotlib.use("Agg")
    from jaxbiman import plots

    draw = jb.sample({"push.amplitude": (10.0, 100.0), "push.frequency": (0.2, 5.0)}, 3, seed=4)
    held = {"held": {"push.amplitude": np.array([30.0, 70.0]),
                     "push.frequency": np.array([1.0, 3.0])}}
    steps = tuning_study.step_sizes(objective, objective.train, learning_rates=(0.05, 0.2),
                                    sigmas=(0.3,), seeds=(0, 1), steps=2, population=4)
    assert set(steps["gradient"]) == {0.05, 0.2} and len(steps["cma-es"][0.3]) == 2
    assert steps["best_learning_rate"] == min(steps["gradient"], key=steps["gradient"].get)
    check = tuning_study.gradient_check(objective, steps=(1e-3,), profile=[0.0])
    assert check["slope_fd"][1e-3] == pytest.approx(check["slope_ad"], rel=1e-4)
    assert check["profile_cost"][0] == pytest.approx(check["cost"], rel=1e-12)
    # three updates' budget: after the hybrid's one update, two updates' worth is left for
    # CMA-ES, more than a generation (1 + 4 evaluations) whenever a backward step costs at
    # least 1.5 forward steps (reverse mode costs several), so the timing cannot starve it
    main = tuning_study.replicate(objective, [objective.train, draw], held, seeds=(0,),
                                  steps=3, learning_rate=0.2, population=4,
                                  heldout_engine="reference", fractions=(0.5, 1.0),
                                  hybrid={"gradient_steps": 1, "sigma": 0.1})
    timing = main["settings"]["timing"]
    assert timing["runs"] == 2 and timing["forward_s"] > 0 and timing["backward_cost"] >= 0
    methods = ("gradient", "cma-es", "hybrid", "gradient@0.5", "cma-es@0.5", "hybrid@0.5")
    by_method = {m: [r for r in main["runs"] if r["method"] == m] for m in methods}
    assert all(len(v) == 2 for v in by_method.values()), {m: len(v) for m, v in by_method.items()}
    for r in main["runs"]:  # each method's best gain set within its share of the budget
        assert r["budget"] <= r["fraction"] * main["settings"]["budget"] * (1 + 1e-9)
        assert r["train_cost"] == min(r["cost_history"][: r["best_at"] + 1])
        assert r["budget_history"][r["best_at"]] <= r["budget"]
    for whole, half in zip(by_method["hybrid"], by_method["hybrid@0.5"], strict=True):
        assert whole["gains"] != half["gains"] or whole["best_at"] == half["best_at"]
        assert whole["train_cost"] <= half["train_cost"]
        # gradient (two iterates), then CMA-ES from the better of them: its first point is
        # that iterate re-evaluated, and its budget runs on from the gradient's
        g = whole["cost_history"][:2]
        assert whole["cost_history"][2] == pytest.approx(min(g), rel=1e-12)
        assert np.all(np.diff(whole["budget_history"]) > 0)
        assert np.all(np.diff(whole["cost_history"][2:]) <= 0)
    variant = tuning_study.replicate(objective, [objective.train], held, seeds=(0,), steps=1,
                                     learning_rate=8.0, reject=0.0, cma=False,
                                     backward_cost=main["settings"]["backward_cost"],
                                     heldout_engine="reference")
    assert {r["method"] for r in variant["runs"]} == {"gradient"}
    (run,) = variant["runs"]  # a step far too large: the best gain set is not the last one
    assert run["train_cost"] == min(run["cost_history"]) < run["final_cost"]
    labels = tuning_study.fraction_labels({"gradient": "Adam", "cma-es": "CMA-ES",
                                           "hybrid": "hybrid"}, (0.5, 1.0))
    assert labels["cma-es@0.5"] == "CMA-ES at 0.5 of the budget" and len(labels) == 6
    merged = tuning_study.merge_studies([(main, labels), (variant, {"gradient": "reject"})])
    assert [r["method"] for r in merged["runs"]].count("reject") == 1
    assert set(merged["settings"]["parts"]) == set(labels.values()) | {"reject"}
    stored = pathlib.Path(__file__).parents[1] / "docs" / "tuning"
    for name, doc in (("main", main), ("capped", main), ("steps", steps),
                      ("gradient_check", check)):
        committed = json.loads((stored / f"{name}.json").read_text())
        assert set(committed) <= set(doc), name
        if name in ("main", "capped"):
            assert set(committed["settings"]) <= set(doc["settings"])
            assert set(committed["runs"][0]) <= set(doc["runs"][0])
            group = next(iter(committed["paper"]))
            assert set(committed["paper"][group]) <= set(doc["paper"]["held"])
    fig = plots.fig_heldout_budget(main["runs"], main["settings"]["budget"], main["paper"],
                                   {m: [f"{m}@0.5", m] for m in ("gradient", "hybrid")})
    assert len(fig.axes[0].lines) >= 3  # two methods and the paper gains' level
    table = tuning_study.format_replicated(merged, "tiny")
    assert all(m in table for m in ("Adam", "CMA-ES", "reject", "then CMA-ES from each run"))
    agg = tuning_study.aggregate(merged)
    assert set(agg) == set(labels.values()) | {"reject"} and "held/mean_error_mm" in agg["Adam"]
    full = [r for r in merged["runs"] if r["fraction"] == 1.0]
    fig = plots.fig_tuning_runs(full, merged["settings"]["budget"], "tiny")
    assert len(fig.axes[0].lines) >= 5
    first = {r["method"]: r["gains"] for r in full if r["draw"] == 0}
    fig = plots.fig_gain_changes({p: get_path(objective.base, p) for p in PATHS}, first)
    assert len(fig.axes[0].patches) == 4 * 7  # a bar per method and log-gain


def test_robust_tuning_lowers_the_worst_conditions_cost_and_reports_held_out(objective):
    """tune_robust on the module objective's set-up (its gains, training draw and cvar: the
    worst two of three conditions): the batch cost falls; the held-out table reports every
    gain set on every condition; training values of unequal lengths are refused by name."""
    base, train = objective.base, objective.train
    res = tuning.tune_robust(base, PATHS, train, steps=2, learning_rate=0.1, cvar=0.5)
    assert res.cost[-1] < res.cost[0] and np.all(np.isfinite(res.cost))
    assert res.engine == "reference"  # "auto" at this size
    from jaxbiman import simulate

    alone = [base.replace(push__amplitude=a, push__frequency=f)
             for a, f in zip(train["push.amplitude"], train["push.frequency"], strict=True)]
    costs = [float(tuning.robust_cost(simulate.evaluate(sc, engine="reference"), sc))
             for sc in alone]
    assert res.cost[0] == pytest.approx(np.mean(sorted(costs)[1:]), rel=1e-10)  # worst two
    held = {"push.amplitude": np.array([30.0, 70.0]), "push.frequency": np.array([1.0, 3.0])}
    table = tuning.heldout_table({"paper": base, "tuned": res.scenario}, held, engine="reference")
    for row in table.values():
        assert row["conditions"] == 2 and 0.0 <= row["success_rate"] <= 1.0
    with pytest.raises(ValueError, match="same number of values"):
        tuning.tune_robust(base, PATHS, {"push.amplitude": [1.0, 2.0], "push.frequency": [1.0]})


def test_the_effort_cap_is_a_smooth_wall_at_a_multiple_of_each_condition_s_paper_effort(
        objective):
    """``effort_limit``: each training condition's effort rate is capped at that multiple of
    the initial gains' there (a forward batch; compared here with each condition's own
    rollout), and the cost pays ``barrier_weight`` x softplus(log(rate / cap) / width): ln 2
    x 10 at the cap, about 10 x 1 / width a log-unit past it, nearly nothing a log-unit
    below."""
    capped = dataclasses.replace(objective, effort_limit=1.5, effort_weight=0.0)
    caps = np.asarray(capped.effort_caps())
    conditions = [_condition(objective, k) for k in range(objective.conditions)]
    summaries = [jb.evaluate(sc, engine="reference") for sc in conditions]
    rates = [float(tuning.effort_rate(s)) for s in summaries]
    np.testing.assert_allclose(caps, 1.5 * np.asarray(rates), rtol=1e-12)
    sc = objective.base
    s = jb.evaluate(sc, engine="reference")
    rate = float(tuning.effort_rate(s))
    free = float(tuning.robust_cost(s, sc, effort_weight=0.0))
    barrier = [float(tuning.robust_cost(s, sc, effort_weight=0.0, effort_cap=rate * f)) - free
               for f in (1.0, np.e ** -1, np.e)]
    w = tuning.EFFORT_CAP_WIDTH
    assert barrier == pytest.approx([10 * np.log(2), 10 / w, 10 * np.log1p(np.exp(-1 / w))],
                                    rel=1e-9)
    # the objective adds it condition by condition (cvar 0.5: the worst two of three)
    with_caps = float(capped(capped.theta0()))
    per = [float(tuning.robust_cost(s, sc, effort_weight=0.0, effort_cap=c))
           for s, sc, c in zip(summaries, conditions, caps, strict=True)]
    assert with_caps == pytest.approx(np.mean(sorted(per)[-2:]), rel=1e-10)
    with pytest.raises(ValueError, match="effort_limit"):
        dataclasses.replace(objective, effort_limit=0.0)


def _condition(objective, k):
    """The objective's base scenario at its k-th training condition."""
    sc = objective.base
    for p, v in objective.train.items():
        sc = sc.replace(**{p.replace(".", "__"): float(v[k])})
    return sc


def test_line_searches_count_every_evaluation_in_the_budget(objective, cost_fn):
    """descend_runs' backtracking line search: Adam's direction with optax's Armijo search
    lowers the cost within its step cap; each trial is a cost evaluation added to the run's
    forward steps, so the budget counts what the search spent. (L-BFGS's zoom search shares
    this accounting, its trials also counted backward; its update compiles a gradient inside
    a loop, too long for this suite.)"""
    per = objective.steps_per_evaluation
    two = tuning_study.random_starts(objective, [0, 1], 0.3)  # two runs: per-run counts
    for kind in ("backtracking",):
        runs = tuning.descend_runs(objective, steps=2, learning_rates=[0.5, 0.5], starts=two,
                                   linesearch=kind, linesearch_steps=6)
        for res in runs:
            searched = res.trace["linesearch"]
            assert searched[0] == 0 and np.all(searched[1:] >= 1), (kind, searched)
            np.testing.assert_array_equal(res.forward_steps,
                                          per * (np.arange(1, 4) + np.cumsum(searched)))
            backward = per * (np.arange(1, 4) + (np.cumsum(searched) if kind == "lbfgs" else 0))
            np.testing.assert_array_equal(res.backward_steps, backward)
            assert res.cost[-1] < res.cost[0], (kind, res.cost)
            tuned = {p: jnp.log(jnp.asarray(res.params[p][-1])) for p in PATHS}
            assert float(cost_fn(tuned)) == pytest.approx(res.cost[-1], rel=1e-12)
    assert res.method == "adam+backtracking"
    # a budget ends the descent once no run can afford another evaluation (forward steps,
    # a backward step priced 1; the same two runs, so the same programs)
    short = tuning.descend_runs(objective, steps=5, learning_rates=[0.5, 0.5], starts=two,
                                linesearch="backtracking", linesearch_steps=6,
                                budget=5 * per, backward_cost=1.0)
    spent = np.array([r.budget(1.0) for r in short])  # (runs, points)
    assert spent.shape[1] < 6 and np.all(spent[:, -1] + 2 * per > 5 * per)  # none can go on
    assert spent[:, -2].min() + 2 * per <= 5 * per  # one point earlier, one could
    with pytest.raises(ValueError, match="linesearch"):
        tuning.descend_runs(objective, steps=1, linesearch="newton")
    with pytest.raises(ValueError, match="one learning rate"):
        tuning.descend_runs(objective, steps=1, learning_rates=[0.1, 0.2],
                            starts={p: jnp.stack([v, v]) for p, v in
                                    objective.theta0().items()},
                            linesearch="backtracking")
