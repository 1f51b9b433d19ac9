"""End-to-end: the paper's claims on the built-in defaults (4.8 s, 1 ms), under jaxbiman's
default reading and under the reading that changes the verdicts most (the margin L in task
space, PAPER_NOTES 10; ``jaxbiman reproduce --readings`` has the whole matrix).

Each test asserts the outcome found, both ways: a change that flips a verdict, under either
reading, fails here with the measured figure in the message. Nothing is tuned to match.
"""

import numpy as np
import pytest

from jaxbiman import metrics, simulate
from jaxbiman.engine.scenarios import PAPER_SCENARIOS, paper_scenario
from jaxbiman.studies.readings import reading_scenario
from jaxbiman.studies.reproduce import claims, effort_shares

READINGS = {"default": [], "task_margin": ["task_margin"]}


@pytest.fixture(scope="module")
def found():
    """Summaries and claims of the four scenarios under each reading."""
    out = {}
    for reading, names in READINGS.items():
        s = {n: metrics.to_json(simulate.evaluate(reading_scenario(n, names)))
             for n in PAPER_SCENARIOS}
        out[reading] = {"summaries": s, "claims": claims(s)}
    return out


def _rms(d):
    return float(np.mean(d["rms_tracking_error"]))


@pytest.mark.parametrize("reading", READINGS)
def test_claim_i_adaptation_is_needed_to_complete_the_task(found, reading):
    s = found[reading]["summaries"]
    na, ts = s["no_adaptation"], s["task_space"]
    assert not na["completed"] and na["failure"] == "dropped"
    assert na["failure_time_s"] < 1.0  # "tracking errors increase very rapidly"
    assert ts["completed"]
    assert max(ts["rms_position_error_m"]) < 0.01  # under 1 cm RMS over the whole move
    assert found[reading]["claims"][0]["holds"]


@pytest.mark.parametrize("reading, at_least", [("default", 2.0), ("task_margin", 3.0)])
def test_claim_ii_hybrid_tracks_better_under_the_push(found, reading, at_least):
    s = found[reading]["summaries"]
    te, hy = s["task_space_external"], s["hybrid_external"]
    assert te["completed"] and hy["completed"]
    ratio = _rms(te) / _rms(hy)
    assert ratio > at_least, f"{reading}: RMS ratio task/hybrid {ratio:.2f}"
    assert max(hy["rms_position_error_m"]) < max(te["rms_position_error_m"])


@pytest.mark.parametrize("reading, ten_times", [("default", False), ("task_margin", True)])
def test_claim_iii_stiffness_and_damping_lower_and_the_ten_times_verdict(found, reading,
                                                                        ten_times):
    """Default reading: lower, not 'by more than ten times' (peak K 6.7x); task-space margin:
    more than ten times for both (about 24x)."""
    s = found[reading]["summaries"]
    te, hy = s["task_space_external"], s["hybrid_external"]
    for key in ("peak_stiffness_diag", "peak_damping_diag", "mean_abs_stiffness_diag",
                "mean_abs_damping_diag"):
        t, h = np.asarray(te[key])[:, :3], np.asarray(hy[key])[:, :3]
        assert np.all(h < t), (reading, key)
    claim = found[reading]["claims"][2]
    f = claim["figures"]
    assert claim["holds"]
    assert claim["ten_times"] == ten_times, (
        f"{reading}: peak K {f['peak_K']:.1f}x, peak D {f['peak_D']:.1f}x (x-y-z means)")


@pytest.mark.parametrize("reading", READINGS)
def test_claim_iv_hybrid_needs_less_effort_total_and_adaptive(found, reading):
    claim = found[reading]["claims"][3]
    f = claim["figures"]
    msg = f"{reading}: effort {f['effort_ratio']:.3f}x, adaptive {f['adaptive_effort_ratio']:.3f}x"
    assert claim["holds"] and f["effort_ratio"] > 1.05, msg
    assert claim["adaptive_holds"], msg  # Figs. 8-9 are about the adaptive terms


def test_fig5_y_gains_are_the_largest(found):
    """Sec. IV: 'the green trace in Fig. 5 is the y-axis, so a larger increase in gain is
    expected'; K_x, D_x and F_x peak highest in y, for both hands."""
    ts = found["default"]["summaries"]["task_space"]
    for key in ("peak_stiffness_diag", "peak_damping_diag", "peak_force"):
        xyz = np.asarray(ts[key])[:, :3]
        assert np.all(np.argmax(xyz, axis=1) == 1), (key, xyz)


@pytest.fixture(scope="module")
def hybrid_log():
    sc = paper_scenario("hybrid_external")
    return sc, simulate.rollout(sc)


def test_fig9_the_first_joint_compensates_the_most_except_in_stiffness(hybrid_log):
    """Fig. 9: the first joint compensates the most. As found: it holds for the adapted torque
    tau_sh and damping D_sh, not for the stiffness K_sh (joint 2 peaks higher)."""
    _, log = hybrid_log
    peak = lambda x: np.max(np.abs(np.asarray(x)), axis=0)[:, :2]  # (arm, proximal joint)
    tau, k, d = peak(log.joint_force), peak(log.joint_stiffness_diag), peak(
        log.joint_damping_diag)
    assert np.all(tau[:, 0] > tau[:, 1]), tau
    assert np.all(d[:, 0] > d[:, 1]), d
    assert np.all(k[:, 1] > k[:, 0]), k


def test_effort_is_mostly_gravity_and_feedforward(hybrid_log):
    """Claim (iv)'s effort integral is dominated by gravity and the adapted feedforward, so the
    1.1-1.3x effort ratio understates how much the adaptive feedback changes."""
    sc, log = hybrid_log
    f = effort_shares(sc, log)
    assert 0.3 < f["gravity"] < 0.6, f
    assert f["gravity_and_feedforward"] > 0.6, f


def test_every_reading_changes_what_it_says():
    import jax

    from jaxbiman.studies.readings import READINGS

    def differs(a, b):
        (la, ta), (lb, tb) = jax.tree_util.tree_flatten(a), jax.tree_util.tree_flatten(b)
        return ta != tb or any(np.shape(x) != np.shape(y) or not np.array_equal(x, y)
                               for x, y in zip(la, lb, strict=True))

    base = paper_scenario("hybrid_external", n_steps=10)
    assert not differs(reading_scenario("hybrid_external", [], n_steps=10), base)
    for r in READINGS[1:]:
        assert differs(reading_scenario("hybrid_external", [r.name], n_steps=10), base), r.name
    both = reading_scenario("hybrid_external", ["task_margin", "diagonal_law"], n_steps=10)
    assert both.controller.margin_space == "task"
    assert both.controller.task.product == both.controller.joint.product == "diagonal"
    assert reading_scenario("task_space", ["continuous_law"], n_steps=10).controller.task.form \
        == "continuous"


def test_readings_matrix_writes_rows_and_tables(tmp_path):
    import json

    from jaxbiman.studies.readings import run_readings

    lines = []
    doc = run_readings(tmp_path, rows=[("default",), ("task_margin", "elbow_push")],
                       progress=lines.append, n_steps=60)
    assert [r["readings"] for r in doc["rows"]] == [["default"], ["task_margin", "elbow_push"]]
    on_disk = json.loads((tmp_path / "readings.json").read_text())
    assert len(on_disk["rows"]) == 2 and len(on_disk["rows"][1]["claims"]) == 4
    md = (tmp_path / "readings.md").read_text()
    assert "| task_margin + elbow_push |" in md and len(lines) == 2
    with pytest.raises(ValueError, match="unknown reading 'nope'"):
        run_readings(None, rows=[("nope",)])
