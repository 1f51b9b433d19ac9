"""The failure margin and the traced success boundary: against a dense grid, and the implicit
derivative against finite differences of the traced boundary.

Short horizon: under the task-space law the internal vibration drops the ball within 0.2 s
from about 35 N (50 Hz), so 0.3 s holds the boundary."""

import jax
import numpy as np
import pytest

import jaxbiman as jb
from jaxbiman import boundaries as bd
from jaxbiman.engine.scenarios import get_path, set_path
from jaxbiman.studies.sweep import batched_scenario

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
    np.testing.assert_array_equal(dense.failure_margin > 0, dense.completed)
    assert np.all(dense.failure_margin <= 1) and np.all(np.isfinite(dense.failure_margin))


def test_margin_is_continuous_across_the_boundary(dense):
    """Holding runs' margins fall to zero linearly and failing runs' margins start at zero:
    no jump at the first failing grid value bigger than the steps of the holding side."""
    for m, ok in zip(dense.failure_margin, dense.completed, strict=True):
        first_fail = int(np.argmin(ok))
        step = abs(m[first_fail - 1] - m[first_fail - 2])
        assert abs(m[first_fail] - m[first_fail - 1]) <= 1.5 * step


def test_boundary_equals_the_dense_grid_with_5x_fewer_rollouts(traced, dense):
    last_holding = np.array([GRID[ok].max() for ok in dense.completed])
    assert list(traced.status) == ["found", "found"]
    # the grid's boundary lies in [last holding, last holding + 1 N]
    assert np.all(np.abs(traced.critical - (last_holding + 0.5)) <= 1.0)
    assert np.all(traced.fails - traced.holds <= traced.tol)
    assert np.all(traced.failure_margin > 0) and not traced.jump.any()  # a continuous crossing
    assert np.all(traced.rollouts * 5 <= GRID.size), traced.rollouts
    assert traced.batched_rollouts * 5 <= dense.failure_margin.size


def test_bracket_without_a_crossing_is_reported(base):
    r = jb.boundary(base, ALONG, ACROSS, bracket=(1.0, 20.0), tol=1.0)
    assert list(r.status) == ["above", "above"] and np.all(np.isnan(r.critical))
    np.testing.assert_array_equal(r.holds, [20.0, 20.0])
    assert np.all(r.failure_margin > 0)  # the margin at the top of the bracket, where it holds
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


def test_boundary_tuning_pushes_the_boundary_out_within_the_box(base):
    from jaxbiman.studies.boundary_tuning import tune_boundary

    r = tune_boundary(base, ALONG, {"vibration.frequency": [50.0]}, ["controller.kappa"],
                    bracket=(1.0, 60.0), tol=1e-3, steps=3, learning_rate=0.2,
                    effort_weight=0.1, box=1.5)
    assert r.best_at > 0 and r.objective[r.best_at] > r.objective[0]
    assert r.critical[r.best_at, 0] > r.critical[0, 0] + 1.0  # d c / d log kappa ~ +47 N
    kappa = float(base.controller.kappa)
    assert kappa < r.best["controller.kappa"] <= 1.5 * kappa * (1 + 1e-12)  # up, in the box
    assert r.boundaries[1].critical[0] == pytest.approx(r.critical[r.best_at, 0])
    with pytest.raises(ValueError, match="steps = 0"):
        tune_boundary(base, ALONG, {}, ["controller.kappa"], bracket=(1.0, 60.0), steps=0)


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


# The root search itself, on plain margin functions of one parameter x (no rollout): each takes
# x (2, N) and returns the margin and its slope d margin / d x, both (2, N). The bracket's low
# end holds, so the failure lies towards larger x.

def _cliff(c, m0=1.0, slope=-0.1):
    """A jump: the margin falls gently (m0 at x = 0, slope per unit x) and drops to the
    failing side's overshoot, -1e-4, at x = c (a run that goes unstable within one step)."""
    c = np.asarray(c, float)
    return lambda x: (np.where(x < c, m0 + slope * x, -1e-4),
                      np.where(x < c, slope, 0.0) + 0 * x)


def _recorded(margin):
    """``margin`` that keeps every x it is called with."""
    calls = []

    def run(x):
        calls.append(np.array(x, float))
        return margin(x)
    return run, calls


def test_a_continuous_crossing_is_found_and_not_a_jump():
    c = np.array([0.1234, 0.5, 0.8765])
    r = bd.trace_crossings(lambda x: (c - x, -1.0 + 0 * x), 3, (0.0, 1.0), 1e-3)
    assert list(r["status"]) == ["found"] * 3 and not r["jump"].any()
    np.testing.assert_allclose(r["critical"], c, atol=1e-12)
    assert r["iterations"] == 1  # a linear margin: Newton closes the bracket at once


def test_a_crossing_whose_margin_rises_at_the_holding_point_is_a_jump():
    """The margin is small but rising wherever the trace looks (a sawtooth of period 1e-4
    between 1e-6 and 1e-3), then drops to failing at c: its Newton root from the holding point
    lies behind it (towards the holding side), so the crossing is no continuous one, however
    small the margin is against |slope| x the final bracket."""
    c = 0.4567
    margin = lambda x: (np.where(x < c, 1e-6 + 10.0 * np.mod(x, 1e-4), -1e-4),
                        np.where(x < c, 10.0, 0.0))
    r = bd.trace_crossings(margin, 1, (0.0, 1.0), 1e-3)
    assert list(r["status"]) == ["found"] and r["holds"][0] < c <= r["fails"][0]
    width = r["fails"] - r["holds"]
    assert r["slope"][0] > 0 and r["failure_margin"][0] <= 2 * abs(r["slope"][0]) * width[0]
    assert r["jump"][0], ("reported continuous", r["failure_margin"], r["slope"], width)
    falling = bd.trace_crossings(_cliff([c]), 1, (0.0, 1.0), 1e-3)  # a falling margin's jump
    assert list(falling["status"]) == ["found"] and falling["jump"][0]


def test_a_jump_crossing_closes_by_trisection_in_log3_iterations():
    """At a jump Newton from the holding end predicts a root far past the bracket (m / |s| =
    10 against a bracket of 1), so every iteration trisects: ceil(log3(1 / tol)) = 7."""
    c = np.array([0.1234, 0.3721, 0.5, 0.777])
    r = bd.trace_crossings(_cliff(c), c.size, (0.0, 1.0), 1e-3)
    assert list(r["status"]) == ["found"] * c.size and r["jump"].all()
    assert np.all((r["holds"] < c) & (c <= r["fails"]) & (r["fails"] - r["holds"] <= 1e-3))
    assert r["iterations"] <= 7, r["iterations"]
    assert np.all(r["rollouts"] <= 2 + 2 * 7), r["rollouts"]


def test_a_newton_root_past_the_bracket_trisects_and_reruns_no_known_value():
    run, calls = _recorded(_cliff([0.3721]))
    r = bd.trace_crossings(run, 1, (0.0, 1.0), 1e-3)
    assert list(r["status"]) == ["found"]
    np.testing.assert_allclose(calls[1].ravel(), [1 / 3, 2 / 3])  # Newton's root is x = 10
    seen = set()
    for x in calls:
        assert not seen & set(x.ravel()), (x.ravel(), sorted(seen))
        seen |= set(x.ravel())


def test_a_newton_step_that_did_not_halve_since_the_last_newton_step_trisects():
    """A creeping Newton: on margin (c - x)^3 each Newton step from the holding end is a third
    of the distance left, shrinking by 2/3 per step. Every Newton step after the first must be
    at most half the one before it, trisections between them included."""
    tol, c = 1e-3, 0.3721
    run, calls = _recorded(lambda x: ((c - x) ** 3, -3 * (c - x) ** 2))
    r = bd.trace_crossings(run, 1, (0.0, 1.0), tol)
    assert list(r["status"]) == ["found"] and not r["jump"][0]
    holds, fails, steps = 0.0, 1.0, []
    for x in calls[1:]:
        x1, x2 = x.ravel()
        width = fails - holds
        if not np.allclose([x1, x2], [holds + width / 3, holds + 2 * width / 3]):
            assert x2 - x1 == pytest.approx(tol / 2)  # a Newton pair
            steps.append(x2 - holds)
        held = [v for v in (x1, x2) if v < c]
        fails = min([fails] + [v for v in (x1, x2) if v >= c])
        holds = max([holds] + held)
    assert len(steps) >= 2
    assert all(b <= 0.5 * a for a, b in zip(steps[:-1], steps[1:], strict=True)), steps
    assert r["iterations"] <= 9, r["iterations"]
