"""Every figure that ``jaxbiman reproduce`` and the sweep studies write is readable without the
code: every plot axis names its quantity (with its unit where it has one) on both axes, and
every colour bar is labelled."""

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402
from figure_checks import unexplained as _unexplained  # noqa: E402
from figure_checks import unlabelled as _unlabelled  # noqa: E402

import jaxbiman as jb  # noqa: E402
from jaxbiman import plots, reproduce  # noqa: E402


@pytest.fixture(scope="module")
def logs():
    return {name: jb.rollout(jb.paper_scenario(name, n_steps=60), engine="reference")
            for name in jb.PAPER_SCENARIOS}


def test_every_axis_of_the_paper_figures_is_labelled(logs):
    figs = reproduce.paper_figures(logs)
    assert len(figs) == 5
    for fname, fig in figs.items():
        assert _unlabelled(fig) == [], fname
        plots.plt.close(fig)


def test_fig8_shares_its_scale_and_names_the_peak_ratio(logs):
    fig = plots.fig_adaptation_compare(logs["task_space_external"], logs["hybrid_external"])
    top, bottom = fig.axes[:3], fig.axes[3:6]
    for a, b in zip(top, bottom, strict=True):
        assert a.get_ylim() == b.get_ylim()
    texts = [t.get_text() for ax in bottom for t in ax.texts]
    assert any("peak task space / hybrid" in t for t in texts), texts
    plots.plt.close(fig)


def test_every_axis_of_the_sweep_maps_is_labelled():
    xs, ys = np.repeat([1.0, 2.0, 3.0], 2), np.tile([10.0, 20.0], 3)
    rng = np.random.default_rng(0)

    def result(done):
        return {"axis:push.amplitude": xs, "axis:push.frequency": ys, "completed": done,
                "rms_tracking_error": rng.uniform(0.1, 1, (6, 2)),
                "effort": rng.uniform(1e3, 1e4, (6, 2)),
                "peak_stiffness_diag": rng.uniform(1, 100, (6, 2, 6))}

    done = np.array([True, True, True, False, True, False])
    fig = plots.fig_sweep_maps({"task space": result(done), "hybrid": result(np.ones(6, bool))},
                               "push.amplitude", "push.frequency")
    assert _unlabelled(fig) == []
    assert _unexplained(fig) == []  # the failure crosses and the grid's boundary are named
    plots.plt.close(fig)
    # a traced boundary on the maps (a dashed line on the index grid) and beside its grid band
    traced = _boundary([2.5, 1.5], ["found", "found"])
    fig = plots.fig_sweep_maps({"task space": result(done)}, "push.amplitude", "push.frequency",
                               boundaries={"task space": traced})
    lines = [ln for ax in fig.axes for ln in ax.lines if ln.get_label() == "traced boundary"]
    assert lines and np.allclose(lines[0].get_xdata(), [1.5, 0.5])  # 2.5 N: between cells 1, 2
    assert _unexplained(fig) == []  # the traced boundary joins each map's legend
    plots.plt.close(fig)
    band = jb.boundaries.grid_boundary(result(done), "push.amplitude", "push.frequency")
    np.testing.assert_array_equal(band["last_holding"], [3.0, 1.0])
    np.testing.assert_array_equal(band["first_failing"], [np.nan, 2.0])
    fig = plots.fig_boundary({"task space": traced}, {"task space": band})
    assert _unlabelled(fig) == []
    plots.plt.close(fig)
    # a point that fails at the bracket's bottom is a down-triangle the legend names
    fig = plots.fig_boundary({"task space": _boundary([2.5, 1.0], ["found", "below"])})
    assert _unexplained(fig) == []
    marks = {ln.get_marker(): ln.get_label() for ln in fig.axes[0].lines}
    assert marks["v"] == "task space: fails at the bracket's bottom", marks
    assert "^" not in marks and "^" not in fig.axes[0].get_title()
    plots.plt.close(fig)


def _boundary(critical, status):
    n = len(critical)
    return jb.Boundary(
        along="push.amplitude", bracket=(1.0, 3.0), tol=0.1,
        axes={"push.frequency": np.array([10.0, 20.0])},
        conditions={"push.frequency": np.array([10.0, 20.0])}, critical=np.array(critical),
        holds=np.array(critical) - 0.05, fails=np.array(critical) + 0.05,
        failure_margin=np.full(n, 1e-3), slope=np.full(n, -0.1), status=np.array(status),
        jump=np.zeros(n, bool), rollouts=np.full(n, 6), batched_rollouts=6 * n, iterations=2,
        seconds=1.0, compile_seconds=0.5, engine="reference")


def test_every_axis_of_the_tuning_figures_is_labelled():
    budget = np.array([0.0, 1e6, 2e6])
    runs = [{"method": m, "cost_history": np.array([5.0, 3.0, 3.5]) * k,
             "budget_history": budget} for m in ("Adam", "CMA-ES") for k in (1.0, 1.2)]
    pareto = [{"effort_weight": w, "tuned": {"mean_effort": e, "mean_error_mm": m},
               "initial": {"mean_effort": 4e4, "mean_error_mm": 5.2}}
              for w, e, m in ((1e-5, 9e4, 1.0), (1e-4, 6e4, 1.5), (1e-3, 7e4, 2.0))]
    initial = {"controller.kappa": 20.0, "controller.margin": np.ones(6)}
    tuned = {"Adam": {"controller.kappa": 40.0, "controller.margin": np.full(6, 2.0)}}
    for fig in (plots.fig_tuning_runs(runs, 1.5e6, "box"), plots.fig_pareto(pareto),
                plots.fig_gain_changes(initial, tuned)):
        assert _unlabelled(fig) == []
        plots.plt.close(fig)
    fig = plots.fig_tuning_runs(runs, 1.5e6, "box")  # thin, dotted and bold lines each named
    assert _unexplained(fig) == []
    names = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert {"one run: best so far", "one run: current iterate"} <= set(names), names
    plots.plt.close(fig)
    fig = plots.fig_pareto(pareto)
    line = fig.axes[0].lines[0]
    assert list(line.get_xdata()) == [6e4, 9e4]  # the dominated point (7e4, 2.0) is not joined
    plots.plt.close(fig)
