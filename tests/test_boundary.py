"""The failure margin and the traced success boundary: against a dense grid, and the implicit
derivative against finite differences of the traced boundary.

Short horizon: under the task-space law the internal vibration drops the ball within 0.2 s
from about 35 N (50 Hz), so 0.3 s holds the boundary."""

import jax
import numpy as np
import pytest

import jaxbiman as jb
from jaxbiman import boundaries as bd
from jaxbiman.scenarios import get_path, set_path
from jaxbiman.sweep import batched_scenario

ALONG = "vibration.amplitude"
ACROSS = {"vibration.frequency": [50.0, 100.0]}
GRID = np.arange(1.0, 61.0)  # 1 N steps


@pytest.fixture(scope="module")
def base():
    return jb.paper_scenario("task_space", n_steps=300)


@pytest.fixture(scope="module")
def dense(base):
    """Summaries on the dense grid GRID x ACROSS (reference engine), shape (2, 60)."""
    conditions = {ALONG: np.tile(GRID, 2),
                  "vibration.frequency": np.repeat(ACROSS["vibration.frequency"], GRID.size)}
    batched, axes = batched_scenario(base, conditions)
    s = jax.jit(jax.vmap(lambda sc: jb.evaluate(sc, engine="reference"), in_axes=(axes,)))(
        batched)
    return jax.tree_util.tree_map(lambda x: np.asarray(x).reshape(2, GRID.size, *x.shape[1:]), s)


@pytest.fixture(scope="module")
def traced(base):
    return jb.boundary(base, ALONG, ACROSS, bracket=(1.0, 60.0), tol=1.0)


def test_margin_is_positive_exactly_while_the_run_holds(dense):
    assert dense.completed.any() and (~dense.completed).any()  # the grid spans the boundary
    np.testing.assert_array_equal(dense.margin > 0, dense.completed)
    assert np.all(dense.margin <= 1) and np.all(np.isfinite(dense.margin))


def test_margin_is_continuous_across_the_boundary(dense):
    """Holding runs' margins fall to zero linearly and failing runs' margins start at zero:
    no jump at the first failing grid value bigger than the steps of the holding side."""
    for m, ok in zip(dense.margin, dense.completed, strict=True):
        first_fail = int(np.argmin(ok))
        step = abs(m[first_fail - 1] - m[first_fail - 2])
        assert abs(m[first_fail] - m[first_fail - 1]) <= 1.5 * step


def test_boundary_equals_the_dense_grid_with_5x_fewer_rollouts(traced, dense):
    last_holding = np.array([GRID[ok].max() for ok in dense.completed])
    assert list(traced.status) == ["found", "found"]
    # the grid's boundary lies in [last holding, last holding + 1 N]
    assert np.all(np.abs(traced.critical - (last_holding + 0.5)) <= 1.0)
    assert np.all(traced.fails - traced.holds <= traced.tol)
    assert np.all(traced.margin > 0) and not traced.jump.any()  # a continuous crossing
    assert np.all(traced.rollouts * 5 <= GRID.size), traced.rollouts
    assert traced.batched_rollouts * 5 <= dense.margin.size


def test_bracket_without_a_crossing_is_reported(base):
    r = jb.boundary(base, ALONG, ACROSS, bracket=(1.0, 20.0), tol=1.0)
    assert list(r.status) == ["above", "above"] and np.all(np.isnan(r.critical))
    np.testing.assert_array_equal(r.holds, [20.0, 20.0])
    assert np.all(r.margin > 0)  # the margin at the top of the bracket, where it holds
    r = jb.boundary(base, ALONG, {"vibration.frequency": [50.0]}, bracket=(45.0, 60.0))
    assert list(r.status) == ["below"] and r.fails[0] == 45.0


def test_boundary_sensitivity_equals_finite_differences_of_the_boundary(base):
    paths = ("controller.kappa", "controller.task.a")
    tight = dict(bracket=(1.0, 60.0), tol=1e-5)
    across = {"vibration.frequency": [50.0]}
    r = jb.boundary(base, ALONG, across, **tight)
    sens = bd.sensitivity(r, base, paths)
    assert [row["path"] for row in sens["rows"]] == list(paths)
    h = 1e-3
    for row in sens["rows"]:
        value = np.asarray(get_path(base, row["path"]))
        up, down = (jb.boundary(set_path(base, row["path"], value * np.exp(s * h)), ALONG,
                                across, **tight).critical[0] for s in (1, -1))
        fd = (up - down) / (2 * h)
        assert abs(row["d_critical"][0]) > 1.0  # both gains move this boundary
        np.testing.assert_allclose(row["d_critical"][0], fd, rtol=1e-3)


@pytest.mark.parametrize("kwargs, match", [
    (dict(along="push.amplitudes"), "along = 'push.amplitudes'"),
    (dict(bracket=(5.0, 1.0)), "bracket"),
    (dict(tol=100.0), "tol = 100"),
    (dict(max_iter=0), "max_iter"),
    (dict(across={ALONG: [1.0, 2.0]}), "both traced"),
])
def test_bad_input_is_named(base, kwargs, match):
    args = dict(along=ALONG, across=ACROSS, bracket=(1.0, 60.0), tol=1.0) | kwargs
    with pytest.raises(ValueError, match=match):
        jb.boundary(base, **args)


def test_table_and_json_round_trip(traced, tmp_path):
    out = traced.save(tmp_path)
    text = (out / "boundary.txt").read_text()
    assert "vibration.frequency" in text and "found" in text
    import json
    data = json.loads((out / "boundary.json").read_text())
    np.testing.assert_allclose(data["critical"], traced.critical)
    assert data["along"] == ALONG and data["status"] == ["found", "found"]


# slow: the boundary's gain sensitivity, the derivative margin tuning follows, is checked
# against finite differences above
@pytest.mark.slow
def test_margin_tuning_pushes_the_boundary_out_within_the_box(base):
    from jaxbiman.margin_tuning import tune_margin

    r = tune_margin(base, ALONG, {"vibration.frequency": [50.0]}, ["controller.kappa"],
                    bracket=(1.0, 60.0), tol=1e-3, steps=3, learning_rate=0.2,
                    effort_weight=0.1, box=1.5)
    assert r.best_at > 0 and r.objective[r.best_at] > r.objective[0]
    assert r.critical[r.best_at, 0] > r.critical[0, 0] + 1.0  # d c / d log kappa ~ +47 N
    kappa = float(base.controller.kappa)
    assert kappa < r.best["controller.kappa"] <= 1.5 * kappa * (1 + 1e-12)  # up, in the box
    assert r.boundaries[1].critical[0] == pytest.approx(r.critical[r.best_at, 0])
    with pytest.raises(ValueError, match="steps = 0"):
        tune_margin(base, ALONG, {}, ["controller.kappa"], bracket=(1.0, 60.0), steps=0)


def test_cli_writes_the_table_json_and_figure(tmp_path, capsys):
    from jaxbiman import cli

    out = tmp_path / "b"
    assert cli.main(["--no-cache", "boundary", "--scenario", "task_space", "--steps", "300",
                     "--along", "vibration.amplitude=1:60", "--across",
                     "vibration.frequency=50,100", "--tol", "1", "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "found" in text and '"found": 2' in text
    for name in ("boundary.txt", "boundary.json", "boundary.png", "scenario.json"):
        assert (out / name).stat().st_size > 0, name
